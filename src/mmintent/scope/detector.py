"""The out-of-scope detector: how likely a command is one the 16 intents cannot serve.

A small network of its own beside the intent classifier, trained on the in-scope train texts
against the out-of-scope train rows (``mmintent.data.out_of_scope``), reading the text only:

    words, word bigrams and char 1-4-grams (its own vocabulary, so "microwave", "thanks" and
    "two pens" have ids), the mean of the classifier's dense token vectors (when it has them),
    log(1 + tokens) -> 64 ReLU (dropout) -> one logit; the score is its sigmoid.

Word bigrams carry what single words cannot: "two pens", "in a mug" (a second object, a
carried receptacle) are out of scope where "pens" and "mug" are not.

Why a separate detector and not a 17th class or the classifier's own confidence: the
classifier's top confidence ranks out-of-scope commands *above* in-scope ones (AUROC below
0.5: its softmax must sum to 1 over 16 intents, and a sentence of unknown words lands
confidently somewhere); a 17th class would change the 16-way model and its training, which
the paper's reproduction must keep; a separate detector is fitted in seconds on a trained model
folder, never touches the intent scores, and its own vocabulary sees the words that make a
command out of scope, which the classifier's vocabulary (in-scope train only) never saw.

Saved in the model folder as ``out_of_scope.json`` (settings and vocabulary) and
``out_of_scope.safetensors``; nothing pickled, checked on load like the classifier's files.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from mmintent.core.errors import ModelError
from mmintent.core.jsonfiles import read_json
from mmintent.models.features import FeatureConfig, TextFeatures, TextFeaturizer, tokenize

DETECTOR_FILE = "out_of_scope.json"
DETECTOR_WEIGHTS = "out_of_scope.safetensors"
DETECTOR_FORMAT = "mmintent-out-of-scope-detector"
DETECTOR_VERSION = 1


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of the out-of-scope detector."""

    hidden: int = 64  # width of the hidden ReLU layer
    dropout: float = 0.2  # on the hidden layer while training
    epochs: int = 10  # passes over the training texts; the epoch best on valid is kept
    batch_size: int = 128  # texts per step
    learning_rate: float = 0.003  # Adam
    weight_decay: float = 1e-6  # L2 on every weight
    min_count: int = 2  # a word, bigram or n-gram needs this many train occurrences for an id
    word_bigrams: bool = True  # pairs of neighbouring words as features too
    seed: int = 0  # initialisation and order of the texts


class DetectorNet(nn.Module):
    """Sentence bag (+ dense mean, + log length) -> hidden ReLU -> logit."""

    def __init__(self, num_features: int, dense_dim: int, config: DetectorConfig) -> None:
        super().__init__()
        self.table = nn.Parameter(torch.randn(max(num_features, 1), config.hidden) * 0.05)
        self.dense = nn.Linear(dense_dim, config.hidden, bias=False) if dense_dim else None
        self.length = nn.Parameter(torch.zeros(config.hidden))
        self.bias = nn.Parameter(torch.zeros(config.hidden))
        self.dropout = nn.Dropout(config.dropout)
        self.out = nn.Linear(config.hidden, 1)

    def forward(self, ids: torch.Tensor, weights: torch.Tensor, offsets: torch.Tensor,
                dense: torch.Tensor | None, log_length: torch.Tensor) -> torch.Tensor:
        """ids, weights (I,), offsets (B,), dense (B, D) or None, log_length (B,) -> (B,)."""
        hidden = F.embedding_bag(ids, self.table, offsets, mode="sum",
                                 per_sample_weights=weights)  # (B, H)
        if self.dense is not None and dense is not None:
            hidden = hidden + self.dense(dense)
        hidden = hidden + log_length[:, None] * self.length + self.bias
        return self.out(self.dropout(F.relu(hidden)))[:, 0]  # (B,)


@dataclass
class DetectorInput:
    """B texts as the network reads them."""

    ids: torch.Tensor  # (I,)
    weights: torch.Tensor  # (I,) counts / tokens: the sentence's mean token features
    offsets: torch.Tensor  # (B,)
    dense: torch.Tensor | None  # (B, D)
    log_length: torch.Tensor  # (B,)


