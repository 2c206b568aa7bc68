"""Training the out-of-scope detector (``mmintent.scope.detector``): its network in torch.

``fit_detector`` trains ``DetectorNet`` and returns an ``OutOfScopeDetector`` holding the
network's parameters as NumPy arrays, the n-gram table rounded to float16 (the stored form).

An ensemble (``DetectorConfig.members`` k > 1) is trained as one network of k blocks side by
side: k tables of ``hidden`` columns, k dense maps, k output units, each block reading only its
own columns and with its own loss, so each member learns what it would alone, from its own
initialisation (a generator seeded by a SHA-256 of the seed and the member) and its own dropout;
the members share the batches (the same texts in the same order), whose building is most of an
epoch's time, so k members of width 64 / k cost about what one of width 64 does. Each member
keeps its own epoch best on valid. A one-member detector is trained exactly as before.
"""

from __future__ import annotations

import hashlib
import math
from collections import Counter
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from mmintent.models.features import FeatureConfig, TextFeaturizer
from mmintent.scope.detector import (
    TABLE, DetectorConfig, DetectorInput, OutOfScopeDetector, _inputs, mean_logits,
    word_bigrams,
)
from mmintent.scope.detector import logits as logits_of
from mmintent.scope.structure import STRUCTURE_TOKENS


class DetectorNet(nn.Module):
    """Sentence bag (+ dense mean, + log length) -> hidden ReLU -> a logit per member (k = 
    ``config.members`` blocks of ``config.hidden`` units side by side, each its own output)."""

    def __init__(self, num_features: int, dense_dim: int, config: DetectorConfig) -> None:
        super().__init__()
        k, width, rows = config.members, config.hidden, max(num_features, 1)
        self.members, self.width = k, width
        self.table = nn.Parameter(torch.randn(rows, width * k) * 0.05)
        self.dense = nn.Linear(dense_dim, width * k, bias=False) if dense_dim else None
        self.length = nn.Parameter(torch.zeros(width * k))
        self.bias = nn.Parameter(torch.zeros(width * k))
        self.dropout = nn.Dropout(config.dropout)
        self.out = nn.Linear(width, k)  # member m's output unit: out.weight[m], out.bias[m]
        if k > 1:  # each member initialised as a one-member network, from its own generator
            with torch.no_grad():
                for m in range(k):
                    generator = torch.Generator().manual_seed(member_seed(config.seed, m))
                    block = slice(m * width, (m + 1) * width)
                    self.table[:, block] = torch.randn(rows, width, generator=generator) * 0.05
                    if self.dense is not None:  # nn.Linear's default: U(+-1 / sqrt(fan in))
                        bound = 1 / math.sqrt(dense_dim)
                        self.dense.weight[block] = torch.empty(width, dense_dim).uniform_(
                            -bound, bound, generator=generator)
                    bound = 1 / math.sqrt(width)
                    self.out.weight[m] = torch.empty(width).uniform_(-bound, bound,
                                                                     generator=generator)
                    self.out.bias[m] = torch.empty(()).uniform_(-bound, bound,
                                                                generator=generator)

    def forward(self, ids: torch.Tensor, weights: torch.Tensor, offsets: torch.Tensor,
                dense: torch.Tensor | None, log_length: torch.Tensor) -> torch.Tensor:
        """ids, weights (I,), offsets (B,), dense (B, D) or None, log_length (B,) -> (B, k)."""
        hidden = F.embedding_bag(ids, self.table, offsets, mode="sum",
                                 per_sample_weights=weights)  # (B, k H)
        if self.dense is not None and dense is not None:
            hidden = hidden + self.dense(dense)
        hidden = self.dropout(F.relu(hidden + log_length[:, None] * self.length + self.bias))
        if self.members == 1:
            return self.out(hidden)  # (B, 1)
        blocks = hidden.view(len(hidden), self.members, self.width)  # (B, k, H)
        return (blocks * self.out.weight).sum(dim=2) + self.out.bias  # (B, k)


