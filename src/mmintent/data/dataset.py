"""The situated intent dataset: the annotations of a source (``mmintent.data.sources``: ALFRED
pick-and-place trajectories, or the synthetic set), each turned into 28 instances (command,
scene placement, label), split by environment into train / valid / test (or written into one
named split), as Parquet files of ``mmintent.data.rows`` with a data card. ``docs/dataset.md``
describes the whole recipe.

``build_dataset`` does this for any source; ``prepare`` (what ``mmintent prepare`` runs) for
ALFRED. Labels are ``geometry.command_actions`` of each row's own features, and the features
``geometry.scene_features`` of its own stored positions.
"""

from __future__ import annotations

import hashlib
import math
import re
import shutil
import time
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from mmintent.core import geometry
from mmintent.core.errors import DataError, MmintentError
from mmintent.core.outputs import check_out_dir, partial_folder, replace_folder
from mmintent.core.intents import INTENTS
from mmintent.core.scene_features import SceneFeatureValues
from mmintent.data.conditions import (
    PlacementError,
    PlacementSettings,
    annotation_rng,
    sample_annotation,
)
from mmintent.data.datacard import DataCard, SplitStats, build_notes
from mmintent.data.mentions import ROLES, SEGMENT_ROLES
from mmintent.data.rooms import RealRoom, room_stats, write_rooms
from mmintent.data.rows import Row, build_row, write_rows
from mmintent.data.sources import DatasetSource, Skip, SourceItem
from mmintent.data.sources.alfred import AlfredSource
from mmintent.data.splits import SPLIT_FRACTIONS, SPLIT_NAMES, assign_scenes, choose_augmented

# The version of what the builder writes: raised with every change that changes the rows of
# some source and seed, so that data built by older code is never reused as if current
# (``mmintent reproduce`` keys its data on it). 2: the entity columns after the paper's.
BUILDER_VERSION = 2
_COMMAND_ORDER = {command: i for i, command in enumerate(geometry.COMMANDS)}
_SPLIT_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def prepare(
    alfred_dir: Path, out_dir: Path, seed: int = 0, augment_pct: float = 100.0,
    single_split: str | None = None, progress: bool = True,
    settings: PlacementSettings = PlacementSettings(), out_of_scope: bool = False,
    force: bool = False,
) -> DataCard:
    """Build the dataset from ``alfred_dir`` (the json_2.1.0 folder, or with ``single_split``
    any folder of trajectories) into ``out_dir``: train/valid/test.parquet (or
    ``<single_split>.parquet``), datacard.json and datacard.md. With ``out_of_scope`` also
    ``out_of_scope_<split>.parquet`` (``mmintent.data.out_of_scope``, on the scene split of
    the in-scope files, whose bytes are the same either way). Returns the data card."""
    card = build_dataset(AlfredSource(Path(alfred_dir), single_split), out_dir, seed,
                         augment_pct, single_split, progress, settings, force=force)
    if out_of_scope:
        from mmintent.data.out_of_scope import build_beside

        card.out_of_scope = build_beside(Path(card.alfred_dir), Path(out_dir), seed,
                                         single_split)
        try:
            card.write(Path(out_dir))  # the data card, rewritten atomically with the new files
        except OSError as error:
            raise DataError(f"cannot write the data card into {out_dir}: {error}") from None
    return card


