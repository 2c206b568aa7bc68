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
    score = emissions[0].astype(np.float64)
    trans = transitions.astype(np.float64)
    back = np.empty((length, emissions.shape[1]), dtype=np.int64)
    for t in range(1, length):
        total = score[:, None] + trans  # (K, K): from tag i to tag j
        back[t] = total.argmax(axis=0)
        score = total.max(axis=0) + emissions[t]
    tag = int(score.argmax())
    path = [tag]
    for t in range(length - 1, 0, -1):
        tag = int(back[t, tag])
        path.append(tag)
    path.reverse()
    marginals = _marginals(emissions.astype(np.float64), trans)
    return path, [float(marginals[t, path[t]]) for t in range(length)]


def _marginals(emissions: np.ndarray, transitions: np.ndarray) -> np.ndarray:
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