def member_seed(seed: int, member: int) -> int:
    """The initialisation seed of an ensemble's member, from a SHA-256 of the detector's seed
    and the member's number."""
    digest = hashlib.sha256(f"out-of-scope detector {seed} member {member}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def fit_detector(
    texts: Sequence[str], labels: np.ndarray, weights: np.ndarray, dense: np.ndarray | None,
    valid_texts: Sequence[str], valid_labels: np.ndarray, valid_groups: np.ndarray,
    valid_dense: np.ndarray | None, config: DetectorConfig = DetectorConfig(),
    copies: np.ndarray | None = None,
) -> tuple[OutOfScopeDetector, list[dict[str, float]]]:
    """Train a detector on ``texts`` (N,) with ``labels`` (1 = out of scope), per-text loss
    ``weights`` and the classifier's dense means ``dense`` (N, D) or None. After each epoch it
    is scored on the valid texts: the mean over ``valid_groups`` (a group id per out-of-scope
    valid text, e.g. its source; -1 for in-scope) of the AUROC of that group against the
    in-scope texts; the best epoch is kept, its n-gram table rounded to float16 (as stored).
    ``copies`` (N,) bool marks the texts that are copies of others (object substitution,
    spoken copies; None: none are), whose bigrams get no id of their own unless
    ``config.bigrams_of_copies`` (``select_bigrams``). With ``config.members`` k > 1 the k
    members are trained side by side (the module docstring), each keeping its own best epoch;
    the history's AUROC is then the ensemble's, each member's beside it. Returns the detector
    and the per-epoch history."""
    from mmintent.scope.calibration import auroc

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    featurizer = TextFeaturizer(FeatureConfig(min_count=config.min_count)).fit(texts)
    bigrams = select_bigrams(texts, config, copies)
    dense_dim = 0 if dense is None else int(dense.shape[1])
    structure = len(STRUCTURE_TOKENS) if config.structure else 0
    net = DetectorNet(featurizer.num_features + len(bigrams) + structure, dense_dim, config)
    detector = OutOfScopeDetector(config, featurizer, bigrams, dense_dim, member_params(net))
    encoded = detector.encode(texts)
    valid_batch = detector.inputs(valid_texts, valid_dense)  # featurised once, for every epoch
    optimizer = torch.optim.Adam(net.parameters(), lr=config.learning_rate,
                                 weight_decay=config.weight_decay)
    target = torch.as_tensor(labels, dtype=torch.float32)
    weight = torch.as_tensor(weights / weights.mean(), dtype=torch.float32)
    k = config.members
    history, best, best_state = [], [-math.inf] * k, [None] * k
    groups = sorted(set(valid_groups[valid_labels == 1].tolist()))

    def mean_group_auroc(values: np.ndarray) -> float:
        scores = 1.0 / (1.0 + np.exp(-values.astype(np.float64)))
        in_scope = scores[valid_labels == 0]
        return float(np.mean([auroc(scores[valid_groups == g], in_scope) for g in groups]))

    for epoch in range(config.epochs):
        net.train()
        order = rng.permutation(len(encoded))
        total = 0.0
        for start in range(0, len(order), config.batch_size):
            chunk = order[start:start + config.batch_size]
            batch = to_tensors(_inputs([encoded[i] for i in chunk],
                                       None if dense is None else dense[chunk]))
            logits = net(batch.ids, batch.weights, batch.offsets, batch.dense, batch.log_length)
            if k == 1:
                loss = (F.binary_cross_entropy_with_logits(
                    logits[:, 0], target[chunk], reduction="none") * weight[chunk]).mean()
            else:  # each member's own loss, as if alone: their sum
                loss = (F.binary_cross_entropy_with_logits(
                    logits, target[chunk, None].expand(-1, k), reduction="none")
                    * weight[chunk, None]).mean(dim=0).sum()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(chunk) / k
        net.eval()
        members = member_params(net)
        values = [logits_of(params, valid_batch) for params in members]
        entry = {"epoch": epoch + 1, "loss": total / len(order),
                 "valid_mean_group_auroc": mean_group_auroc(mean_logits(values))}
        member_values = [entry["valid_mean_group_auroc"]]  # one member's is the ensemble's
        if k > 1:
            member_values = [mean_group_auroc(v) for v in values]
            entry["members_valid_mean_group_auroc"] = member_values
        history.append(entry)
        for m, value in enumerate(member_values):
            if value > best[m]:
                best[m] = value
                best_state[m] = {key: v.copy() for key, v in members[m].items()}
    final = member_params(net)
    # each member's best epoch, its table as stored (float16), before any threshold is fitted
    detector.members = [{key: (as_stored(v) if key == TABLE else v.copy()) for key, v in
                         (state if state is not None else final[m]).items()}
                        for m, state in enumerate(best_state)]
    return detector, history


def select_bigrams(texts: Sequence[str], config: DetectorConfig,
                   copies: np.ndarray | None = None) -> list[str]:
    """The bigrams that get an id, sorted: those of at least ``config.bigram_min_count``
    distinct texts, counted over the texts that are no copy (``copies`` (N,) bool marks the
    copies; None: every text is an original) unless ``config.bigrams_of_copies``."""
    if copies is not None and len(copies) != len(texts):
        raise ValueError(f"copies marks {len(copies)} texts, expected {len(texts)}")
    if not config.word_bigrams:
        return []
    counted = texts
    if copies is not None and not config.bigrams_of_copies:
        counted = [text for text, copy in zip(texts, copies) if not copy]
    pair_counts: Counter[str] = Counter()
    for text in set(counted):
        pair_counts.update(word_bigrams(text))
    return sorted(b for b, n in pair_counts.items() if n >= config.bigram_min_count)


def net_params(net: DetectorNet) -> dict[str, np.ndarray]:
    """The network's parameters as float32 arrays (views: they follow the training)."""
    return {key: value.detach().numpy() for key, value in net.state_dict().items()}


def member_params(net: DetectorNet) -> list[dict[str, np.ndarray]]:
    """Each member's parameters as a one-member network's (``detector.logits``): views of the
    network's for one member, copies of its block for several."""
    params = net_params(net)
    if net.members == 1:
        return [params]
    members = []
    for m in range(net.members):
        block = slice(m * net.width, (m + 1) * net.width)
        member = {TABLE: params[TABLE][:, block], "length": params["length"][block],
                  "bias": params["bias"][block], "out.weight": params["out.weight"][m:m + 1],
                  "out.bias": params["out.bias"][m:m + 1]}
        if "dense.weight" in params:
            member["dense.weight"] = params["dense.weight"][block]
        members.append({key: np.ascontiguousarray(v) for key, v in member.items()})
    return members


def as_stored(table: np.ndarray) -> np.ndarray:
    """The table rounded to float16 (as the weights file holds it), as float32."""
    return torch.from_numpy(np.ascontiguousarray(table)).half().float().numpy()


def to_tensors(batch: DetectorInput) -> DetectorInput:
    """The batch as torch tensors, for the training network."""
    return DetectorInput(torch.from_numpy(batch.ids), torch.from_numpy(batch.weights),
                         torch.from_numpy(batch.offsets),
                         None if batch.dense is None else torch.from_numpy(batch.dense),
                         torch.from_numpy(batch.log_length))
