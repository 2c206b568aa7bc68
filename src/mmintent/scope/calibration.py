"""Calibrated confidences and the measures of a detector: temperature scaling, expected
calibration error, reliability bins, AUROC, FPR at 95 % TPR, and thresholds chosen to a budget.

Temperature scaling (Guo et al. 2017) divides the scores by one learned T > 0 before the
softmax: it keeps every ranking (so the 16-way accuracy is unchanged) and moves only how sure
the confidences are, fitted by the negative log-likelihood of held-out rows. One temperature
moves every confidence the same way; DIET-M is well calibrated where it is sure (the top bin
holds 91 % of the rows) and under-confident in between (rows at 0.6 are right 9 times in 10),
which no temperature fixes. So after it, the top confidence goes through an isotonic map
(pool-adjacent-violators on the valid rows, Zadrozny & Elkan 2002), the other confidences
scaled to keep the sum 1: monotone, so the ranking and the accuracy stay as they are.
"""

from __future__ import annotations

import math

import numpy as np

ECE_BINS = 15  # equal-width confidence bins of the expected calibration error [Guo et al.]


def softmax(scores: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    """(N, K) scores -> (N, K) probabilities of ``scores / temperature``."""
    scaled = np.asarray(scores, dtype=np.float64) / temperature
    scaled -= scaled.max(axis=1, keepdims=True)
    exp = np.exp(scaled)
    return exp / exp.sum(axis=1, keepdims=True)


def negative_log_likelihood(scores: np.ndarray, labels: np.ndarray, temperature: float) -> float:
    """Mean NLL of ``labels`` (N,) under ``softmax(scores / temperature)``."""
    import torch

    tensor = torch.as_tensor(np.asarray(scores, dtype=np.float64)) / temperature
    return float(torch.nn.functional.cross_entropy(tensor, torch.as_tensor(labels)))


def fit_temperature(scores: np.ndarray, labels: np.ndarray) -> float:
    """The T > 0 that minimises the NLL of ``labels`` (N,) under ``scores`` (N, K) / T: a
    one-dimensional convex problem in log T, solved by golden-section search on
    [1/100, 100] (deterministic, no learning rate to tune)."""
    if len(labels) == 0:
        raise ValueError("fitting a temperature needs at least one labelled row")
    import torch

    tensor = torch.as_tensor(np.asarray(scores, dtype=np.float64))
    target = torch.as_tensor(np.asarray(labels, dtype=np.int64))

    def loss(log_t: float) -> float:
        return float(torch.nn.functional.cross_entropy(tensor / math.exp(log_t), target))

    low, high = math.log(0.01), math.log(100.0)
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = high - ratio * (high - low), low + ratio * (high - low)
    loss_a, loss_b = loss(a), loss(b)
    for _ in range(80):  # the bracket shrinks to 1e-16 of its width
        if loss_a <= loss_b:
            high, b, loss_b = b, a, loss_a
            a = high - ratio * (high - low)
            loss_a = loss(a)
        else:
            low, a, loss_a = a, b, loss_b
            b = low + ratio * (high - low)
            loss_b = loss(b)
    return float(math.exp((low + high) / 2.0))


def reliability_bins(confidence: np.ndarray, correct: np.ndarray,
                     bins: int = ECE_BINS) -> list[dict[str, float]]:
    """Per equal-width confidence bin (lower edge exclusive, the first bin includes 0): its
    edges, row count, mean confidence and accuracy (None where empty)."""
    confidence = np.asarray(confidence, dtype=np.float64)
    correct = np.asarray(correct, dtype=np.float64)
    edges = np.linspace(0.0, 1.0, bins + 1)
    index = np.clip(np.searchsorted(edges, confidence, side="left") - 1, 0, bins - 1)
    out = []
    for b in range(bins):
        members = index == b
        count = int(members.sum())
        out.append({"low": float(edges[b]), "high": float(edges[b + 1]), "count": count,
                    "confidence": float(confidence[members].mean()) if count else None,
                    "accuracy": float(correct[members].mean()) if count else None})
    return out


def expected_calibration_error(confidence: np.ndarray, correct: np.ndarray,
                               bins: int = ECE_BINS) -> float:
    """ECE: the row-weighted mean |accuracy - confidence| over equal-width bins."""
    total = len(confidence)
    if total == 0:
        return float("nan")
    return float(sum(b["count"] / total * abs(b["accuracy"] - b["confidence"])
                     for b in reliability_bins(confidence, correct, bins) if b["count"]))


def auroc(positive: np.ndarray, negative: np.ndarray) -> float:
    """Area under the ROC curve of scores where ``positive`` rows should score higher:
    the probability that a random positive outscores a random negative (ties count half)."""
    positive, negative = np.asarray(positive, np.float64), np.asarray(negative, np.float64)
    if len(positive) == 0 or len(negative) == 0:
        return float("nan")
    scores = np.concatenate([positive, negative])
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores), dtype=np.float64)
    sorted_scores = scores[order]
    # average ranks over ties
    starts = np.flatnonzero(np.r_[True, sorted_scores[1:] != sorted_scores[:-1]])
    ends = np.r_[starts[1:], len(scores)]
    for start, end in zip(starts, ends):
        ranks[order[start:end]] = (start + end + 1) / 2.0
    rank_sum = ranks[:len(positive)].sum()
    return float((rank_sum - len(positive) * (len(positive) + 1) / 2.0)
                 / (len(positive) * len(negative)))


