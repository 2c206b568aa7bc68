"""Batches of one epoch, as Rasa makes them (or grouped by text), and the epoch schedules.

- batch size growing linearly from the first to the last epoch (Rasa's ``linear`` schedule);
- "balanced": every stretch of a batch mixes all intents (Rasa's balanced batching);
- "texts": whole texts with all their rows, so the text encoder runs once per text;
- length bucketing: rows of similar length share a batch, cutting padded positions.
"""

from __future__ import annotations

import numpy as np

from mmintent.models.inputs import EncodedRows
from mmintent.training.config import TrainConfig


def linear_batch_size(epoch: int, config: TrainConfig) -> int:
    """Rasa's schedule: from batch_size_start at the first to batch_size_end at the last epoch."""
    if config.epochs <= 1:
        return config.batch_size_start
    step = (config.batch_size_end - config.batch_size_start) / (config.epochs - 1)
    return int(config.batch_size_start + epoch * step)


def epoch_learning_rate(epoch: int, config: TrainConfig) -> float:
    """The learning rate of ``epoch`` (0-based): constant, or linear to final_learning_rate."""
    if config.final_learning_rate is None or config.epochs <= 1:
        return config.learning_rate
    share = epoch / (config.epochs - 1)
    return config.learning_rate + share * (config.final_learning_rate - config.learning_rate)


def make_batches(rows: EncodedRows, batch_size: int, config: TrainConfig,
                 rng: np.random.Generator) -> list[np.ndarray]:
    """One epoch's batches of row indices (about ``batch_size`` rows each)."""
    lengths = rows.row_lengths()
    if config.batch_strategy == "texts":
        return text_batches(rows.text_index, lengths, batch_size, config.length_buckets, rng)
    if config.batch_strategy == "balanced":
        order = balanced_order(rows.labels, batch_size, rng)
    else:
        order = rng.permutation(len(rows))
    if config.length_buckets > 1:  # fewer padded positions: similar lengths share a batch
        run = batch_size * config.length_buckets
        order = np.concatenate([chunk[np.argsort(lengths[chunk], kind="stable")]
                                for chunk in np.split(order, range(run, len(order), run))])
    batches = [order[i:i + batch_size] for i in range(0, len(order), batch_size)]
    if config.length_buckets > 1:
        batches = [batches[i] for i in rng.permutation(len(batches))]
    return batches


def text_batches(text_index: np.ndarray, lengths: np.ndarray, batch_size: int, buckets: int,
                 rng: np.random.Generator) -> list[np.ndarray]:
    """Batches of whole texts: every unique text once per epoch with all its rows (scenes).

    The text encoder then runs once per text for all its rows; texts are shuffled, sorted by
    length within runs of ``buckets`` batches, and the batches shuffled.
    """
    by_text = np.argsort(text_index, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(text_index[by_text]) != 0])
    groups = np.split(by_text, starts[1:])  # row indices of each unique text
    order = rng.permutation(len(groups))
    sizes = np.array([len(groups[g]) for g in order])
    rows_per_text = max(sizes.mean(), 1.0)
    run = max(int(batch_size * max(buckets, 1) / rows_per_text), 1)
    if buckets > 1:
        text_lengths = np.array([lengths[groups[g][0]] for g in order])
        order = np.concatenate([chunk[np.argsort(text_lengths[i:i + run], kind="stable")]
                                for i, chunk in zip(range(0, len(order), run),
                                                    np.split(order, range(run, len(order), run)))])
    batches, current, count = [], [], 0
    for g in order:
        current.append(groups[g])
        count += len(groups[g])
        if count >= batch_size:
            batches.append(np.concatenate(current))
            current, count = [], 0
    if current:
        batches.append(np.concatenate(current))
    return [batches[i] for i in rng.permutation(len(batches))]


def balanced_order(labels: np.ndarray, batch_size: int, rng: np.random.Generator) -> np.ndarray:
    """Rows reordered so that each stretch of ``batch_size`` holds every intent.

    Each round takes from every intent about its share of a batch plus one, cycling through its
    shuffled rows; an intent that has been used up once takes part only every other round.
    The epoch ends when every intent has been used up at least once (as Rasa's balancing).
    """
    classes = np.unique(labels)
    pools = [rng.permutation(np.flatnonzero(labels == c)) for c in classes]
    takes = [int(len(p) / len(labels) * batch_size) + 1 for p in pools]
    position, cycles, skipped = [0] * len(pools), [0] * len(pools), [False] * len(pools)
    pieces: list[np.ndarray] = []
    while min(cycles) == 0:
        for i, pool in enumerate(pools):
            if cycles[i] > 0 and not skipped[i]:
                skipped[i] = True
                continue
            skipped[i] = False
            piece = pool[position[i]:position[i] + takes[i]]
            position[i] += takes[i]
            if position[i] >= len(pool):
                cycles[i] += 1
                position[i] = 0
                pool = rng.permutation(pool)
                pools[i] = pool
            pieces.append(piece)
    return np.concatenate(pieces)
