"""The seeded choices of the dataset: which scenes go to train / valid / test, and which train
annotations contribute multi-intent commands (the augmentation ratio of the paper's Table 4).

Both are functions of the seed and of the data's identity (scene names, trial ids), never of
the order in which files were read.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from mmintent.core.errors import DataError

SPLIT_NAMES: tuple[str, ...] = ("train", "valid", "test")
SPLIT_FRACTIONS: tuple[float, ...] = (0.70, 0.15, 0.15)  # of the instances (docs/dataset.md)
_SPLIT_STREAM = 0x5B117  # tells the split's generator apart from other uses of the seed


def assign_scenes(
    sizes: Mapping[str, int], seed: int, fractions: Sequence[float] = SPLIT_FRACTIONS,
    orders: int = 24,
) -> dict[str, str]:
    """Assign whole scenes to train / valid / test so that the summed ``sizes`` (instances per
    scene) come as close as possible to ``fractions`` of the total: for ``orders`` seeded
    orders of the scenes, fill greedily (each scene to the split farthest below its target),
    then improve by moving and swapping single scenes; keep the best (the first on ties).
    Returns scene -> split name. DataError if there are fewer scenes than splits."""
    scenes = sorted(sizes)
    if len(scenes) < len(SPLIT_NAMES):
        raise DataError(
            f"an environment-disjoint train/valid/test split needs at least {len(SPLIT_NAMES)} "
            f"scenes, found {len(scenes)} ({', '.join(scenes) or 'none'}); "
            "use --single-split NAME to put everything into one split")
    weights = np.array([sizes[scene] for scene in scenes], dtype=np.int64)
    targets = np.asarray(fractions, dtype=np.float64) * weights.sum()
    rng = np.random.default_rng(np.random.SeedSequence([seed, _SPLIT_STREAM]))
    best, best_error = None, math.inf
    for _ in range(orders):
        assignment = _greedy(weights, targets, rng.permutation(len(scenes)))
        error = _improve(weights, targets, assignment)
        if error < best_error - 1e-9:
            best, best_error = assignment.copy(), error
    return {scene: SPLIT_NAMES[int(split)] for scene, split in zip(scenes, best, strict=True)}


def _greedy(weights: np.ndarray, targets: np.ndarray, order: np.ndarray) -> np.ndarray:
    assignment = np.zeros(len(weights), dtype=np.int64)
    totals = np.zeros(len(targets))
    for index in order:
        split = int(np.argmax(targets - totals))
        assignment[index] = split
        totals[split] += weights[index]
    return assignment


def _improve(weights: np.ndarray, targets: np.ndarray, assignment: np.ndarray) -> float:
    """Local search in place: single moves, then pairwise swaps, while either helps."""
    sizes = [int(weight) for weight in weights]
    goal = [float(target) for target in targets]
    splits = [int(split) for split in assignment]
    totals = [0.0] * len(goal)
    members = [0] * len(goal)
    for size, split in zip(sizes, splits, strict=True):
        totals[split] += size
        members[split] += 1

    empty_penalty = float(sum(sizes)) + 1.0  # an empty split is worse than any imbalance

    def error_after(changes: dict[int, float], moved: dict[int, int] | None = None) -> float:
        error = 0.0
        for s in range(len(goal)):
            error += abs(totals[s] + changes.get(s, 0.0) - goal[s])
            if members[s] + (moved or {}).get(s, 0) == 0:
                error += empty_penalty
        return error

    error = error_after({})
    improved = True
    while improved and error > 1e-9:
        improved = False
        for index, size in enumerate(sizes):
            old = splits[index]
            if members[old] == 1:
                continue
            for split in range(len(goal)):
                if split == old:
                    continue
                new_error = error_after({old: -size, split: size}, {old: -1, split: 1})
                if new_error < error - 1e-9:
                    totals[old] -= size
                    totals[split] += size
                    members[old] -= 1
                    members[split] += 1
                    splits[index], error, improved = split, new_error, True
                    break
        for first, first_size in enumerate(sizes):
            for second in range(first + 1, len(sizes)):
                a, b, delta = splits[first], splits[second], first_size - sizes[second]
                if a == b or delta == 0:
                    continue
                new_error = error_after({a: -delta, b: delta})
                if new_error < error - 1e-9:
                    totals[a] -= delta
                    totals[b] += delta
                    splits[first], splits[second] = b, a
                    error, improved = new_error, True
    assignment[:] = splits
    return error if min(members) > 0 else math.inf


def choose_augmented(
    annotations: Iterable[tuple[str, int]], augment_pct: float, seed: int
) -> set[tuple[str, int]]:
    """The (trial_id, ann_idx) pairs, a seeded ``augment_pct`` percent of ``annotations``
    (rounded half up), whose multi-intent commands are kept. Each annotation's rank is a
    SHA-256 digest of the seed and its identity, so the choice at 10 % is part of the one at
    50 %, and does not depend on the order of ``annotations``."""
    keys = sorted(set(annotations))
    count = math.floor(len(keys) * augment_pct / 100.0 + 0.5)
    ranked = sorted(
        keys, key=lambda key: hashlib.sha256(f"{seed}/augment/{key[0]}/{key[1]}".encode()).digest()
    )
    return set(ranked[:count])
