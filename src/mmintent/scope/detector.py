"""The out-of-scope detector: how likely a command is one the 16 intents cannot serve.

A small network of its own beside the intent classifier, trained on the in-scope train texts
against the out-of-scope train rows (``mmintent.data.out_of_scope``), reading the text only:

    words, word bigrams and char 1-4-grams (its own vocabulary, so "microwave", "thanks" and
    "two pens" have ids), the structure tokens of ``mmintent.scope.structure`` (two objects, a
    carried receptacle, a count), the mean of the classifier's dense token vectors (when it
    has them), log(1 + tokens) -> 32 ReLU (dropout) -> one logit, in each of 4 member
    networks (``DetectorConfig.members``); the score is the sigmoid of their mean logit.

The members differ by their initialisation and dropout only (the same texts, vocabulary and
batches): the refuse threshold sits at the 0.4 % tail of the valid in-scope scores, set by a
few dozen rows, and one network's tail moves with its initialisation (a refit moved the test
recall by 0.4 points); the mean of several moves less. Folders of one network (all folders
calibrated before the setting) load with ``members`` 1 and score exactly as they did.

Word bigrams carry what single words cannot: "two pens", "in a mug" (a second object, a
carried receptacle) are out of scope where "pens" and "mug" are not; the structure tokens carry
the same whatever the objects are called. Trained also on each text with other objects named
(``mmintent.scope.substitution``), so that the objects of ALFRED's other tasks (lettuce is
mostly sliced there) are no reason to refuse.

Why a separate detector and not a 17th class or the classifier's own confidence: the
classifier's top confidence ranks out-of-scope commands *above* in-scope ones (AUROC below
0.5: its softmax must sum to 1 over 16 intents, and a sentence of unknown words lands
confidently somewhere); a 17th class would change the 16-way model and its training, which
the paper's reproduction must keep; a separate detector is fitted in seconds on a trained model
folder, never touches the intent scores, and its own vocabulary sees the words that make a
command out of scope, which the classifier's vocabulary (in-scope train only) never saw.

Saved in the model folder as ``out_of_scope.json`` (settings and vocabulary, shared by the
members) and a weights file a member (``out_of_scope.safetensors``, ``out_of_scope.1.safetensors``,
...); nothing pickled, checked on load like the classifier's files.
Each weights file holds its member's n-gram table (most of the detector: 24,354 x 32 for the
bundled model: 13,634 words and char n-grams, 10,715 bigrams, 5 structure tokens) in float16, half the
bytes of float32: ``fit_detector`` rounds the trained table to float16 before the decision
thresholds are fitted on the detector's scores, so the stored detector is the one calibrated.
Folders written before hold a float32 table and load as they are. The bigrams are what grows
the table: only those of at least ``bigram_min_count`` of the texts as they are, not their
copies (``DetectorConfig.bigrams_of_copies``), get an id, which keeps a 64-wide table at
3.1 MB, under the repository's 4 MB a file (a 32-wide member's at 1.6 MB). Scoring is NumPy (no torch on the answer
path); the network is trained with torch (``mmintent.scope.detector_training``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from mmintent.core.errors import ModelError
from mmintent.core.jsonfiles import read_json
from mmintent.models.features import FeatureConfig, TextFeatures, TextFeaturizer, tokenize
from mmintent.scope.structure import STRUCTURE_TOKENS, structure_tokens

DETECTOR_FILE = "out_of_scope.json"
DETECTOR_WEIGHTS = "out_of_scope.safetensors"  # the first (or only) member's weights
DETECTOR_FORMAT = "mmintent-out-of-scope-detector"
DETECTOR_VERSION = 1
TABLE = "table"  # the n-gram table, stored in float16 (float32 in folders written before)
# the tensors of the weights file besides the table, all float32 (dense.weight only with
# dense features)
OTHER_TENSORS = ("length", "bias", "out.weight", "out.bias")


def member_weights(member: int) -> str:
    """The weights file of the ensemble's member ``member`` (0-based): the first member's is
    ``out_of_scope.safetensors``, as a one-member detector's always was; the others'
    ``out_of_scope.1.safetensors``, ``out_of_scope.2.safetensors``, ..."""
    return DETECTOR_WEIGHTS if member == 0 else f"out_of_scope.{member}.safetensors"


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of the out-of-scope detector."""

    hidden: int = 32  # width of each member's hidden ReLU layer (one member was 64 wide)
    # networks averaged (their logits): each its own initialisation and dropout, all trained
    # together on the same texts in the same order (``detector_training``); the threshold at
    # the budget's tail of the valid in-scope scores moves less with the mean of several than
    # with one. Folders calibrated before have one
    members: int = 4
    dropout: float = 0.2  # on the hidden layer while training
    epochs: int = 10  # passes over the training texts; the epoch best on valid is kept
    batch_size: int = 128  # texts per step
    learning_rate: float = 0.003  # Adam
    weight_decay: float = 1e-6  # L2 on every weight
    min_count: int = 2  # a word or char n-gram needs this many train occurrences for an id
    word_bigrams: bool = True  # pairs of neighbouring words as features too
    bigram_min_count: int = 2  # a bigram needs this many distinct train texts for an id
    # whether the bigrams of the copies below (object substitution, spoken copies) count for
    # the bigrams' ids: off, only the texts as they are give bigrams ids (the copies still read
    # those, and all their words and char n-grams). The copies' own bigrams are mostly of a
    # few copies ("heated ladle"; "goh back", a recogniser error beside its neighbour): with
    # them the bundled detector's table had 36,884 bigrams (a 6.5 MB weights file), without
    # them 10,715 (3.1 MB) at the same valid recall and AUROC. Training only (the bigrams are
    # stored with the detector): folders calibrated before counted them (true), with min_count
    bigrams_of_copies: bool = False
    # the sentence-level tokens of ``mmintent.scope.structure`` (two objects, a carried
    # receptacle, a count) as features too; folders calibrated before have none (False)
    structure: bool = True
    # the share of each training text's weight given to its copy with other objects named
    # (``mmintent.scope.substitution``); 0 trains on the texts as they are. Training only:
    # folders calibrated before were trained without it (0)
    object_substitution: float = 0.5
    # the share of each training text's weight given to its spoken copy: an in-scope text as
    # DIET-M's augmentation speaks it (short forms, re-wordings, the recogniser form, with
    # recogniser errors), an out-of-scope one in recogniser form with the same errors; so that
    # lower case, missing punctuation and short commands are no reason to refuse. Training
    # only: folders calibrated before were trained without it (0)
    spoken_copies: float = 0.5
    seed: int = 0  # initialisation and order of the texts

    def __post_init__(self) -> None:
        for name in ("min_count", "bigram_min_count", "members", "hidden"):
            count = getattr(self, name)
            if isinstance(count, bool) or not isinstance(count, int) or count < 1:
                raise ModelError(f"{name} must be a whole number >= 1, got {count!r}")
        for name in ("object_substitution", "spoken_copies"):
            share = getattr(self, name)
            if isinstance(share, bool) or not isinstance(share, (int, float)) \
                    or not 0.0 <= share < 1.0:
                raise ModelError(f"{name} must be a share in [0, 1), got {share!r}")


