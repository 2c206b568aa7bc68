"""The situated intent dataset (DATASET.md): ALFRED pick-and-place annotations, each turned
into 28 instances (command, scene placement, label), split by environment into train / valid /
test (or written into one named split), as Parquet files with a data card.

``prepare`` is what ``mmintent prepare`` runs. Labels are ``geometry.command_actions`` of each
row's own features, and the features ``geometry.scene_features`` of its own stored positions.
"""

from __future__ import annotations

import hashlib
import math
import re
import shutil
import sys
import time
import unicodedata
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from mmintent.core import geometry
from mmintent.data.alfred import (
    PLAN_SPLITS, TEST_SPLITS, TRAJECTORY_FILE, ObjectId, Trajectory, find_trajectory_files,
    folder_task_type, read_trajectory,
)
from mmintent.data.conditions import (
    PlacementError, PlacementSettings, RealScene, Room, annotation_rng, sample_annotation,
)
from mmintent.core.errors import DataError, MmintentError
from mmintent.core.inputs import command_problem
from mmintent.core.outputs import check_out_dir, partial_folder, replace_folder
from mmintent.core.intents import INTENTS, intent_name
from mmintent.data.datacard import DataCard, SplitStats, build_notes
from mmintent.data.splits import SPLIT_NAMES, assign_scenes, choose_augmented

TASK_TYPE = "pick_and_place_simple"
PLAN_SHAPE = ("GotoLocation", "PickupObject", "GotoLocation", "PutObject")
SEGMENT_INDEX = {"G1": 0, "P": 1, "G2": 2, "U": 3}  # position of each segment in high_descs
MULTI_INTENT = frozenset(c for c in geometry.COMMANDS if len(geometry.command_segments(c)) > 1)
_COMMAND_ORDER = {command: i for i, command in enumerate(geometry.COMMANDS)}
_SPLIT_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")

# The row schema (DATASET.md, "What a row holds"); fixed, so that files are byte-identical.
SCHEMA = pa.schema([
    ("id", pa.string()), ("split", pa.string()), ("scene", pa.string()),
    ("trial_id", pa.string()), ("ann_idx", pa.int64()), ("command", pa.string()),
    ("multi_intent", pa.bool_()), ("text", pa.string()), ("condition", pa.string()),
    ("holding", pa.bool_()), ("agent_x", pa.float64()), ("agent_z", pa.float64()),
    ("agent_heading", pa.float64()), ("target_type", pa.string()), ("target_x", pa.float64()),
    ("target_z", pa.float64()), ("receptacle_type", pa.string()),
    ("receptacle_x", pa.float64()), ("receptacle_z", pa.float64()),
    ("features", pa.list_(pa.float64())), ("intent", pa.string()),
    ("actions", pa.list_(pa.string())), ("augmented", pa.bool_()),
])
COLUMNS: tuple[str, ...] = tuple(SCHEMA.names)
# A row under construction is a list: the SCHEMA's columns in order, then whether the agent is
# at its real start pose (counted in the card, not written). Positions of the columns used:
_SPLIT, _SCENE, _TRIAL, _ANN, _COMMAND, _MULTI, _INTENT = (
    COLUMNS.index(name)
    for name in ("split", "scene", "trial_id", "ann_idx", "command", "multi_intent", "intent"))
_START_POSE = len(COLUMNS)


class _Skip(Exception):
    """A trajectory that cannot be used; ``category`` is the data card's reason."""

    def __init__(self, category: str, detail: str = ""):
        super().__init__(detail or category)
        self.category, self.detail = category, detail


@dataclass(frozen=True)
class _Source:
    """The usable content of one pick-and-place trajectory."""

    trajectory: Trajectory
    target: ObjectId  # the PickupObject objectId
    receptacle: ObjectId  # the PutObject receptacleObjectId
    real: RealScene


def segment_text(text: str) -> str:
    """One piece of a command: whitespace runs collapsed, stripped, and a final '.' added if
    it does not end with punctuation."""
    piece = " ".join(text.split())
    if piece and not unicodedata.category(piece[-1]).startswith("P"):
        piece += "."
    return piece