class OutOfScopeDetector:
    """``score(texts, dense_means)`` -> (N,) probabilities that each text is out of scope."""

    def __init__(self, config: DetectorConfig, featurizer: TextFeaturizer, bigrams: list[str],
                 dense_dim: int, net: DetectorNet) -> None:
        self.config = config
        self.featurizer = featurizer
        self.bigrams_ = bigrams
        self._bigram_index = {b: featurizer.num_features + i for i, b in enumerate(bigrams)}
        self.dense_dim = dense_dim
        self.net = net.eval()

    @property
    def num_features(self) -> int:
        """Rows of the network's table: the featurizer's features, then the bigrams."""
        return self.featurizer.num_features + len(self.bigrams_)

    # -- input ---------------------------------------------------------------------------------
    def encode(self, texts: Sequence[str]) -> list[tuple[TextFeatures, np.ndarray]]:
        """Each text's sparse token features and its bigram ids."""
        encoded = self.featurizer.transform_many(list(texts))
        return [(features, self._bigram_ids(text)) for features, text in zip(encoded, texts)]

    def _bigram_ids(self, text: str) -> np.ndarray:
        ids = [self._bigram_index.get(pair) for pair in word_bigrams(text)]
        return np.array([i for i in ids if i is not None], dtype=np.int64)

    def inputs(self, texts: Sequence[str], dense: np.ndarray | None) -> DetectorInput:
        """Featurise ``texts`` (N,); ``dense`` (N, D) the classifier's mean token vectors."""
        return _inputs(self.encode(texts), dense if self.dense_dim else None)

    def score(self, texts: Sequence[str], dense: np.ndarray | None = None) -> np.ndarray:
        """(N,) float64 out-of-scope probabilities."""
        if len(texts) == 0:
            return np.zeros(0)
        if self.dense_dim and (dense is None or dense.shape != (len(texts), self.dense_dim)):
            raise ModelError(f"the out-of-scope detector reads {self.dense_dim}-d dense vectors "
                             "per text, which the classifier did not give")
        batch = self.inputs(texts, dense)
        with torch.inference_mode():
            logits = self.net(batch.ids, batch.weights, batch.offsets, batch.dense,
                              batch.log_length)
        return torch.sigmoid(logits.double()).numpy()

    # -- the files -----------------------------------------------------------------------------
    def save(self, folder: Path) -> None:
        from safetensors.torch import save_file

        content = {"format": DETECTOR_FORMAT, "format_version": DETECTOR_VERSION,
                   "config": asdict(self.config), "dense_dim": self.dense_dim,
                   "vocabulary": self.featurizer.state(), "bigrams": self.bigrams_}
        (folder / DETECTOR_FILE).write_text(json.dumps(content, ensure_ascii=False) + "\n",
                                            encoding="utf-8")
        tensors = {k: v.detach().contiguous() for k, v in self.net.state_dict().items()}
        save_file(tensors, str(folder / DETECTOR_WEIGHTS), metadata={"format": DETECTOR_FORMAT})

    @classmethod
    def load(cls, folder: Path) -> OutOfScopeDetector | None:
        """The detector of a model folder; None when it has none; ModelError if damaged."""
        path = folder / DETECTOR_FILE
        if not path.exists():
            return None
        content = read_json(path, error=ModelError)
        if not isinstance(content, dict) or content.get("format") != DETECTOR_FORMAT:
            raise ModelError(f"{path}: not an out-of-scope detector file")
        if content.get("format_version") != DETECTOR_VERSION:
            raise ModelError(f"{path}: format_version {content.get('format_version')!r} is not "
                             f"supported (expected {DETECTOR_VERSION})")
        try:
            config = DetectorConfig(**content["config"])
            dense_dim = int(content["dense_dim"])
            featurizer = TextFeaturizer.from_state(content["vocabulary"], str(path))
            bigrams = content["bigrams"]
        except (KeyError, TypeError, ValueError) as error:
            raise ModelError(f"{path}: malformed ({error})") from None
        if not isinstance(bigrams, list) or not all(isinstance(b, str) for b in bigrams) \
                or len(set(bigrams)) != len(bigrams):
            raise ModelError(f"{path}: 'bigrams' must be a list of distinct strings")
        net = DetectorNet(featurizer.num_features + len(bigrams), dense_dim, config)
        _load_weights(net, folder / DETECTOR_WEIGHTS)
        return cls(config, featurizer, bigrams, dense_dim, net)


def word_bigrams(text: str) -> list[str]:
    """Neighbouring pairs of word tokens (punctuation dropped), e.g. 'two pens'."""
    words = [token for token in tokenize(text) if token[0].isalnum()]
    return [f"{a} {b}" for a, b in zip(words, words[1:])]


def _inputs(encoded: list[tuple[TextFeatures, np.ndarray]], dense: np.ndarray | None
            ) -> DetectorInput:
    """Each text's bag: its token features and bigrams, each weighted 1 / tokens."""
    parts_ids, parts_weights, sizes, lengths = [], [], [], []
    for features, bigrams in encoded:
        scale = 1.0 / max(features.num_tokens, 1)
        parts_ids += [features.ids, bigrams]
        parts_weights += [features.counts * scale, np.full(len(bigrams), scale, np.float32)]
        sizes.append(len(features.ids) + len(bigrams))
        lengths.append(math.log1p(features.num_tokens))
    ids = np.concatenate(parts_ids) if parts_ids else np.zeros(0, np.int64)
    weights = np.concatenate(parts_weights) if parts_weights else np.zeros(0, np.float32)
    sizes = np.array(sizes, dtype=np.int64)
    offsets = np.zeros(len(encoded), dtype=np.int64)
    np.cumsum(sizes[:-1], out=offsets[1:])
    lengths = np.array(lengths, dtype=np.float32)
    return DetectorInput(
        torch.from_numpy(ids), torch.from_numpy(weights.astype(np.float32)),
        torch.from_numpy(offsets), None if dense is None
        else torch.from_numpy(np.ascontiguousarray(dense, dtype=np.float32)),
        torch.from_numpy(lengths))