@dataclass
class DetectorInput:
    """B texts as the network reads them."""

    ids: np.ndarray  # (I,) int64
    weights: np.ndarray  # (I,) float32 counts / tokens: the sentence's mean token features
    offsets: np.ndarray  # (B,) int64
    dense: np.ndarray | None  # (B, D) float32
    log_length: np.ndarray  # (B,) float32


def expected_shapes(num_features: int, dense_dim: int, hidden: int) -> dict[str, tuple]:
    """The weights file's tensors and their shapes (the network's parameters)."""
    shapes = {TABLE: (max(num_features, 1), hidden), "length": (hidden,), "bias": (hidden,),
              "out.weight": (1, hidden), "out.bias": (1,)}
    if dense_dim:
        shapes["dense.weight"] = (hidden, dense_dim)
    return shapes


def logits(params: dict[str, np.ndarray], batch: DetectorInput) -> np.ndarray:
    """(B,) float32: the network (``DetectorNet``) on ``batch`` with ``params``, in NumPy."""
    table = params[TABLE]
    count = len(batch.offsets)
    hidden = np.zeros((count, table.shape[1]), dtype=np.float32)  # (B, H)
    if len(batch.ids):
        sizes = np.diff(np.append(batch.offsets, len(batch.ids)))
        rows = table[batch.ids] * batch.weights[:, None]  # (I, H)
        filled = sizes > 0
        hidden[filled] = np.add.reduceat(rows, batch.offsets[filled], axis=0)
    if "dense.weight" in params and batch.dense is not None:
        hidden += batch.dense @ params["dense.weight"].T
    hidden += batch.log_length[:, None] * params["length"] + params["bias"]
    return (np.maximum(hidden, 0) @ params["out.weight"].T + params["out.bias"])[:, 0]