def command_text(command: str, task_desc: str, high_descs: tuple[str, ...]) -> str:
    """The text of ``command``: H is the task description, a run the segments' texts joined
    with single spaces."""
    if command == "H":
        return segment_text(task_desc)
    return " ".join(
        segment_text(high_descs[SEGMENT_INDEX[s]]) for s in geometry.command_segments(command))


def prepare(
    alfred_dir: Path, out_dir: Path, seed: int = 0, augment_pct: float = 100.0,
    single_split: str | None = None, progress: bool = True,
    settings: PlacementSettings = PlacementSettings(), force: bool = False,
) -> DataCard:
    """Build the dataset from ``alfred_dir`` (the json_2.1.0 folder, or with ``single_split``
    any folder of trajectories) into ``out_dir``: train/valid/test.parquet (or
    ``<single_split>.parquet``), datacard.json and datacard.md. Returns the data card."""
    started = time.perf_counter()
    alfred_dir, out_dir = Path(alfred_dir), Path(out_dir)
    _check_settings(seed, augment_pct, single_split)
    check_out_dir(out_dir, output_files(single_split), "prepare", force)
    files, card = _discover(alfred_dir, single_split)
    card.seed, card.augment_pct, card.out_dir = seed, float(augment_pct), str(out_dir)
    card.settings = asdict(settings)
    card.notes = build_notes(settings)

    rows: list[list] = []
    seen_trials: dict[str, Path] = {}
    skipped: Counter = Counter({  # counted from the folders, not read
        "no plan": sum(card.no_plan.values()),
        "other task type": sum(card.other_task_types.values())})
    if progress:
        from tqdm import tqdm
        files_iter = tqdm(files, desc="reading ALFRED", unit="traj", file=sys.stderr)
    else:
        files_iter = files
    for split_folder, path in files_iter:
        before = len(rows)
        try:
            source = _source(path, split_folder, seen_trials, settings, card)
            _build_rows(source, seed, settings, rows, card)
        except (ArithmeticError, ValueError, RecursionError, MemoryError) as error:
            # values the reader's rules let through but no scene can be built from: the file
            # is skipped like a malformed one, never the whole build
            del rows[before:]
            skipped["unreadable or malformed file"] += 1
            card.skipped_files.append({"path": str(path), "reason": (
                f"unusable values ({type(error).__name__}: {str(error)[:200]})")})
            continue
        except _Skip as skip:
            skipped[skip.category] += 1
            if skip.detail:
                card.skipped_files.append({"path": str(path), "reason": skip.detail})
            continue
        if len(rows) == before:
            skipped["no usable annotation"] += 1
        else:
            card.trajectories_used += 1
            seen_trials[source.trajectory.task_id] = path
    card.skipped_trajectories = dict(sorted((k, n) for k, n in skipped.items() if n))
    card.skipped_annotations = dict(sorted(Counter(
        entry["category"] for entry in card.skipped_annotation_list).items()))
    for entry in card.skipped_annotation_list:
        del entry["category"]
    if not rows:
        raise DataError(
            f"{alfred_dir}: no usable pick-and-place trajectories among "
            f"{card.trajectories_found} trajectory files ({_skip_text(card)})")
    card.built_instances = len(rows)

    split_names = _assign_splits(rows, seed, single_split, card)
    rows = _drop_unaugmented(rows, seed, augment_pct)
    # the whole dataset is written into a temporary sibling folder and renamed into place:
    # a folder at its name always holds splits and data card of one build
    try:
        partial = partial_folder(out_dir)
    except OSError as error:
        raise DataError(f"cannot create output folder {out_dir}: {error}") from None
    try:
        _write(rows, split_names, partial, card)
        card.written_instances = len(rows)
        card.start_pose_instances = sum(row[_START_POSE] for row in rows)
        card.build_seconds = round(time.perf_counter() - started, 3)
        try:
            card.write(partial)
            replace_folder(partial, out_dir, owned=output_files(single_split))
        except OSError as error:
            raise DataError(f"cannot write the dataset into {out_dir}: {error}") from None
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return card


