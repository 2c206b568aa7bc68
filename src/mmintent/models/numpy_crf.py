"""The CRF's decoding in NumPy, for one sequence: the answer path's half of
``mmintent.models.crf.CRF.decode`` (the best tag path by Viterbi, each token's marginal
probability of its tag by forward-backward), from the same emissions and transitions."""

from __future__ import annotations

import numpy as np


def decode(emissions: np.ndarray, transitions: np.ndarray) -> tuple[list[int], list[float]]:
    """emissions (T, K), transitions (K, K) -> the best path (T tag ids) and each token's
    marginal probability of its tag on it; ([], []) for no tokens."""
    length = len(emissions)
    if length == 0:
        return [], []
    emissions = emissions.astype(np.float64)  # once: float64 + float32 is a slow casting loop
    score = emissions[0]
    trans = transitions.astype(np.float64)
    back = np.empty((length, emissions.shape[1]), dtype=np.int64)
    total = np.empty_like(trans)
    for t in range(1, length):
        np.add(score[:, None], trans, out=total)  # (K, K): from tag i to tag j
        back[t] = total.argmax(axis=0)
        score = total.max(axis=0)
        score += emissions[t]
    tag = int(score.argmax())
    path = [tag]
    for t in range(length - 1, 0, -1):
        tag = int(back[t, tag])
        path.append(tag)
    path.reverse()
    marginals = _marginals(emissions, trans)
    return path, [float(marginals[t, path[t]]) for t in range(length)]


def _marginals(emissions: np.ndarray, transitions: np.ndarray) -> np.ndarray:
    """(T, K) p(tag at t | emissions) by forward-backward: in probability space, each step
    rescaled to sum 1 (two small products a step, no logarithms); in log space where that
    underflows (emissions hundreds apart), with the same result."""
    length, num_tags = emissions.shape
    steps = np.exp(transitions - transitions.max())  # (K, K)
    scaled = np.exp(emissions - emissions.max(axis=1, keepdims=True))  # (T, K), max 1 a row
    alpha = np.empty((length, num_tags))
    beta = np.empty((length, num_tags))
    with np.errstate(divide="ignore", invalid="ignore", under="ignore"):
        forward = scaled[0] / scaled[0].sum()
        alpha[0] = forward
        for t in range(1, length):
            forward = (forward @ steps) * scaled[t]
            forward /= forward.sum()
            alpha[t] = forward
        backward = np.full(num_tags, 1.0 / num_tags)
        beta[-1] = backward
        for t in range(length - 2, -1, -1):
            backward = steps @ (scaled[t + 1] * backward)
            backward /= backward.sum()
            beta[t] = backward
        product = alpha * beta
        total = product.sum(axis=1, keepdims=True)
    if not (np.isfinite(product).all() and (total > 0).all()):
        return _log_marginals(emissions, transitions)
    return product / total


def _log_marginals(emissions: np.ndarray, transitions: np.ndarray) -> np.ndarray:
    """(T, K) p(tag at t | emissions), forward-backward in log space."""
    length, num_tags = emissions.shape
    alpha = np.empty((length, num_tags))
    beta = np.zeros((length, num_tags))
    alpha[0] = emissions[0]
    for t in range(1, length):
        alpha[t] = _logsumexp(alpha[t - 1][:, None] + transitions, axis=0) + emissions[t]
    for t in range(length - 2, -1, -1):
        beta[t] = _logsumexp(transitions + (emissions[t + 1] + beta[t + 1])[None, :], axis=1)
    log_z = _logsumexp(alpha[-1], axis=0)
    return np.exp(alpha + beta - log_z)


def _logsumexp(x: np.ndarray, axis: int) -> np.ndarray:
    top = x.max(axis=axis, keepdims=True)
    return (top + np.log(np.exp(x - top).sum(axis=axis, keepdims=True))).squeeze(axis)