def ensemble_logits(members: Sequence[dict[str, np.ndarray]], batch: DetectorInput
                    ) -> np.ndarray:
    """(B,) float32: the mean of the members' ``logits``; one member's own, exactly."""
    return mean_logits([logits(params, batch) for params in members])


class StackedMembers:
    """The members of an ensemble side by side, so that ``logits`` runs them all at once: the
    members' tables as the column blocks of one table (one gather, one weighting, one sum of
    each text's rows for all of them), their length and bias vectors joined the same way,
    and their dense and output layers as stacks of the members' own matrices, each
    multiplied as ``logits`` multiplies it (the same products, in a 3-d ``matmul`` that
    calls BLAS once a member). Every member's logits are those of ``logits`` bit for bit:
    the gather, the weighting and the sums are per element, in the same order; the four
    calls a member of ``ensemble_logits`` were two thirds of the detector's time."""

    def __init__(self, members: Sequence[dict[str, np.ndarray]]) -> None:
        self.count = len(members)
        self.width = members[0][TABLE].shape[1]
        self.table = np.concatenate([params[TABLE] for params in members], axis=1)  # (R, kH)
        self.length = np.concatenate([params["length"] for params in members])  # (kH,)
        self.bias = np.concatenate([params["bias"] for params in members])  # (kH,)
        # (k, H, D) and (k, 1, H) contiguous, their last two axes swapped as ``logits``
        # swaps each member's: the very layout BLAS was given per member
        self.dense = (np.stack([params["dense.weight"] for params in members])
                      .transpose(0, 2, 1) if "dense.weight" in members[0] else None)
        self.out = np.stack([params["out.weight"] for params in members]).transpose(0, 2, 1)
        self.out_bias = np.stack([params["out.bias"] for params in members])  # (k, 1)

    def logits(self, batch: DetectorInput) -> np.ndarray:
        """(k, B) float32: each member's ``logits`` of ``batch``."""
        count = len(batch.offsets)
        hidden = np.zeros((count, self.table.shape[1]), dtype=np.float32)  # (B, kH)
        if len(batch.ids):
            sizes = np.diff(np.append(batch.offsets, len(batch.ids)))
            rows = self.table[batch.ids] * batch.weights[:, None]  # (I, kH)
            filled = sizes > 0
            hidden[filled] = np.add.reduceat(rows, batch.offsets[filled], axis=0)
        blocks = hidden.reshape(count, self.count, self.width).transpose(1, 0, 2)  # (k, B, H)
        if self.dense is not None and batch.dense is not None:
            blocks += batch.dense @ self.dense  # (B, D) @ (k, D, H), a member at a time
        hidden += batch.log_length[:, None] * self.length + self.bias
        np.maximum(hidden, 0, out=hidden)
        return (blocks @ self.out)[:, :, 0] + self.out_bias  # (k, B)


def mean_logits(values: Sequence[np.ndarray]) -> np.ndarray:
    """The ensemble's logits from its members' ((B,) each): their float32 mean, or the one
    member's own, exactly."""
    if len(values) == 1:
        return values[0]
    return np.mean(values, axis=0, dtype=np.float32)