def output_files(single_split: str | None = None) -> tuple[str, ...]:
    """The files ``prepare`` writes into its output folder."""
    splits = (single_split,) if single_split is not None else SPLIT_NAMES
    return (*(f"{name}.parquet" for name in splits), "datacard.json", "datacard.md")


def _check_settings(seed: int, augment_pct: float, single_split: str | None) -> None:
    if not isinstance(seed, int) or seed < 0:
        raise MmintentError(f"seed must be a non-negative integer, got {seed!r}")
    if not 0.0 <= float(augment_pct) <= 100.0:
        raise MmintentError(f"augment must be a percentage in [0, 100], got {augment_pct!r}")
    if single_split is not None and not _SPLIT_NAME.match(single_split):
        raise MmintentError(
            f"single split name {single_split!r} must be letters, digits, '_', '-' or '.'")


def _discover(
    alfred_dir: Path, single_split: str | None
) -> tuple[list[tuple[str, Path]], DataCard]:
    """The trajectory files to read, as (split folder, path), and a card that counts what is
    not worth reading: the test splits (they carry no plan) and the task folders of other
    task types (their name says so in the official layout)."""
    if not alfred_dir.exists():
        raise DataError(f"ALFRED folder {alfred_dir} does not exist")
    if not alfred_dir.is_dir():
        raise DataError(f"ALFRED folder {alfred_dir} is not a folder")
    if (alfred_dir / "json_2.1.0").is_dir():
        alfred_dir = alfred_dir / "json_2.1.0"
    card = DataCard(
        alfred_dir=str(alfred_dir), out_dir="", seed=0, augment_pct=100.0,
        single_split=single_split, settings={}, splits=[], files={}, trajectories_found=0,
        trajectories_used=0, annotations_used=0, built_instances=0, written_instances=0,
        start_pose_instances=0, build_seconds=0.0)
    children = sorted(p for p in alfred_dir.iterdir() if p.is_dir())
    split_folders = [p for p in children if p.name in PLAN_SPLITS + TEST_SPLITS]
    files: list[tuple[str, Path]] = []
    if split_folders:
        card.ignored_folders = [p.name for p in children if p not in split_folders]
        for folder in split_folders:
            found = list(find_trajectory_files(folder))
            card.trajectories_found += len(found)
            if folder.name in TEST_SPLITS:
                if found:
                    card.no_plan[folder.name] = len(found)
            else:
                files.extend((folder.name, path) for path in found)
    elif single_split is not None:
        found = list(find_trajectory_files(alfred_dir))
        card.trajectories_found = len(found)
        split_name = alfred_dir.name
        files = [(split_name, path) for path in found]
    else:
        raise DataError(
            f"{alfred_dir} has no ALFRED split folders ({', '.join(PLAN_SPLITS + TEST_SPLITS)}): "
            "give the json_2.1.0 folder, or use --single-split NAME to build one split "
            "from any folder of trajectories")
    if card.trajectories_found == 0:
        raise DataError(f"no {TRAJECTORY_FILE} files under {alfred_dir}")
    to_read = []
    for split_folder, path in files:
        task_type = folder_task_type(path)
        if task_type is None or task_type == TASK_TYPE:
            to_read.append((split_folder, path))
        else:
            card.other_task_types[task_type] = card.other_task_types.get(task_type, 0) + 1
    return to_read, card