def build_dataset(
    source: DatasetSource, out_dir: Path, seed: int = 0, augment_pct: float = 100.0,
    single_split: str | None = None, progress: bool = True,
    settings: PlacementSettings = PlacementSettings(),
    fractions: Sequence[float] = SPLIT_FRACTIONS, force: bool = False,
) -> DataCard:
    """Build the dataset of ``source`` into ``out_dir``: the 28 instances of every usable
    annotation, scenes assigned to train / valid / test in ``fractions`` of the instances (or
    everything into ``single_split``), multi-intent train rows kept for ``augment_pct`` % of
    the train annotations; the Parquet files and datacard.json / datacard.md. Returns the
    data card."""
    started = time.perf_counter()
    out_dir = Path(out_dir)
    _check_settings(seed, augment_pct, single_split)
    check_out_dir(out_dir, output_files(single_split), "prepare", force)
    card = DataCard(
        alfred_dir=source.location(), out_dir=str(out_dir), seed=seed,
        augment_pct=float(augment_pct), single_split=single_split, settings=asdict(settings),
        splits=[], files={}, trajectories_found=0, trajectories_used=0, annotations_used=0,
        built_instances=0, written_instances=0, start_pose_instances=0, build_seconds=0.0,
        source=source.name, title=source.title, builder_version=BUILDER_VERSION)
    card.notes = build_notes(settings)

    rows: list[Row] = []
    rooms: dict[str, RealRoom] = {}
    seen_trials: dict[str, str] = {}
    skipped: Counter = Counter()
    for entry in source.items(card, settings, progress):
        if isinstance(entry, SourceItem) and entry.trial_id in seen_trials:
            entry = Skip("duplicate trial id", f"trial {entry.trial_id} is also in "
                         f"{seen_trials[entry.trial_id]}", entry.path)
        if isinstance(entry, Skip):
            skipped[entry.category] += entry.count
            if entry.detail:
                card.skipped_files.append({"path": entry.path, "reason": entry.detail})
            continue
        before = len(rows)
        _build_rows(entry, seed, settings, rows, card)
        if len(rows) == before:
            skipped["no usable annotation"] += 1
        else:
            card.trajectories_used += 1
            seen_trials[entry.trial_id] = entry.path
            if entry.room is not None:
                rooms[entry.trial_id] = entry.room
    card.skipped_trajectories = dict(sorted((k, n) for k, n in skipped.items() if n))
    card.skipped_annotations = dict(sorted(Counter(
        entry["category"] for entry in card.skipped_annotation_list).items()))
    for entry in card.skipped_annotation_list:
        del entry["category"]
    if not rows:
        raise DataError(
            f"{source.location()}: no usable pick-and-place trajectories among "
            f"{card.trajectories_found} trajectory files ({_skip_text(card)})")
    card.built_instances = len(rows)

    split_names = _assign_splits(rows, seed, single_split, fractions)
    rows = _drop_unaugmented(rows, seed, augment_pct)
    # the whole dataset is written into a temporary sibling folder and renamed into place:
    # a folder at its name always holds the splits and the data card of one build
    try:
        partial = partial_folder(out_dir)
    except OSError as error:
        raise DataError(f"cannot create output folder {out_dir}: {error}") from None
    try:
        _write(rows, split_names, partial, card)
        if rooms:
            _write_rooms(rooms, rows, partial, card)
        card.written_instances = len(rows)
        card.start_pose_instances = sum(row.start_pose for row in rows)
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
    return (*(f"{name}.parquet" for name in splits),
            *(f"out_of_scope_{name}.parquet" for name in splits), "rooms.parquet",
            "datacard.json", "datacard.md")


def _check_settings(seed: int, augment_pct: float, single_split: str | None) -> None:
    if not isinstance(seed, int) or seed < 0:
        raise MmintentError(f"seed must be a non-negative integer, got {seed!r}")
    if not 0.0 <= float(augment_pct) <= 100.0:
        raise MmintentError(f"augment must be a percentage in [0, 100], got {augment_pct!r}")
    if single_split is not None and not _SPLIT_NAME.match(single_split):
        raise MmintentError(
            f"single split name {single_split!r} must be letters, digits, '_', '-' or '.'")


def _build_rows(
    item: SourceItem, seed: int, settings: PlacementSettings, rows: list[Row], card: DataCard
) -> None:
    """Append the 28 rows of each usable annotation of ``item`` (split left empty)."""
    used = 0
    for ann in item.annotations:
        reason = ann.problem
        if reason is None:
            try:
                pairs = sample_annotation(annotation_rng(seed, item.trial_id, ann.index),
                                          item.real, settings)
            except PlacementError as error:
                reason = f"no placement in the room: {error}"
        if reason is not None:
            category = reason.split(":")[0]
            card.skipped_annotation_list.append(
                {"path": item.path, "ann_idx": ann.index, "reason": reason,
                 "category": category})
            continue
        used += 1
        _count_entity_segments(card, ann.segment_roles)
        per_command: Counter = Counter()
        for command, placement in pairs:
            k = per_command[command]
            per_command[command] += 1
            row = build_row(f"{item.trial_id}:{ann.index}:{command}:{k}", item.scene,
                            item.trial_id, ann.index, command, ann.texts[command], placement,
                            item.target_type, item.receptacle_type)
            row.origin_type = item.origin_type
            row.entities = list(ann.entities.get(command, ()))
            if item.room is not None:
                row.target_id = item.room.target_id
                row.receptacle_id = item.room.receptacle_id
                row.origin_id = item.room.origin_id
            _check_condition(placement.condition, SceneFeatureValues(*row.features),
                             placement.holding)
            rows.append(row)
    card.annotations_used += used


