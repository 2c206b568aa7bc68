"""The CRF's decoding in NumPy, for one sequence: the answer path's half of
``mmintent.models.crf.CRF.decode`` (the best tag path by Viterbi, each token's marginal
probability of its tag by forward-backward), from the same emissions and transitions."""

from __future__ import annotations

import numpy as np


def decode(emissions: np.ndarray, transitions: np.ndarray) -> tuple[list[int], list[float]]:
    """emissions (T, K), transitions (K, K) -> the best path (T tag ids) and each token's
    marginal probability of its tag on it; ([], []) for no tokens.

    A sequence is a few dozen steps of K (13) tags, so the time is the NumPy calls a step, not
    the arithmetic. Viterbi's loop keeps only each step's best scores (T, K), written into
    their rows; the back pointers, the argmax of the very sums the loop took the max of, come
    after it in one call over every step, so ties go to the same (first) tag. The reductions
    are the ufuncs' own ``reduce`` (what ``ndarray.max`` and ``ndarray.sum`` call, without
    their Python wrappers); the sums, maxima and products are those of the plain
    expressions."""
    length = len(emissions)
    if length == 0:
        return [], []
    emissions = emissions.astype(np.float64)  # once: float64 + float32 is a slow casting loop
    trans = np.asarray(transitions, dtype=np.float64)
    best = np.empty_like(emissions)  # (T, K): the best path's score ending in each tag
    best[0] = emissions[0]
    total = np.empty_like(trans)
    maximum = np.maximum.reduce
    for t in range(1, length):
        np.add(best[t - 1][:, None], trans, out=total)  # (K, K): from tag i to tag j
        maximum(total, axis=0, out=best[t])
        best[t] += emissions[t]
    # (T - 1, K): the best tag before each tag at steps 1 .. T - 1
    back = (best[:-1, :, None] + trans).argmax(axis=1)
    tag = int(best[-1].argmax())
    path = [tag]
    for t in range(length - 2, -1, -1):
        tag = int(back[t, tag])
        path.append(tag)
    path.reverse()
    marginals = _marginals(emissions, trans)
    return path, marginals[np.arange(length), path].tolist()


def _marginals(emissions: np.ndarray, transitions: np.ndarray) -> np.ndarray:
    """(T, K) p(tag at t | emissions) by forward-backward: in probability space, each step
    rescaled to sum 1 (two small products a step, no logarithms), each step's result written
    into its row of alpha or beta; in log space where that underflows (emissions hundreds
    apart), with the same result."""
    length, num_tags = emissions.shape
    steps = np.exp(transitions - transitions.max())  # (K, K)
    scaled = np.exp(emissions - emissions.max(axis=1, keepdims=True))  # (T, K), max 1 a row
    alpha = np.empty((length, num_tags))
    beta = np.empty((length, num_tags))
    alphas, betas, rows = list(alpha), list(beta), list(scaled)  # row views, made once
    weighted = np.empty(num_tags)
    add, divide = np.add.reduce, np.divide
    with np.errstate(divide="ignore", invalid="ignore", under="ignore"):
        divide(rows[0], add(rows[0]), out=alphas[0])
        for t in range(1, length):
            forward = alphas[t]
            np.matmul(alphas[t - 1], steps, out=forward)
            forward *= rows[t]
            divide(forward, add(forward), out=forward)
        betas[-1].fill(1.0 / num_tags)
        for t in range(length - 2, -1, -1):
            backward = betas[t]
            np.multiply(rows[t + 1], betas[t + 1], out=weighted)
            np.matmul(steps, weighted, out=backward)
            divide(backward, add(backward), out=backward)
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