class OutOfScopeDetector:
    """``score(texts, dense_means)`` -> (N,) probabilities that each text is out of scope."""

    def __init__(self, config: DetectorConfig, featurizer: TextFeaturizer, bigrams: list[str],
                 dense_dim: int, params: dict[str, np.ndarray] | list[dict[str, np.ndarray]]
                 ) -> None:
        self.config = config
        self.featurizer = featurizer
        self.bigrams_ = bigrams
        self._bigram_index = {b: featurizer.num_features + i for i, b in enumerate(bigrams)}
        first = featurizer.num_features + len(bigrams)
        self._structure_index = ({t: first + i for i, t in enumerate(STRUCTURE_TOKENS)}
                                 if config.structure else None)
        self.dense_dim = dense_dim
        # each member network's parameters, float32 (see ``logits``)
        self.members = list(params) if isinstance(params, list) else [params]
        self._stacked: tuple[list[np.ndarray], StackedMembers] | None = None

    @property
    def params(self) -> dict[str, np.ndarray]:
        """The first member's parameters (a one-member detector's only ones)."""
        return self.members[0]

    @property
    def num_features(self) -> int:
        """Rows of the network's table: the featurizer's features, the bigrams, then the
        structure tokens (with ``config.structure``)."""
        return (self.featurizer.num_features + len(self.bigrams_)
                + (len(STRUCTURE_TOKENS) if self.config.structure else 0))

    # -- input ---------------------------------------------------------------------------------
    def encode(self, texts: Sequence[str]
               ) -> list[tuple[TextFeatures, np.ndarray, np.ndarray]]:
        """Each text's sparse token features, its bigram ids and its structure token ids."""
        encoded = self.featurizer.transform_many(list(texts))
        return [(features, self._bigram_ids(text), self._structure_ids(text))
                for features, text in zip(encoded, texts)]

    def _structure_ids(self, text: str) -> np.ndarray:
        if self._structure_index is None:
            return np.zeros(0, dtype=np.int64)
        return np.array([self._structure_index[t] for t in structure_tokens(text)],
                        dtype=np.int64)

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
        values = mean_logits(self.stacked().logits(self.inputs(texts, dense)))
        return 1.0 / (1.0 + np.exp(-values.astype(np.float64)))

    def stacked(self) -> StackedMembers:
        """The members side by side (``StackedMembers``), built at the first score and again
        whenever ``members`` is another list or holds other parameters (as training sets
        them)."""
        arrays = [array for params in self.members for array in params.values()]
        kept = self._stacked
        if kept is None or len(kept[0]) != len(arrays) or any(
                a is not b for a, b in zip(kept[0], arrays)):
            kept = (arrays, StackedMembers(self.members))
            self._stacked = kept
        return kept[1]

    # -- the files -----------------------------------------------------------------------------
    def save(self, folder: Path) -> None:
        """Write ``out_of_scope.json`` and the weights: the table in float16 when it holds
        float16 values (every table ``fit_detector`` trains), else in float32 (a detector
        loaded from a folder calibrated before), so nothing is ever rounded here."""
        from safetensors.numpy import save_file

        if len(self.members) != self.config.members:
            raise ModelError(f"the detector has {len(self.members)} member networks, its "
                             f"settings {self.config.members}")
        content = {"format": DETECTOR_FORMAT, "format_version": DETECTOR_VERSION,
                   "config": asdict(self.config), "dense_dim": self.dense_dim,
                   "vocabulary": self.featurizer.state(), "bigrams": self.bigrams_}
        if len(self.members) > 1:  # a one-member file stays as it always was
            content["member_files"] = [member_weights(m) for m in range(len(self.members))]
        (folder / DETECTOR_FILE).write_text(json.dumps(content, ensure_ascii=False) + "\n",
                                            encoding="utf-8")
        for member, params in enumerate(self.members):
            tensors = {key: np.ascontiguousarray(value, dtype=np.float32)
                       for key, value in params.items()}
            table = tensors[TABLE].astype(np.float16)
            if np.array_equal(table.astype(np.float32), tensors[TABLE]):
                tensors[TABLE] = table  # else a table from before float16: kept as it is
            save_file(tensors, str(folder / member_weights(member)),
                      metadata={"format": DETECTOR_FORMAT})
        for path in stale_member_files(folder, len(self.members)):
            path.unlink()  # an earlier detector's members beyond this one's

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
            # a folder calibrated before a setting existed has none: it loads with the value
            # it was fitted with (no structure tokens; no copies; its bigrams counted like
            # every n-gram, over all its training texts, with min_count)
            saved = content["config"]
            config = DetectorConfig(**{"structure": False, "object_substitution": 0.0,
                                       "members": 1,
                                       "spoken_copies": 0.0, "bigrams_of_copies": True,
                                       "bigram_min_count": saved.get("min_count", 2), **saved})
            dense_dim = int(content["dense_dim"])
            featurizer = TextFeaturizer.from_state(content["vocabulary"], str(path))
            bigrams = content["bigrams"]
        except (AttributeError, KeyError, TypeError, ValueError) as error:
            raise ModelError(f"{path}: malformed ({error})") from None
        if not isinstance(bigrams, list) or not all(isinstance(b, str) for b in bigrams) \
                or len(set(bigrams)) != len(bigrams):
            raise ModelError(f"{path}: 'bigrams' must be a list of distinct strings")
        shapes = expected_shapes(featurizer.num_features + len(bigrams)
                                 + (len(STRUCTURE_TOKENS) if config.structure else 0),
                                 dense_dim, config.hidden)
        files = [member_weights(m) for m in range(config.members)]
        if content.get("member_files", [DETECTOR_WEIGHTS]) != files:
            raise ModelError(f"{path}: 'member_files' must be {files} for its "
                             f"{config.members} member(s), got {content.get('member_files')!r}")
        return cls(config, featurizer, bigrams, dense_dim,
                   [_load_weights(folder / member_weights(m), shapes)
                    for m in range(config.members)])