def _source(
    path: Path, split_folder: str, seen_trials: dict[str, Path], settings: PlacementSettings,
    card: DataCard,
) -> _Source:
    try:
        trajectory = read_trajectory(path, split_folder)
    except DataError as error:
        raise _Skip("unreadable or malformed file", str(error).removeprefix(f"{path}: ")) from None
    if trajectory.plan is None:
        card.no_plan[split_folder] = card.no_plan.get(split_folder, 0) + 1
        raise _Skip("no plan")
    if trajectory.task_type != TASK_TYPE:
        card.other_task_types[trajectory.task_type] = (
            card.other_task_types.get(trajectory.task_type, 0) + 1)
        raise _Skip("other task type")
    shape = trajectory.plan_actions()
    if shape != PLAN_SHAPE:
        key = ", ".join(shape) or "(empty)"
        card.plan_shapes[key] = card.plan_shapes.get(key, 0) + 1
        raise _Skip("plan of another shape")
    if trajectory.task_id in seen_trials:
        raise _Skip("duplicate trial id", f"trial {trajectory.task_id} is also in "
                                         f"{seen_trials[trajectory.task_id]}")
    steps = [step for step in trajectory.plan if step.action != "NoOp"]
    target, receptacle = steps[1].object_id, steps[3].receptacle_id
    if target is None:
        raise _Skip("object position missing",
                    f"plan step {steps[1].high_idx} (PickupObject) has no planner_action.objectId")
    if receptacle is None:
        raise _Skip("object position missing", f"plan step {steps[3].high_idx} (PutObject) has "
                                               "no planner_action.receptacleObjectId")
    start = trajectory.scene.agent_start
    known = [start.point, target.point, receptacle.point]
    known += [pose.point for pose in trajectory.scene.object_poses]
    known += [step.location.point for step in steps if step.location is not None]
    room = Room.around(known, settings.room_pad_m, settings.min_room_side_m)
    real = RealScene(start.point, start.rotation_deg, target.point, receptacle.point, room)
    return _Source(trajectory, target, receptacle, real)


def _build_rows(
    source: _Source, seed: int, settings: PlacementSettings, rows: list[list], card: DataCard
) -> None:
    """Append the 28 rows of each usable annotation of ``source``. A row is the SCHEMA's
    columns (split left empty) and, last, whether the agent is at its start pose."""
    trajectory = source.trajectory
    scene, trial = trajectory.scene.floor_plan, trajectory.task_id
    used = 0
    for ann in trajectory.annotations:
        reason = _annotation_problem(ann.task_desc, ann.high_descs)
        if reason is None:
            try:
                pairs = sample_annotation(annotation_rng(seed, trial, ann.index), source.real,
                                          settings)
            except PlacementError as error:
                reason = f"no placement in the room: {error}"
        if reason is not None:
            category = reason.split(":")[0]
            card.skipped_annotation_list.append(
                {"path": str(trajectory.path), "ann_idx": ann.index, "reason": reason,
                 "category": category})
            continue
        used += 1
        texts = {c: command_text(c, ann.task_desc, ann.high_descs) for c in geometry.COMMANDS}
        per_command: Counter = Counter()
        for command, placement in pairs:
            k = per_command[command]
            per_command[command] += 1
            features = geometry.scene_features(
                placement.agent, placement.heading_deg, placement.target, placement.receptacle,
                placement.holding)
            actions = geometry.command_actions(command, features)
            _check_condition(placement.condition, features, placement.holding)
            rows.append([
                f"{trial}:{ann.index}:{command}:{k}", "", scene, trial, ann.index, command,
                command in MULTI_INTENT, texts[command],
                placement.condition, placement.holding, placement.agent[0], placement.agent[1],
                placement.heading_deg, source.target.kind, placement.target[0],
                placement.target[1], source.receptacle.kind, placement.receptacle[0],
                placement.receptacle[1], list(features), intent_name(actions), list(actions),
                command in MULTI_INTENT, placement.start_pose,
            ])
    card.annotations_used += used


def _annotation_problem(task_desc: str, high_descs: tuple[str, ...]) -> str | None:
    """Why the annotation cannot give commands, or None. Every command it gives must pass
    the service's rules (``mmintent.core.inputs.command_problem``)."""
    if len(high_descs) != len(SEGMENT_INDEX):
        return f"high_descs has {len(high_descs)} entries: expected 4"
    for i, text in enumerate(high_descs):
        if not text.strip():
            return f"empty instruction: high_descs[{i}] is empty"
    if not task_desc.strip():
        return "empty task_desc: the high-level task has no text"
    for where, text in [*((f"high_descs[{i}]", t) for i, t in enumerate(high_descs)),
                        ("task_desc", task_desc)]:
        if not segment_text(text).strip():
            return f"empty instruction: {where} is empty after normalisation"
        if not any(character.isalnum() for character in text):
            return f"instruction without words: {where} is {text[:40]!r} (no letter or digit)"
    for command in geometry.COMMANDS:
        problem = command_problem(command_text(command, task_desc, high_descs))
        if problem is not None:
            return f"instruction too long: command {command}: {problem}"
    return None