def fpr_at_tpr(positive: np.ndarray, negative: np.ndarray, tpr: float = 0.95) -> float:
    """The share of ``negative`` rows at or above the score that keeps ``tpr`` of
    ``positive`` rows at or above it (FPR at 95 % TPR by default)."""
    positive, negative = np.asarray(positive, np.float64), np.asarray(negative, np.float64)
    if len(positive) == 0 or len(negative) == 0:
        return float("nan")
    keep = int(math.ceil(tpr * len(positive)))
    threshold = np.sort(positive)[::-1][keep - 1]
    return float((negative >= threshold).mean())


# How far a threshold stays from a score beyond which no other lies: well above the float32
# rounding of a score (about 1e-7), far below any difference that matters.
ROUNDING_MARGIN = 1e-6


def threshold_for_budget(scores: np.ndarray, budget: float) -> float:
    """A threshold t with at most ``budget`` (a share) of ``scores`` at or above t, as low as
    that allows: halfway between the highest score left below it and the next higher score
    (ROUNDING_MARGIN above the highest score when nothing may be flagged). The rule "flag when score >=
    t" then flags as much as the budget allows on these rows, and no row's score lies on the
    threshold, where float rounding (the NumPy answer path against torch) would decide."""
    values = np.sort(np.asarray(scores, dtype=np.float64))
    if len(values) == 0:
        raise ValueError("choosing a threshold needs at least one score")
    allowed = int(math.floor(budget * len(values) + 1e-9))  # rows that may be flagged
    if allowed >= len(values):
        return 0.0
    # flagging "score >= t" flags at most `allowed` rows when t is above values[-allowed-1]
    below = values[len(values) - allowed - 1]
    higher = values[values > below]
    if len(higher) == 0:
        return float(min(below + ROUNDING_MARGIN, 1.0))
    return float(below + (higher[0] - below) / 2)


def floor_for_budget(scores: np.ndarray, budget: float) -> float:
    """A threshold t with at most ``budget`` (a share) of ``scores`` below t, as high as that
    allows: halfway between the lowest score left at or above it and the next lower score
    (ROUNDING_MARGIN below that lowest score when none is lower). The rule "flag when score < t" then flags
    as much as the budget allows on these rows, and no row's score lies on the threshold."""
    values = np.sort(np.asarray(scores, dtype=np.float64))
    if len(values) == 0:
        raise ValueError("choosing a threshold needs at least one score")
    allowed = int(math.floor(budget * len(values) + 1e-9))
    if allowed >= len(values):
        return 1.0
    kept = values[allowed]
    lower = values[values < kept]
    if len(lower) == 0:
        return float(max(kept - ROUNDING_MARGIN, 0.0))
    return float(lower[-1] + (kept - lower[-1]) / 2)


def fit_top_map(confidence: np.ndarray, correct: np.ndarray, min_rows: int = 50
                ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """An isotonic map of the top confidence to the share of correct rows: pool adjacent
    violators over the rows sorted by confidence, starting from blocks of at least
    ``min_rows`` rows (a block's accuracy must rest on enough rows). Returns the knots (block
    mean confidence, block accuracy), increasing; ``apply_top_map`` interpolates them."""
    order = np.argsort(np.asarray(confidence, dtype=np.float64), kind="stable")
    x = np.asarray(confidence, dtype=np.float64)[order]
    y = np.asarray(correct, dtype=np.float64)[order]
    if len(x) == 0:
        raise ValueError("an isotonic map needs at least one row")
    blocks = []  # [sum_x, sum_y, count]
    for start in range(0, len(x), min_rows):
        blocks.append([x[start:start + min_rows].sum(), y[start:start + min_rows].sum(),
                       len(x[start:start + min_rows])])
    if len(blocks) > 1 and blocks[-1][2] < min_rows:  # the last short block joins its neighbour
        tail = blocks.pop()
        blocks[-1] = [a + b for a, b in zip(blocks[-1], tail)]
    merged: list[list[float]] = []
    for block in blocks:
        merged.append(block)
        while len(merged) > 1 and merged[-2][1] / merged[-2][2] >= merged[-1][1] / merged[-1][2]:
            last = merged.pop()
            merged[-1] = [a + b for a, b in zip(merged[-1], last)]
    xs = tuple(float(b[0] / b[2]) for b in merged)
    ys = tuple(float(b[1] / b[2]) for b in merged)
    return xs, ys


def apply_top_map(probabilities: np.ndarray, knots: tuple[tuple[float, ...], tuple[float, ...]]
                  ) -> np.ndarray:
    """(N, K) probabilities with each row's top confidence mapped through ``knots`` (flat
    beyond the ends) and the others scaled to keep the sum 1; a row whose mapped top would no
    longer be the largest keeps its probabilities (the ranking never changes)."""
    probabilities = np.asarray(probabilities, dtype=np.float64)
    top_index = probabilities.argmax(axis=1)
    rows = np.arange(len(probabilities))
    top = probabilities[rows, top_index]
    mapped = np.interp(top, knots[0], knots[1])
    rest = np.clip(1.0 - top, 1e-12, None)
    scale = np.where(top < 1.0, (1.0 - mapped) / rest, 0.0)
    out = probabilities * scale[:, None]
    out[rows, top_index] = mapped
    second = np.sort(out, axis=1)[:, -2] if out.shape[1] > 1 else np.zeros(len(out))
    keep = (mapped < second) | (top >= 1.0)
    out[keep] = probabilities[keep]
    return out