def stale_member_files(folder: Path, members: int) -> list[Path]:
    """The member weights files in ``folder`` of members beyond the first ``members``."""
    keep = {member_weights(m) for m in range(members)}
    return sorted(p for p in folder.glob("out_of_scope.*.safetensors") if p.name not in keep)


def word_bigrams(text: str) -> list[str]:
    """Neighbouring pairs of word tokens (punctuation dropped), e.g. 'two pens'."""
    words = [token for token in tokenize(text) if token[0].isalnum()]
    return [f"{a} {b}" for a, b in zip(words, words[1:])]


def _inputs(encoded: list[tuple[TextFeatures, np.ndarray, np.ndarray]],
            dense: np.ndarray | None) -> DetectorInput:
    """Each text's bag: its token features and bigrams, each weighted 1 / tokens, and its
    structure tokens, each weighted 1 (present or not, whatever the sentence's length)."""
    parts_ids, parts_weights, sizes, lengths = [], [], [], []
    for features, bigrams, structure in encoded:
        scale = 1.0 / max(features.num_tokens, 1)
        parts_ids += [features.ids, bigrams, structure]
        parts_weights += [features.counts * scale, np.full(len(bigrams), scale, np.float32),
                          np.ones(len(structure), np.float32)]
        sizes.append(len(features.ids) + len(bigrams) + len(structure))
        lengths.append(math.log1p(features.num_tokens))
    ids = np.concatenate(parts_ids) if parts_ids else np.zeros(0, np.int64)
    weights = np.concatenate(parts_weights) if parts_weights else np.zeros(0, np.float32)
    sizes = np.array(sizes, dtype=np.int64)
    offsets = np.zeros(len(encoded), dtype=np.int64)
    np.cumsum(sizes[:-1], out=offsets[1:])
    lengths = np.array(lengths, dtype=np.float32)
    return DetectorInput(ids, weights.astype(np.float32), offsets, None if dense is None
                         else np.ascontiguousarray(dense, dtype=np.float32), lengths)


def _load_weights(path: Path, shapes: dict[str, tuple]) -> dict[str, np.ndarray]:
    """The weights file's tensors as float32 arrays, checked against ``shapes``: the table
    float16 (or float32, as written before float16), the others float32."""
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    if not path.is_file():
        raise ModelError(f"{path}: missing (expected the out-of-scope detector's weights)")
    try:
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as error:
        raise ModelError(f"{path}: not a readable safetensors file ({error})") from None
    if set(tensors) != set(shapes):
        raise ModelError(f"{path}: tensors {sorted(tensors)} do not match the detector "
                         f"({sorted(shapes)})")
    params = {}
    for key, tensor in tensors.items():
        if tensor.shape != shapes[key]:
            raise ModelError(f"{path}: tensor {key!r} has shape {tuple(tensor.shape)}, "
                             f"expected {shapes[key]}")
        allowed = ("float16", "float32") if key == TABLE else ("float32",)
        if tensor.dtype.name not in allowed:
            raise ModelError(f"{path}: tensor {key!r} is {tensor.dtype.name}, expected "
                             f"{' or '.join(allowed)}")
        if not np.isfinite(tensor).all():
            raise ModelError(f"{path}: tensor {key!r} contains NaN or infinite values")
        params[key] = np.ascontiguousarray(tensor, dtype=np.float32)
    return params


def config_from(updates: dict[str, Any] | None) -> DetectorConfig:
    """``DetectorConfig`` with ``updates``; ModelError naming an unknown key."""
    updates = updates or {}
    known = {f.name for f in fields(DetectorConfig)}
    unknown = sorted(set(updates) - known)
    if unknown:
        raise ModelError(f"unknown detector setting(s) {', '.join(unknown)} "
                         f"(known: {', '.join(sorted(known))})")
    return DetectorConfig(**updates)
