"""Training for a receptacle the command does not name.

In a room, the robot knows only the objects the words name. "Pick up the book" names no
receptacle, so the grounding places it where its features change nothing the label depends
on: at the target (at the agent while holding; ``mmintent.serving.grounding.grounded_features``).
A model trained only on scenes with a real receptacle never saw that placement; on the test
rows whose words name no receptacle, the intent-only DIET-M falls from 0.983 with the true
receptacle to 0.919 with it at the target. So the same placement is trained for: a seeded share
of the train rows whose text has no receptacle entity get the features of that placement, where
the dataset's own rules (``geometry.command_actions``) give the same label with it, which is
what makes the substitution true to the data (a command that still needs the receptacle, "put
it on the far table", keeps its scene).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mmintent.core.errors import DataError
from mmintent.core.geometry import command_actions, scene_features
from mmintent.data.perturbations import content_rng

COLUMNS = ("id", "command", "actions", "holding", "agent_x", "agent_z", "agent_heading",
           "target_x", "target_z")


def place_unnamed_receptacles(path: Path, entities: Sequence[Sequence[Mapping[str, Any]] | None],
                              features: np.ndarray, share: float, seed: int
                              ) -> tuple[np.ndarray, int]:
    """``features`` (N, 4) of the rows of ``path`` with, for ``share`` of the rows whose
    ``entities`` (their texts' entity spans, None where unknown) name no receptacle, the
    receptacle placed at the target (the agent while holding) where the label stays; and how
    many rows changed."""
    import pandas as pd

    try:
        frame = pd.read_parquet(path, columns=list(COLUMNS))
    except (KeyError, ValueError) as error:
        raise DataError(f"{path}: training.augment_unnamed_receptacle needs the columns "
                        f"{', '.join(COLUMNS)} ({error})") from None
    if len(frame) != len(features):
        raise DataError(f"{path}: {len(frame)} rows, but {len(features)} were read for training")
    out = np.array(features, dtype=np.float64)
    changed = 0
    for i, row in enumerate(frame.itertuples(index=False)):
        spans = entities[i]
        if spans is None or any(e["entity"] == "receptacle" for e in spans):
            continue
        if content_rng("augment-unnamed", seed, row.id).random() >= share:
            continue
        agent = (row.agent_x, row.agent_z)
        target = agent if row.holding else (row.target_x, row.target_z)
        placed = scene_features(agent, row.agent_heading, target, target, bool(row.holding))
        if tuple(command_actions(row.command, placed)) != tuple(row.actions):
            continue
        out[i] = placed
        changed += 1
    return out, changed
