"""A small synthetic dataset source, without ALFRED: made-up rooms, objects and commands.

Everything that decides a label is the dataset's own machinery, exactly as for ALFRED: the
builder (``mmintent.data.dataset.build_dataset``) places each annotation's 28 instances
(``mmintent.data.conditions``), computes the features (``geometry.scene_features``) and the
labels (``geometry.command_actions``), splits by scene and writes the files and the data card.
So a model trained on it really uses the scene, and tests and benchmarks can train and serve a
real model in seconds. Deterministic by seed.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from mmintent.core import geometry
from mmintent.data.conditions import PlacementSettings, RealScene, Room
from mmintent.data.datacard import DataCard
from mmintent.data.mentions import label_command
from mmintent.data.dataset import build_dataset
from mmintent.data.sources import DatasetSource, Skip, SourceAnnotation, SourceItem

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


def random_real_scene(rng: np.random.Generator) -> RealScene:
    """A made-up room of 4-8 m by 4-8 m with the start, target and receptacle anywhere in it."""
    room = Room(0.0, float(rng.uniform(4.0, 8.0)), 0.0, float(rng.uniform(4.0, 8.0)))

    def point() -> tuple[float, float]:
        return (float(rng.uniform(room.x_min, room.x_max)),
                float(rng.uniform(room.z_min, room.z_max)))

    target, receptacle = point(), point()
    return RealScene(start=point(), start_heading_deg=float(90 * rng.integers(4)),
                     target=target, receptacle=receptacle, room=room)


def _command_texts(segments: dict[str, str]) -> dict[str, str]:
    return {command: " ".join(segments[s] for s in geometry.command_segments(command))
            for command in geometry.COMMANDS}


def _command_entities(segments: dict[str, str], target: str, receptacle: str
                      ) -> dict[str, list[dict]]:
    """The entities of each command's text, labelled as ALFRED's are
    (``mmintent.data.mentions``): the target's and the receptacle's names."""
    roles = {"target": target, "receptacle": receptacle}
    return {command: [e.to_dict() for e in label_command(
        [(s, segments[s]) for s in geometry.command_segments(command)], roles)]
        for command in geometry.COMMANDS}


class SyntheticSource(DatasetSource):
    """``annotations`` made-up trajectories of one annotation each, every one in its own
    room (scene ``Synthetic<seed>_<n>``)."""

    name = "synthetic"
    title = "situated pick-and-place intents, synthetic rooms and commands"

    def __init__(self, annotations: int, seed: int = 0) -> None:
        self.annotations = annotations
        self.seed = seed

    def location(self) -> str:
        return f"synthetic: {self.annotations} annotations, seed {self.seed}"

    def items(self, card: DataCard, settings: PlacementSettings,
              progress: bool) -> Iterator[SourceItem | Skip]:
        rng = np.random.default_rng(self.seed)
        card.trajectories_found = self.annotations
        for ann in range(self.annotations):
            target = str(rng.choice(TARGETS))
            receptacle = str(rng.choice(RECEPTACLES))
            segments = _segment_texts(rng, target, receptacle)
            texts = _command_texts(segments)
            entities = _command_entities(segments, target, receptacle)
            yield SourceItem(
                path=f"synthetic/{self.seed}/{ann}", scene=f"Synthetic{self.seed}_{ann}",
                trial_id=f"synthetic_{self.seed}_{ann}", target_type=target,
                receptacle_type=receptacle, real=random_real_scene(rng),
                annotations=(SourceAnnotation(0, texts, None, entities),))


def write_synthetic_dataset(
    out_dir: str | Path, annotations: tuple[int, int, int] = (60, 15, 15), seed: int = 0
) -> Path:
    """Build train/valid/test.parquet (and the data card) of ``annotations`` (train, valid,
    test) synthetic annotations into ``out_dir``; returns the folder."""
    total = sum(annotations)
    build_dataset(SyntheticSource(total, seed), Path(out_dir), seed=seed, progress=False,
                  fractions=tuple(count / total for count in annotations))
    return Path(out_dir)


_SKILLS = (("HeatObject", "heat the {t} in the microwave"), ("CoolObject", "chill the {t} in "
           "the fridge"), ("CleanObject", "rinse the {t} in the sink"),
           ("SliceObject", "slice the {t} with the knife"), ("ToggleObject", "turn on the lamp "
           "by the {p}"))
_TASKS = (("pick_two_obj_and_place", "put two {t}s on the {r}"),
          ("pick_heat_then_place_in_recep", "put a warm {t} on the {r}"),
          ("pick_and_place_with_movable_recep", "put the {t} in a bowl on the {r}"))


def write_synthetic_out_of_scope(out_dir: str | Path, seed: int = 0, per_split: int = 40
                                 ) -> Path:
    """Write ``out_of_scope_<split>.parquet`` beside a synthetic dataset (``out_dir`` holds its
    train/valid/test.parquet): ``per_split`` made-up skill instructions and tasks per split in
    ALFRED's style, and the package's written lines on their seeded split
    (``mmintent.out_of_scope``)."""
    import pandas as pd

    from mmintent.data.out_of_scope import (
        OUT_OF_SCOPE, SCHEMA, _write, hashed_split, split_file, written_items,
    )
    from mmintent.data.out_of_scope_cues import reads_in_scope

    folder = Path(out_dir)
    rng = np.random.default_rng(seed + 7)
    written = written_items()
    for split in ("train", "valid", "test"):
        pool = np.stack(pd.read_parquet(folder / f"{split}.parquet", columns=["features"])
                        ["features"].to_numpy())
        rows = []
        for k in range(per_split):
            source, (category, template) = (("alfred_step", _SKILLS[k % len(_SKILLS)])
                                            if k % 2 == 0 else
                                            ("alfred_task", _TASKS[k % len(_TASKS)]))
            words = {"t": _words(str(rng.choice(TARGETS))), "r": _words(str(rng.choice(
                RECEPTACLES))), "p": str(rng.choice(PLACES))}
            rows.append((f"{split}:{k}", source, category, template.format(**words) + "."))
        rows += [(item.id, item.source, item.category, item.text) for item in written
                 if hashed_split(seed, f"{item.category}/{item.text}") == split]
        table = [[row_id, split, source, category, f"Synthetic{seed}", "", -1, text,
                  [float(v) for v in pool[int(rng.integers(len(pool)))]], OUT_OF_SCOPE,
                  source != "written" and reads_in_scope(text)]
                 for row_id, source, category, text in rows]
        assert len(table[0]) == len(SCHEMA)
        _write(sorted(table), folder / split_file(split))
    return folder
