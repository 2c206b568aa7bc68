"""A small synthetic dataset in the row format of DATASET.md, without ALFRED.

Made-up rooms and commands, but the dataset's own machinery for everything that decides a
label: the placements of ``mmintent.data.conditions`` (the 28 instances of an annotation), the
features of ``geometry.scene_features`` and the labels of ``geometry.command_actions``. So a
model trained on it really uses the scene, and serving tests and benchmarks can run a real
model in seconds. Deterministic by seed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from mmintent.core.geometry import command_actions, command_segments, scene_features
from mmintent.core.intents import intent_name
from mmintent.data.conditions import RealScene, Room, sample_annotation

TARGETS = ("Book", "Mug", "Apple", "Pen", "Vase", "KeyChain", "Pillow", "CellPhone")
RECEPTACLES = ("Shelf", "Desk", "CounterTop", "Sofa", "DiningTable", "Bed", "Dresser")
PLACES = ("table", "couch", "counter", "desk", "bed", "sink", "chair", "dresser")

_PICK = ("pick up the {t}", "grab the {t}", "take the {t}", "pick the {t} up",
         "pick up the {t} from the {p}")
_PUT = ("put the {t} on the {r}", "place the {t} on the {r}", "set the {t} down on the {r}",
        "leave the {t} on the {r}")
_GO_TARGET = ("walk to the {p}", "go to the {p}", "turn left and walk to the {p}",
              "turn around and go to the {p}")
_GO_RECEPTACLE = ("carry it to the {r}", "bring it to the {r}", "walk over to the {r}",
                  "turn right and go to the {r}")
_TASK = ("move the {t} to the {r}", "put a {t} on the {r}", "bring the {t} to the {r}",
         "place the {t} from the {p} on the {r}")


def _words(camel: str) -> str:
    return "".join(f" {c.lower()}" if c.isupper() else c for c in camel).strip()


def _segment_texts(rng: np.random.Generator, target: str, receptacle: str) -> dict[str, str]:
    words = {"t": _words(target), "r": _words(receptacle), "p": str(rng.choice(PLACES))}

    def one(templates: tuple[str, ...]) -> str:
        return str(rng.choice(templates)).format(**words) + "."

    return {"G1": one(_GO_TARGET), "P": one(_PICK), "G2": one(_GO_RECEPTACLE), "U": one(_PUT),
            "H": one(_TASK)}


def _real_scene(rng: np.random.Generator) -> RealScene:
    room = Room(0.0, float(rng.uniform(4.0, 8.0)), 0.0, float(rng.uniform(4.0, 8.0)))

    def point() -> tuple[float, float]:
        return (float(rng.uniform(room.x_min, room.x_max)),
                float(rng.uniform(room.z_min, room.z_max)))

    target, receptacle = point(), point()
    return RealScene(start=point(), start_heading_deg=float(90 * rng.integers(4)),
                     target=target, receptacle=receptacle, room=room)


def synthetic_frame(annotations: int, split: str, seed: int) -> pd.DataFrame:
    """``28 * annotations`` rows with every column of DATASET.md, "What a row holds"."""
    rng = np.random.default_rng(seed)
    rows = []
    for ann in range(annotations):
        target = str(rng.choice(TARGETS))
        receptacle = str(rng.choice(RECEPTACLES))
        texts = _segment_texts(rng, target, receptacle)
        for command, placement in sample_annotation(rng, _real_scene(rng)):
            segments = command_segments(command)
            features = scene_features(placement.agent, placement.heading_deg, placement.target,
                                      placement.receptacle, placement.holding)
            actions = command_actions(command, features)
            multi = len(segments) > 1
            rows.append({
                "id": f"{split}-{ann}-{len(rows)}", "split": split,
                "scene": f"Synthetic{seed}_{ann}", "trial_id": f"synthetic_{seed}_{ann}",
                "ann_idx": 0, "command": command, "multi_intent": multi,
                "text": " ".join(texts[s] for s in segments), "condition": placement.condition,
                "holding": placement.holding, "agent_x": placement.agent[0],
                "agent_z": placement.agent[1], "agent_heading": placement.heading_deg,
                "target_type": target, "target_x": placement.target[0],
                "target_z": placement.target[1], "receptacle_type": receptacle,
                "receptacle_x": placement.receptacle[0], "receptacle_z": placement.receptacle[1],
                "features": [float(v) for v in features], "intent": intent_name(actions),
                "actions": list(actions), "augmented": multi,
            })
    frame = pd.DataFrame(rows)
    assert not frame["features"].map(lambda f: any(math.isnan(v) for v in f)).any()
    return frame


def write_synthetic_dataset(
    out_dir: str | Path, annotations: tuple[int, int, int] = (60, 15, 15), seed: int = 0
) -> Path:
    """Write train/valid/test.parquet of ``annotations`` (train, valid, test) annotations."""
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    for offset, (split, count) in enumerate(zip(("train", "valid", "test"), annotations)):
        synthetic_frame(count, split, seed * 1000 + offset).to_parquet(
            folder / f"{split}.parquet", index=False)
    return folder