def _load_weights(net: nn.Module, path: Path) -> None:
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    if not path.is_file():
        raise ModelError(f"{path}: missing (expected the out-of-scope detector's weights)")
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as error:
        raise ModelError(f"{path}: not a readable safetensors file ({error})") from None
    expected = net.state_dict()
    if set(tensors) != set(expected):
        raise ModelError(f"{path}: tensors {sorted(tensors)} do not match the detector "
                         f"({sorted(expected)})")
    for key, tensor in tensors.items():
        if tensor.shape != expected[key].shape:
            raise ModelError(f"{path}: tensor {key!r} has shape {tuple(tensor.shape)}, "
                             f"expected {tuple(expected[key].shape)}")
        if not torch.isfinite(tensor).all():
            raise ModelError(f"{path}: tensor {key!r} contains NaN or infinite values")
    net.load_state_dict(tensors)


def fit_detector(
    texts: Sequence[str], labels: np.ndarray, weights: np.ndarray, dense: np.ndarray | None,
    valid_texts: Sequence[str], valid_labels: np.ndarray, valid_groups: np.ndarray,
    valid_dense: np.ndarray | None, config: DetectorConfig = DetectorConfig(),
) -> tuple[OutOfScopeDetector, list[dict[str, float]]]:
    """Train a detector on ``texts`` (N,) with ``labels`` (1 = out of scope), per-text loss
    ``weights`` and the classifier's dense means ``dense`` (N, D) or None. After each epoch it
    is scored on the valid texts: the mean over ``valid_groups`` (a group id per out-of-scope
    valid text, e.g. its source; -1 for in-scope) of the AUROC of that group against the
    in-scope texts; the best epoch is kept. Returns the detector and the per-epoch history."""
    from mmintent.scope.calibration import auroc

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    featurizer = TextFeaturizer(FeatureConfig(min_count=config.min_count)).fit(texts)
    pair_counts: Counter[str] = Counter()
    if config.word_bigrams:
        for text in set(texts):
            pair_counts.update(word_bigrams(text))
    bigrams = sorted(b for b, n in pair_counts.items() if n >= config.min_count)
    dense_dim = 0 if dense is None else int(dense.shape[1])
    net = DetectorNet(featurizer.num_features + len(bigrams), dense_dim, config)
    detector = OutOfScopeDetector(config, featurizer, bigrams, dense_dim, net)
    encoded = detector.encode(texts)
    optimizer = torch.optim.Adam(net.parameters(), lr=config.learning_rate,
                                 weight_decay=config.weight_decay)
    target = torch.as_tensor(labels, dtype=torch.float32)
    weight = torch.as_tensor(weights / weights.mean(), dtype=torch.float32)
    history, best, best_state = [], -math.inf, None
    groups = sorted(set(valid_groups[valid_labels == 1].tolist()))
    for epoch in range(config.epochs):
        net.train()
        order = rng.permutation(len(encoded))
        total = 0.0
        for start in range(0, len(order), config.batch_size):
            chunk = order[start:start + config.batch_size]
            batch = _inputs([encoded[i] for i in chunk], None if dense is None else dense[chunk])
            logits = net(batch.ids, batch.weights, batch.offsets, batch.dense, batch.log_length)
            loss = (F.binary_cross_entropy_with_logits(logits, target[chunk], reduction="none")
                    * weight[chunk]).mean()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(chunk)
        net.eval()
        scores = detector.score(valid_texts, valid_dense)
        in_scope = scores[valid_labels == 0]
        per_group = {int(g): auroc(scores[valid_groups == g], in_scope) for g in groups}
        value = float(np.mean(list(per_group.values())))
        history.append({"epoch": epoch + 1, "loss": total / len(order),
                        "valid_mean_group_auroc": value})
        if value > best:
            best = value
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    if best_state is not None:
        net.load_state_dict(best_state)
    net.eval()
    return detector, history


def config_from(updates: dict[str, Any] | None) -> DetectorConfig:
    """``DetectorConfig`` with ``updates``; ModelError naming an unknown key."""
    updates = updates or {}
    known = {f.name for f in fields(DetectorConfig)}
    unknown = sorted(set(updates) - known)
    if unknown:
        raise ModelError(f"unknown detector setting(s) {', '.join(unknown)} "
                         f"(known: {', '.join(sorted(known))})")
    return DetectorConfig(**updates)
