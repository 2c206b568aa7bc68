"""Rows -> model input: the one path that training, evaluation and prediction all take.

``encode_rows`` featurises texts (once per unique text) and standardises the scene features;
``collate`` gathers a set of rows into a ``Batch`` of tensors. Rows that share a text share
its token features in the batch: models run their text encoder once per unique text and
gather the result per row with ``Batch.text_index``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mmintent.models.features import SceneScaler, TextFeatures, TextFeaturizer

if TYPE_CHECKING:  # torch loads with the first batch (the answer path runs without it)
    import torch


@dataclass
class EncodedRows:
    """N rows over U unique texts: texts[text_index[i]] is row i's text features."""

    texts: list[TextFeatures]  # U unique texts
    text_index: np.ndarray  # (N,) int64
    scene: np.ndarray  # (N, 4) float32, standardised
    labels: np.ndarray | None  # (N,) int64 intent ids, or None at prediction
    tags: list[np.ndarray | None] | None = None  # per unique text its tokens' BILOU tag ids
    # (mmintent.models.bilou), None where not known; None: no entity labels at all
    feasible: np.ndarray | None = None  # (N, K) bool: the intents each row's scene allows
    # (mmintent.models.feasible), for a model that chooses among them; None: every intent

    def __len__(self) -> int:
        return len(self.text_index)

    def row_lengths(self) -> np.ndarray:
        """(N,) number of tokens of each row's text."""
        lengths = np.array([t.num_tokens for t in self.texts], dtype=np.int64)
        return lengths[self.text_index]


@dataclass
class Batch:
    """Model input for B rows over U unique texts with T tokens and I sparse entries in all.

    ids (I,) int64 / counts (I,) float32: sparse entries of all tokens of all texts in order;
    token_offsets (T,): start of each token's entries in ids; text_offsets (U,): start of each
    text's entries; text_lengths (U,): tokens per text; token_text (T,), token_pos (T,): each
    token's text and position in it; dense (T, D) or None; text_index (B,): each row's text;
    scene (B, 4) standardised scene features; with entity labels, tags (U, T') int64: each
    text's tokens' tag ids padded with 0 to the longest, and tagged (U,) bool: whose are known.
    """

    ids: torch.Tensor
    counts: torch.Tensor
    token_offsets: torch.Tensor
    text_offsets: torch.Tensor
    text_lengths: torch.Tensor
    token_text: torch.Tensor
    token_pos: torch.Tensor
    dense: torch.Tensor | None
    text_index: torch.Tensor
    scene: torch.Tensor
    tags: torch.Tensor | None = None
    tagged: torch.Tensor | None = None

    @property
    def num_rows(self) -> int:
        return int(self.text_index.shape[0])

    @property
    def num_texts(self) -> int:
        return int(self.text_lengths.shape[0])


def encode_rows(featurizer: TextFeaturizer, scaler: SceneScaler, texts: Sequence[str],
                features: np.ndarray, labels: np.ndarray | None = None,
                entities: Sequence[Sequence[Mapping[str, object]] | None] | None = None,
                roles: Sequence[str] = ()) -> EncodedRows:
    """Featurise ``texts`` (N,) with scene ``features`` (N, 4) (and intent ids ``labels``;
    and with ``entities``, each row's entity spans or None where unknown, the BILOU tags of
    ``roles`` per unique text: those of its first row whose entities are known)."""
    scene = scaler.transform(features)
    if len(texts) != len(scene):
        raise ValueError(f"{len(texts)} texts but {len(scene)} scene feature rows")
    unique: dict[str, int] = {}
    text_index = np.empty(len(texts), dtype=np.int64)
    for row, text in enumerate(texts):
        text_index[row] = unique.setdefault(text, len(unique))
    encoded = featurizer.transform_many(list(unique))
    if labels is not None:
        labels = np.array(labels, dtype=np.int64)  # an owned, writable copy
    tags = None
    if entities is not None and roles:
        tags = entity_tags(featurizer, list(unique), texts, text_index, entities, roles)
    return EncodedRows(encoded, text_index, scene, labels, tags)


def entity_tags(featurizer: TextFeaturizer, unique: Sequence[str], texts: Sequence[str],
                text_index: np.ndarray, entities: Sequence[Sequence[Mapping[str, object]] | None],
                roles: Sequence[str]) -> list[np.ndarray | None]:
    """Per unique text, the tag ids of its tokens for the first known entities of its rows."""
    from mmintent.models.bilou import TagSet, tags_from_spans

    if len(entities) != len(texts):
        raise ValueError(f"{len(texts)} texts but {len(entities)} entity lists")
    tag_set = TagSet(tuple(roles))
    tags: list[np.ndarray | None] = [None] * len(unique)
    for row, spans in enumerate(entities):
        index = int(text_index[row])
        if spans is None or tags[index] is not None:
            continue
        tags[index] = np.asarray(tags_from_spans(featurizer.token_spans(unique[index]), spans,
                                                 tag_set), dtype=np.int64)
    return tags


def collate(rows: EncodedRows, indices: np.ndarray | None = None) -> Batch:
    """The batch of ``rows`` at ``indices`` (all rows when None), texts deduplicated."""
    import torch

    if indices is None:
        indices = np.arange(len(rows))
    row_texts = rows.text_index[indices]
    unique_texts, text_index = np.unique(row_texts, return_inverse=True)
    texts = [rows.texts[t] for t in unique_texts]
    lengths = np.array([t.num_tokens for t in texts], dtype=np.int64)
    sizes = np.array([len(t.ids) for t in texts], dtype=np.int64)
    text_offsets = np.zeros(len(texts), dtype=np.int64)
    np.cumsum(sizes[:-1], out=text_offsets[1:])
    if len(texts) == 1:
        only = texts[0]
        ids, counts, token_offsets = only.ids, only.counts, only.offsets[:-1]
        dense_parts = [only.dense] if only.dense is not None else None
    else:
        ids = np.concatenate([t.ids for t in texts])
        counts = np.concatenate([t.counts for t in texts])
        token_offsets = np.concatenate([t.offsets[:-1] + start
                                        for t, start in zip(texts, text_offsets)])
        dense_parts = [t.dense for t in texts] if texts[0].dense is not None else None
    token_text = np.repeat(np.arange(len(texts)), lengths)
    token_pos = np.arange(len(token_text)) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    tags = tagged = None
    if rows.tags is not None:
        width = int(lengths.max()) if len(lengths) else 0
        padded = np.zeros((len(texts), max(width, 1)), dtype=np.int64)
        known = np.zeros(len(texts), dtype=bool)
        for i, t in enumerate(unique_texts):
            text_tags = rows.tags[t]
            if text_tags is not None and len(text_tags) == lengths[i]:
                padded[i, :len(text_tags)] = text_tags
                known[i] = True
        tags, tagged = torch.from_numpy(padded), torch.from_numpy(known)
    dense = None
    if dense_parts is not None:
        dense = torch.from_numpy(np.concatenate(dense_parts) if len(dense_parts) > 1
                                 else dense_parts[0])
    return Batch(
        ids=torch.from_numpy(ids),
        counts=torch.from_numpy(counts),
        token_offsets=torch.from_numpy(np.ascontiguousarray(token_offsets)),
        text_offsets=torch.from_numpy(text_offsets),
        text_lengths=torch.from_numpy(lengths),
        token_text=torch.from_numpy(token_text),
        token_pos=torch.from_numpy(token_pos),
        dense=dense,
        text_index=torch.from_numpy(text_index.astype(np.int64)),
        scene=torch.from_numpy(rows.scene[indices]),
        tags=tags,
        tagged=tagged,
    )
