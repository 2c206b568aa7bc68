"""The out-of-scope dataset: commands the 16 intents cannot express, and things that are not
commands at all, for teaching and measuring when not to act.

Two sources, one row schema (``SCHEMA``), written as ``out_of_scope_<split>.parquet`` beside
the in-scope files (which stay byte-identical):

- ALFRED itself (all seven task types): the instruction aligned to every ``HeatObject``,
  ``CoolObject``, ``CleanObject``, ``SliceObject`` and ``ToggleObject`` step (``high_descs[i]``
  describes the plan's i-th step, NoOp excluded), and the task description of every task that
  needs such a step or that the intents cannot express (``pick_two_obj_and_place``: two
  objects; ``pick_and_place_with_movable_recep``: a receptacle that is carried). An ALFRED row
  goes to the split that holds its scene in the in-scope data, so the test split's
  environments stay unseen; a scene the in-scope data does not have is assigned by a seeded
  hash of its name, with the in-scope split fractions.
- Lines written for this package (``resources/out_of_scope/*.txt``): everyday non-commands,
  other household requests, unsafe requests, noise. Each goes to a split by a seeded hash of
  its text, so adding a line never moves another.

Every row carries the scene features of an in-scope row of its split (chosen by a seeded hash
of the row's id), so that any model can be run on it; the out-of-scope label does not depend
on the scene.

An ALFRED row whose words show no reason to be out of scope
(``mmintent.data.out_of_scope_cues``: "Put the cup in the sink." describing a task that cools
the cup first) keeps its row with ``reads_in_scope`` true: its words are an in-scope command,
so the detector is not trained on it and the out-of-scope recall does not count it
(``mmintent.evaluation.scope`` reports its refusals apart). Written lines are out of scope as
written (false). Deterministic: the same inputs and seed give the same bytes.
"""

from __future__ import annotations

import hashlib
import os
from collections import Counter, defaultdict
from collections.abc import Iterable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mmintent.core import intents
from mmintent.core.errors import DataError
from mmintent.data.alfred import PLAN_SPLITS, find_trajectory_files, read_trajectory
from mmintent.data.splits import SPLIT_FRACTIONS, SPLIT_NAMES
from mmintent.data.out_of_scope_cues import reads_in_scope

OUT_OF_SCOPE = intents.OUT_OF_SCOPE  # the intent name of every row, and of a refusal
SKILL_STEPS = ("HeatObject", "CoolObject", "CleanObject", "SliceObject", "ToggleObject")
UNEXPRESSIBLE_TASKS = ("pick_two_obj_and_place", "pick_and_place_with_movable_recep")
WRITTEN_SETS = ("non_commands", "household", "unsafe", "noise")
SOURCES = ("alfred_step", "alfred_task", "written")
FILE_PREFIX = "out_of_scope_"
_STREAM = "out-of-scope"  # tells these hashes apart from other uses of the seed

SCHEMA = pa.schema([
    ("id", pa.string()), ("split", pa.string()), ("source", pa.string()),
    ("category", pa.string()), ("scene", pa.string()), ("trial_id", pa.string()),
    ("ann_idx", pa.int64()), ("text", pa.string()), ("features", pa.list_(pa.float64())),
    ("intent", pa.string()), ("reads_in_scope", pa.bool_()),
])


@dataclass(frozen=True)
class OutOfScopeItem:
    """One out-of-scope text before it is given a split and a scene."""

    id: str  # unique: trial:ann:step or written:set:line
    source: str  # alfred_step | alfred_task | written
    category: str  # the step (HeatObject ...), the task type, or the written set
    scene: str  # the ALFRED floor plan; '' for written lines
    trial_id: str  # '' for written lines
    ann_idx: int  # -1 for written lines
    text: str


def split_file(split: str) -> str:
    """The file name of one split's out-of-scope rows."""
    return f"{FILE_PREFIX}{split}.parquet"