def _count_entity_segments(card: DataCard, segment_roles: dict[str, tuple[str, ...]]) -> None:
    """Count in ``card`` which roles each segment's instruction names (one annotation used)."""
    for segment, named in segment_roles.items():
        counts = card.entity_segments.setdefault(segment, {"instructions": 0})
        counts["instructions"] += 1
        for role in SEGMENT_ROLES[segment]:
            counts[role] = counts.get(role, 0) + (role in named)


def _check_condition(condition: str, features: SceneFeatureValues, holding: bool) -> None:
    """The placement's condition must be what the geometry says (a bug otherwise)."""
    if condition == "random":
        return
    pre, _, carry = condition.partition("+")
    next_distance = features.agent_receptacle_m if holding else features.agent_target_m
    ok = geometry.reach_condition(next_distance, features.bearing_deg) == pre
    if carry:
        ok = ok and geometry.receptacle_condition(features.target_receptacle_m) == carry
    if not ok:
        raise RuntimeError(f"placement for {condition} has features {features}")


def _assign_splits(
    rows: list[Row], seed: int, single_split: str | None, fractions: Sequence[float]
) -> list[str]:
    """Fill in each row's split; returns the split names in file order."""
    if single_split is not None:
        for row in rows:
            row.split = single_split
        return [single_split]
    sizes = Counter(row.scene for row in rows)
    scene_split = assign_scenes(sizes, seed, fractions)
    for row in rows:
        row.split = scene_split[row.scene]
    return list(SPLIT_NAMES)


def _drop_unaugmented(rows: list[Row], seed: int, augment_pct: float) -> list[Row]:
    """In train, keep multi-intent rows only of the seeded ``augment_pct`` % of annotations."""
    if augment_pct >= 100.0:
        return rows
    train = {(row.trial_id, row.ann_idx) for row in rows if row.split == "train"}
    chosen = choose_augmented(train, augment_pct, seed)
    return [row for row in rows
            if not (row.split == "train" and row.multi_intent
                    and (row.trial_id, row.ann_idx) not in chosen)]


def _write(rows: list[Row], split_names: list[str], out_dir: Path, card: DataCard) -> None:
    """One Parquet file per split, rows sorted by scene, trial, annotation and command
    (``out_dir`` is the temporary folder that ``build_dataset`` renames into place)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DataError(f"cannot create output folder {out_dir}: {error}") from None
    by_split: dict[str, list[Row]] = defaultdict(list)
    for row in rows:
        by_split[row.split].append(row)
    for name in split_names:
        split_rows = sorted(by_split[name], key=lambda r: (
            r.scene, r.trial_id, r.ann_idx, _COMMAND_ORDER[r.command], r.id))
        path = out_dir / f"{name}.parquet"
        card.files[path.name] = write_rows(split_rows, path)
        intents = Counter(row.intent for row in split_rows)
        card.splits.append(SplitStats(
            name=name, instances=len(split_rows),
            annotations=len({(row.trial_id, row.ann_idx) for row in split_rows}),
            trajectories=len({row.trial_id for row in split_rows}),
            multi_intent=sum(1 for row in split_rows if row.multi_intent),
            scenes=sorted({row.scene for row in split_rows}, key=_scene_order),
            intent_counts={intent: intents.get(intent, 0) for intent in INTENTS},
            entity_rows={role: sum(1 for row in split_rows
                                   if any(e["entity"] == role for e in row.entities))
                         for role in ROLES},
        ))


def _write_rooms(rooms: dict[str, RealRoom], rows: list[Row], out_dir: Path,
                 card: DataCard) -> None:
    """``rooms.parquet``: the real rooms of the trajectories that have written rows."""
    split_of = {row.trial_id: row.split for row in rows}
    kept = {trial: room for trial, room in rooms.items() if trial in split_of}
    path = out_dir / "rooms.parquet"
    try:
        write_rooms(path, kept, split_of)
    except OSError as error:
        raise DataError(f"cannot write {path}: {error}") from None
    card.files[path.name] = hashlib.sha256(path.read_bytes()).hexdigest()
    card.rooms = room_stats(kept)


def _scene_order(scene: str) -> tuple[int, str]:
    digits = "".join(ch for ch in scene if ch.isdigit())
    return (int(digits) if digits else math.inf, scene)


def _skip_text(card: DataCard) -> str:
    parts = [f"{reason}: {count}" for reason, count in card.skipped_trajectories.items()]
    return "; ".join(parts) or "nothing to read"