def _check_condition(condition: str, features: tuple[float, ...], holding: bool) -> None:
    """The placement's condition must be what the geometry says (a bug otherwise)."""
    if condition == "random":
        return
    pre, _, carry = condition.partition("+")
    next_distance = features[1] if holding else features[0]
    ok = geometry.reach_condition(next_distance, features[3]) == pre
    if carry:
        ok = ok and geometry.receptacle_condition(features[2]) == carry
    if not ok:
        raise RuntimeError(f"placement for {condition} has features {features}")


def _assign_splits(
    rows: list[list], seed: int, single_split: str | None, card: DataCard
) -> list[str]:
    """Fill in each row's split; returns the split names in file order."""
    if single_split is not None:
        for row in rows:
            row[_SPLIT] = single_split
        return [single_split]
    sizes = Counter(row[_SCENE] for row in rows)
    scene_split = assign_scenes(sizes, seed)
    for row in rows:
        row[_SPLIT] = scene_split[row[_SCENE]]
    return list(SPLIT_NAMES)


def _drop_unaugmented(rows: list[list], seed: int, augment_pct: float) -> list[list]:
    """In train, keep multi-intent rows only of the seeded ``augment_pct`` % of annotations."""
    if augment_pct >= 100.0:
        return rows
    train = {(row[_TRIAL], row[_ANN]) for row in rows if row[_SPLIT] == "train"}
    chosen = choose_augmented(train, augment_pct, seed)
    return [row for row in rows
            if not (row[_SPLIT] == "train" and row[_MULTI]
                    and (row[_TRIAL], row[_ANN]) not in chosen)]


def _write(rows: list[list], split_names: list[str], out_dir: Path, card: DataCard) -> None:
    """One Parquet file per split, rows sorted (``out_dir`` is the temporary folder that
    ``prepare`` renames into place when everything is written)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DataError(f"cannot create output folder {out_dir}: {error}") from None
    by_split: dict[str, list[list]] = defaultdict(list)
    for row in rows:
        by_split[row[_SPLIT]].append(row)
    for name in split_names:
        split_rows = sorted(by_split[name], key=lambda r: (
            r[_SCENE], r[_TRIAL], r[_ANN], _COMMAND_ORDER[r[_COMMAND]], r[0]))
        columns = list(zip(*split_rows, strict=True)) if split_rows else [()] * (len(COLUMNS) + 1)
        table = pa.table(
            [pa.array(list(values), type=SCHEMA.field(i).type)
             for i, values in enumerate(columns[:len(COLUMNS)])], schema=SCHEMA)
        path = out_dir / f"{name}.parquet"
        try:
            pq.write_table(table, path, compression="zstd")
        except OSError as error:
            raise DataError(f"cannot write {path}: {error}") from None
        card.files[path.name] = hashlib.sha256(path.read_bytes()).hexdigest()
        intents = Counter(row[_INTENT] for row in split_rows)
        card.splits.append(SplitStats(
            name=name, instances=len(split_rows),
            annotations=len({(row[_TRIAL], row[_ANN]) for row in split_rows}),
            trajectories=len({row[_TRIAL] for row in split_rows}),
            multi_intent=sum(1 for row in split_rows if row[_MULTI]),
            scenes=sorted({row[_SCENE] for row in split_rows}, key=_scene_order),
            intent_counts={intent: intents.get(intent, 0) for intent in INTENTS},
        ))


def _scene_order(scene: str) -> tuple[int, str]:
    digits = "".join(ch for ch in scene if ch.isdigit())
    return (int(digits) if digits else math.inf, scene)


def _skip_text(card: DataCard) -> str:
    parts = [f"{reason}: {count}" for reason, count in card.skipped_trajectories.items()]
    return "; ".join(parts) or "nothing to read"