def alfred_items(files: Iterable[tuple[str, Path]], stats: dict[str, Any]) -> list[OutOfScopeItem]:
    """The out-of-scope texts of the trajectories in ``files`` ((split folder, path) pairs).
    Unreadable files and annotations whose instructions do not align with the plan are
    counted in ``stats`` (the data card), not used."""
    items: list[OutOfScopeItem] = []
    skipped: Counter = Counter()
    for split_folder, path in files:
        try:
            trajectory = read_trajectory(path, split_folder)
        except DataError:
            skipped["unreadable or malformed file"] += 1
            continue
        if trajectory.plan is None:
            skipped["no plan"] += 1
            continue
        actions = trajectory.plan_actions()
        skills = [i for i, action in enumerate(actions) if action in SKILL_STEPS]
        needs_task = bool(skills) or trajectory.task_type in UNEXPRESSIBLE_TASKS
        if not needs_task:
            continue
        scene, trial = trajectory.scene.floor_plan, trajectory.task_id
        for ann in trajectory.annotations:
            if skills and len(ann.high_descs) != len(actions):
                skipped["instructions not aligned to the plan"] += 1
            else:
                for i in skills:
                    text = " ".join(ann.high_descs[i].split())
                    if text:
                        items.append(OutOfScopeItem(f"{trial}:{ann.index}:{i}", "alfred_step",
                                                    actions[i], scene, trial, ann.index, text))
            text = " ".join(ann.task_desc.split())
            if text:
                items.append(OutOfScopeItem(f"{trial}:{ann.index}:task", "alfred_task",
                                            trajectory.task_type, scene, trial, ann.index, text))
    stats["alfred_skipped"] = dict(sorted(skipped.items()))
    return items


def read_written_set(name: str) -> list[str]:
    """The lines of one written set, without comments, blanks and repeats (in file order)."""
    if name not in WRITTEN_SETS:
        raise DataError(f"unknown written out-of-scope set {name!r}: expected one of "
                        f"{', '.join(WRITTEN_SETS)}")
    text = resources.files("mmintent").joinpath("resources", "out_of_scope", f"{name}.txt") \
        .read_text("utf-8")
    lines = [" ".join(line.split()) for line in text.splitlines()]
    return list(dict.fromkeys(line for line in lines if line and not line.startswith("#")))


def written_items() -> list[OutOfScopeItem]:
    """Every written line as an item, ids ``written:<set>:<sha of the text>``."""
    items = []
    for name in WRITTEN_SETS:
        for line in read_written_set(name):
            digest = hashlib.sha256(line.encode()).hexdigest()[:12]
            items.append(OutOfScopeItem(f"written:{name}:{digest}", "written", name, "", "", -1,
                                        line))
    return items


