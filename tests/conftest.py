"""Shared fixtures: a tiny synthetic dataset in the row format of DATASET.md.

The rows follow DATASET.md's recipe (28 instances per annotation over 11 commands, conditions,
labels by ``geometry.command_actions``) with made-up object words and scene features drawn
directly for each condition, so tests need neither ALFRED nor the dataset builder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from mmintent.core.geometry import COMMANDS, command_actions, command_holding, command_segments
from mmintent.core.intents import intent_name

OBJECTS = ["apple", "book", "mug", "pillow", "keys", "vase", "pen", "box", "cup", "plate"]
PLACES = ["table", "couch", "chair", "shelf", "desk", "counter", "bed", "sink", "dresser"]
_SINGLE = ("G1", "G2", "G1P", "G2U", "G1PG2", "G1PG2U")
_THREE = ("P", "U", "PG2", "PG2U")


def _segment_texts(rng: np.random.Generator) -> dict[str, str]:
    obj, start, goal = rng.choice(OBJECTS), *rng.choice(PLACES, size=2, replace=False)
    turn = rng.choice(["turn left and", "turn right and", "go straight and", "turn around and"])
    return {
        "G1": f"{turn} walk to the {start}.",
        "P": f"pick up the {obj} from the {start}.",
        "G2": f"{rng.choice(['carry it', 'turn around and walk'])} to the {goal}.",
        "U": f"put the {obj} on the {goal}.",
        "H": f"move the {obj} from the {start} to the {goal}.",
    }


def _features(condition: str, recep: str, rng: np.random.Generator) -> list[float]:
    if condition == "far":
        next_d, bearing = rng.uniform(0.6, 5.0), rng.uniform(0, 180)
    elif condition == "near_facing":
        next_d, bearing = rng.uniform(0.15, 0.5), rng.uniform(0, 60)
    elif condition == "near_angled":
        next_d, bearing = rng.uniform(0.15, 0.5), rng.uniform(61, 180)
    else:  # random
        next_d, bearing = rng.uniform(0.15, 5.0), rng.uniform(0, 180)
    target_recep = rng.uniform(0.1, 0.5) if recep == "recep_near" else rng.uniform(0.6, 4.0)
    other = rng.uniform(0.2, 5.0)
    return [float(next_d), float(other), float(target_recep), float(bearing)]


def synthetic_rows(annotations: int, split: str, seed: int) -> pd.DataFrame:
    """28 rows per annotation, as DATASET.md's table of commands and conditions."""
    rng = np.random.default_rng(seed)
    rows = []
    for ann in range(annotations):
        texts = _segment_texts(rng)
        for command in COMMANDS:
            text = texts["H"] if command == "H" else " ".join(
                texts[s] for s in command_segments(command))
            if command == "H":
                plans = [(c, r) for c in ("near_facing", "near_angled", "far", "far")
                         for r in ("recep_near", "recep_far")]
            elif command in _THREE:
                plans = [(c, "recep_far") for c in ("near_facing", "near_angled", "far")]
            else:
                plans = [("random", rng.choice(["recep_near", "recep_far"]))] * (
                    2 if command in ("G1", "G2") else 1)
            for condition, recep in plans:
                holding = command_holding(command)
                features = _features(condition, recep, rng)
                if holding:  # features[1] is then the distance to the next object
                    features[0], features[1] = 0.0, features[0]
                    features[2] = features[1]
                actions = command_actions(command, features)
                rows.append({
                    "id": f"{split}-{ann}-{len(rows)}", "split": split, "scene": f"FloorPlan{ann}",
                    "trial_id": f"trial_{ann}", "ann_idx": 0, "command": command,
                    "multi_intent": len(command_segments(command)) > 1, "text": text,
                    "condition": condition, "holding": holding, "features": features,
                    "intent": intent_name(actions), "actions": list(actions),
                    "augmented": len(command_segments(command)) > 1,
                })
    return pd.DataFrame(rows)


@pytest.fixture(scope="session", autouse=True)
def one_torch_thread():
    """Tests run on a shared machine: one thread avoids spinning against other jobs."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def tiny_data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with train/valid/test.parquet: 12 / 4 / 4 synthetic annotations (28 rows each)."""
    folder = tmp_path_factory.mktemp("tiny_data")
    for split, count, seed in (("train", 12, 1), ("valid", 4, 2), ("test", 4, 3)):
        synthetic_rows(count, split, seed).to_parquet(folder / f"{split}.parquet")
    return folder


@pytest.fixture(scope="session")
def tiny_frames(tiny_data_dir: Path) -> dict[str, pd.DataFrame]:
    """The tiny dataset's splits as data frames."""
    return {split: pd.read_parquet(tiny_data_dir / f"{split}.parquet")
            for split in ("train", "valid", "test")}
