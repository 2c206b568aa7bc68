"""Training the out-of-scope detector (``mmintent.scope.detector``): its network in torch.

``fit_detector`` trains ``DetectorNet`` and returns an ``OutOfScopeDetector`` holding the
network's parameters as NumPy arrays, the n-gram table rounded to float16 (the stored form).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from mmintent.models.features import FeatureConfig, TextFeaturizer
from mmintent.scope.detector import (
    DetectorConfig, DetectorInput, OutOfScopeDetector, _inputs, word_bigrams,
)
from mmintent.scope.structure import STRUCTURE_TOKENS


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
    ``config.bigrams_of_copies`` (``select_bigrams``). Returns the detector and the per-epoch
    history."""
    from mmintent.scope.calibration import auroc

    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    featurizer = TextFeaturizer(FeatureConfig(min_count=config.min_count)).fit(texts)
    bigrams = select_bigrams(texts, config, copies)
    dense_dim = 0 if dense is None else int(dense.shape[1])
    structure = len(STRUCTURE_TOKENS) if config.structure else 0
    net = DetectorNet(featurizer.num_features + len(bigrams) + structure, dense_dim, config)
    detector = OutOfScopeDetector(config, featurizer, bigrams, dense_dim, net_params(net))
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
            batch = to_tensors(_inputs([encoded[i] for i in chunk],
                                       None if dense is None else dense[chunk]))
            logits = net(batch.ids, batch.weights, batch.offsets, batch.dense, batch.log_length)
            loss = (F.binary_cross_entropy_with_logits(logits, target[chunk], reduction="none")
                    * weight[chunk]).mean()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(chunk)
        net.eval()
        detector.params = net_params(net)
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
    with torch.no_grad():  # the table as stored (float16), before any threshold is fitted
        net.table.copy_(net.table.half().float())
    detector.params = {key: value.copy() for key, value in net_params(net).items()}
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


def to_tensors(batch: DetectorInput) -> DetectorInput:
    """The batch as torch tensors, for the training network."""
    return DetectorInput(torch.from_numpy(batch.ids), torch.from_numpy(batch.weights),
                         torch.from_numpy(batch.offsets),
                         None if batch.dense is None else torch.from_numpy(batch.dense),
                         torch.from_numpy(batch.log_length))