def _unit(seed: int, *parts: str) -> float:
    """A number in [0, 1) from a SHA-256 digest of the seed and ``parts``."""
    digest = hashlib.sha256("/".join([str(seed), _STREAM, *parts]).encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2.0 ** 64


def hashed_split(seed: int, key: str) -> str:
    """train / valid / test for ``key`` with the in-scope split fractions."""
    value, total = _unit(seed, "split", key), 0.0
    for name, fraction in zip(SPLIT_NAMES, SPLIT_FRACTIONS, strict=True):
        total += fraction
        if value < total:
            return name
    return SPLIT_NAMES[-1]


def build_out_of_scope(
    files: Iterable[tuple[str, Path]], out_dir: Path, seed: int,
    scene_split: dict[str, str], split_features: dict[str, np.ndarray],
    single_split: str | None = None,
) -> dict[str, Any]:
    """Write ``out_of_scope_<split>.parquet`` into ``out_dir`` and return the data card's
    ``out_of_scope`` section.

    ``scene_split`` is the in-scope data's scene -> split; ``split_features`` each split's
    in-scope scene features (N, 4), from which every row takes one. With ``single_split``
    every ALFRED row goes into that split and the written lines are not included (they belong
    to no environment)."""
    stats: dict[str, Any] = {}
    items = alfred_items(files, stats)
    if single_split is None:
        items += written_items()
    by_split: dict[str, list[list]] = defaultdict(list)
    hashed_scenes: set[str] = set()
    for item in items:
        if single_split is not None:
            split = single_split
        elif item.source == "written":
            split = hashed_split(seed, f"{item.category}/{item.text}")
        elif item.scene in scene_split:
            split = scene_split[item.scene]
        else:
            split = hashed_split(seed, f"scene/{item.scene}")
            hashed_scenes.add(item.scene)
        pool = split_features.get(split)
        if pool is None or len(pool) == 0:
            raise DataError(f"no in-scope rows in split {split!r} to take scene features from")
        features = pool[int(_unit(seed, "features", item.id) * len(pool))]
        by_split[split].append([item.id, split, item.source, item.category, item.scene,
                                item.trial_id, item.ann_idx, item.text,
                                [float(v) for v in features], OUT_OF_SCOPE,
                                item.source != "written" and reads_in_scope(item.text)])
    names = [single_split] if single_split is not None else list(SPLIT_NAMES)
    stats.update(files={}, splits={}, scenes_hashed_to_a_split=sorted(hashed_scenes))
    for name in names:
        rows = sorted(by_split[name], key=lambda row: row[0])
        path = _write(rows, out_dir / split_file(name))
        stats["files"][path.name] = hashlib.sha256(path.read_bytes()).hexdigest()
        stats["splits"][name] = {
            "rows": len(rows),
            "unique_texts": len({row[7] for row in rows}),
            "scenes": len({row[4] for row in rows if row[4]}),
            "by_source": dict(sorted(Counter(row[2] for row in rows).items())),
            "by_category": dict(sorted(Counter(row[3] for row in rows).items())),
            "reads_in_scope": dict(sorted(Counter(row[3] for row in rows if row[10]).items())),
        }
    return stats


def _write(rows: list[list], path: Path) -> Path:
    columns = list(zip(*rows, strict=True)) if rows else [()] * len(SCHEMA)
    table = pa.table([pa.array(list(values), type=SCHEMA.field(i).type)
                      for i, values in enumerate(columns)], schema=SCHEMA)
    temporary = path.with_name(f".{path.name}.tmp")
    try:
        pq.write_table(table, temporary, compression="zstd")
        os.replace(temporary, path)
    except OSError as error:
        raise DataError(f"cannot write {path}: {error}") from None
    return path


def build_beside(alfred_dir: Path, out_dir: Path, seed: int, single_split: str | None = None
                 ) -> dict[str, Any]:
    """``build_out_of_scope`` beside the in-scope files just written into ``out_dir`` from
    ``alfred_dir``: their scene split, their scene features. Returns the card's section."""
    names = [single_split] if single_split is not None else list(SPLIT_NAMES)
    scene_split: dict[str, str] = {}
    split_features: dict[str, np.ndarray] = {}
    for name in names:
        path = out_dir / f"{name}.parquet"
        try:
            table = pq.read_table(path, columns=["scene", "features"])
        except (OSError, pa.ArrowException) as error:
            raise DataError(f"{path}: cannot read the in-scope rows ({error})") from None
        scenes = table.column("scene").to_pylist()
        scene_split.update((scene, name) for scene in scenes)
        features = table.column("features").to_pylist()
        split_features[name] = np.asarray(features, dtype=np.float64).reshape(len(features), -1)
    if single_split is None:
        files = plan_split_files(alfred_dir)
    else:
        files = [(alfred_dir.name, path) for path in find_trajectory_files(alfred_dir)]
    return build_out_of_scope(files, out_dir, seed, scene_split, split_features, single_split)


def plan_split_files(alfred_dir: Path) -> list[tuple[str, Path]]:
    """Every trajectory of every task type in the splits that carry a plan."""
    return [(split, path) for split in PLAN_SPLITS if (alfred_dir / split).is_dir()
            for path in find_trajectory_files(alfred_dir / split)]


def markdown_section(section: dict[str, Any]) -> list[str]:
    """The data card's out-of-scope section as Markdown lines."""
    if not section:
        return []
    out = ["## Out-of-scope rows", "",
           "Instructions of ALFRED's Heat/Cool/Clean/Slice/Toggle steps, task descriptions of "
           "tasks that need them or that the 16 intents cannot express, and the written sets "
           "(non-commands, household requests, unsafe requests, noise); intent `out_of_scope`.",
           "", "| split | rows | unique texts | scenes | "
           + " | ".join(SOURCES) + " |", "|---|---:|---:|---:|" + "---:|" * len(SOURCES)]
    for name, split in section["splits"].items():
        out.append(f"| {name} | {split['rows']:,} | {split['unique_texts']:,} | "
                   f"{split['scenes']} | "
                   + " | ".join(f"{split['by_source'].get(s, 0):,}" for s in SOURCES) + " |")
    categories = sorted({c for split in section["splits"].values() for c in split["by_category"]})
    out += ["", "| category | " + " | ".join(section["splits"]) + " |",
            "|---|" + "---:|" * len(section["splits"])]
    for category in categories:
        out.append(f"| {category} | " + " | ".join(
            f"{split['by_category'].get(category, 0):,}" for split in section["splits"].values())
            + " |")
    read = {name: sum(split.get("reads_in_scope", {}).values())
            for name, split in section["splits"].items()}
    if any(read.values()):
        out += ["", "ALFRED rows whose words read as an in-scope command (`reads_in_scope`: no "
                "skill word, plural object, second object or carried receptacle; kept, not "
                "trained on or counted as out of scope): " + ", ".join(
                    f"{name} {n:,} of {section['splits'][name]['rows']:,}"
                    for name, n in read.items()) + "."]
    if section.get("alfred_skipped"):
        out += ["", "Skipped: " + ", ".join(f"{k}: {v}"
                                           for k, v in section["alfred_skipped"].items())]
    if section.get("scenes_hashed_to_a_split"):
        out += ["", "Scenes without in-scope rows, assigned by a seeded hash: "
                + ", ".join(section["scenes_hashed_to_a_split"])]
    out += [""] + [f"- `{name}`: sha256 `{digest}`" for name, digest in section["files"].items()]
    return out + [""]


@dataclass(frozen=True)
class OutOfScopeRows:
    """The validated rows of one out-of-scope file."""

    data_file: Path
    texts: list[str]  # N
    features: np.ndarray  # (N, 4) float64
    sources: list[str]  # N, one of SOURCES
    categories: list[str]  # N
    # (N,) bool: the words read as an in-scope command (module docstring); computed from the
    # texts for files written before the column
    reads_in_scope: np.ndarray

    def counted(self) -> np.ndarray:
        """(N,) bool: the rows that count as out of scope."""
        return ~self.reads_in_scope


def load_out_of_scope(data_file: Path) -> OutOfScopeRows:
    """Read and validate an ``out_of_scope_<split>.parquet``; DataError naming the file, the
    column and the row at fault."""
    import pandas as pd

    from mmintent.data.rows import _features_matrix

    data_file = Path(data_file)
    if not data_file.is_file():
        raise DataError(f"{data_file}: no such file (expected out-of-scope rows written by "
                        "'mmintent prepare')")
    try:
        frame = pd.read_parquet(data_file)
    except Exception as error:  # pyarrow raises several types for damaged files
        raise DataError(f"{data_file}: not a readable Parquet file ({error})") from None
    missing = [c for c in ("text", "features", "source", "category") if c not in frame.columns]
    if missing:
        raise DataError(f"{data_file}: missing column(s) {', '.join(missing)}")
    if len(frame) == 0:
        raise DataError(f"{data_file}: holds no rows")
    frame = frame.reset_index(drop=True)
    for column in ("text", "source", "category"):
        for position, value in enumerate(frame[column]):
            if not isinstance(value, str) or (column == "text" and not value.strip()):
                raise DataError(f"{data_file}: column {column!r}, row {position}: expected a "
                                f"non-empty string, got {value!r}")
    for position, source in enumerate(frame["source"]):
        if source not in SOURCES:
            raise DataError(f"{data_file}: column 'source', row {position}: {source!r} is not "
                            f"one of {', '.join(SOURCES)}")
    if "intent" in frame.columns:
        wrong = frame.index[frame["intent"] != OUT_OF_SCOPE]
        if len(wrong):
            raise DataError(f"{data_file}: column 'intent', row {int(wrong[0])}: "
                            f"{frame['intent'].iloc[int(wrong[0])]!r}, expected {OUT_OF_SCOPE!r}")
    if "reads_in_scope" in frame.columns:
        flags = frame["reads_in_scope"]
        bad = [i for i, v in enumerate(flags) if not isinstance(v, (bool, np.bool_))]
        if bad:
            raise DataError(f"{data_file}: column 'reads_in_scope', row {bad[0]}: expected true "
                            f"or false, got {flags.iloc[bad[0]]!r}")
        read = np.asarray(flags, dtype=bool)
    else:
        read = np.array([s != "written" and reads_in_scope(t)
                         for t, s in zip(frame["text"], frame["source"], strict=True)], dtype=bool)
    return OutOfScopeRows(data_file, list(frame["text"]), _features_matrix(frame, data_file),
                          list(frame["source"]), list(frame["category"]), read)
