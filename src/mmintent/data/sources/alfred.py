"""ALFRED as a dataset source: the ``pick_and_place_simple`` trajectories of the official
``json_2.1.0`` layout (the splits with a plan: train, valid_seen, valid_unseen), or with a
single split any folder of trajectories.

A usable trajectory has the plan GotoLocation, PickupObject, GotoLocation, PutObject; its four
instructions are the segments G1 (go to the target), P (pick it up), G2 (go to the
receptacle) and U (put it there), and its task description is the command H. The real start
pose and object positions, and the room around everything known, come from the trajectory.
"""

from __future__ import annotations

import sys
import unicodedata
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

from mmintent.core import geometry
from mmintent.core.errors import DataError
from mmintent.core.inputs import command_problem
from mmintent.data.alfred import (
    PLAN_SPLITS,
    TEST_SPLITS,
    TRAJECTORY_FILE,
    Trajectory,
    find_trajectory_files,
    folder_task_type,
    read_trajectory,
)
from mmintent.data.conditions import PlacementSettings, RealScene, Room
from mmintent.data.datacard import DataCard
from mmintent.data.mentions import join_segments, label_segment
from mmintent.data.rooms import FloorPlanReceptacles, build_room
from mmintent.data.sources import DatasetSource, Skip, SourceAnnotation, SourceItem

TASK_TYPE = "pick_and_place_simple"
PLAN_SHAPE = ("GotoLocation", "PickupObject", "GotoLocation", "PutObject")
SEGMENT_INDEX = {"G1": 0, "P": 1, "G2": 2, "U": 3}  # position of each segment in high_descs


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


class AlfredSource(DatasetSource):
    """The trajectories under ``alfred_dir``; with ``single_split``, any folder of them."""

    name = "alfred"
    title = "situated pick-and-place intents from ALFRED"

    def __init__(self, alfred_dir: Path, single_split: str | None = None) -> None:
        self.alfred_dir = Path(alfred_dir)
        self.single_split = single_split
        if (self.alfred_dir / "json_2.1.0").is_dir():
            self.alfred_dir = self.alfred_dir / "json_2.1.0"

    def location(self) -> str:
        return str(self.alfred_dir)

    def items(self, card: DataCard, settings: PlacementSettings,
              progress: bool) -> Iterator[SourceItem | Skip]:
        """The trajectories, each with its real room: the rooms need the receptacles of every
        trajectory of a floor plan, so all are read before the first is given."""
        files, others = self._discover(card)
        # counted from the folders, not read for rows
        yield Skip("no plan", count=sum(card.no_plan.values()))
        yield Skip("other task type", count=sum(card.other_task_types.values()))
        if progress:
            from tqdm import tqdm
            files = tqdm(files, desc="reading ALFRED", unit="traj", file=sys.stderr)
        receptacles = FloorPlanReceptacles()
        entries: list[tuple[SourceItem, Trajectory] | Skip] = []
        for split_folder, path in files:
            try:
                entries.append(self._item(path, split_folder, settings, card))
            except Skip as skip:
                entries.append(skip)
                continue
            except (ArithmeticError, ValueError, RecursionError, MemoryError) as error:
                # values the reader's rules let through but no scene can be built from: the
                # file is skipped like a malformed one, never the whole build
                entries.append(Skip("unreadable or malformed file", f"unusable values "
                                    f"({type(error).__name__}: {str(error)[:200]})", str(path)))
                continue
            receptacles.add(entries[-1][1])
        for split_folder, path in others:
            try:
                receptacles.add(read_trajectory(path, split_folder))
            except DataError:
                card.room_evidence_unreadable += 1  # it only lacks evidence for the rooms
        for entry in entries:
            if isinstance(entry, Skip):
                yield entry
                continue
            item, trajectory = entry
            steps = [step for step in trajectory.plan if step.action != "NoOp"]
            room = build_room(trajectory, receptacles, steps[1].object_id,
                              steps[3].receptacle_id, item.origin_type)
            yield replace(item, room=room)

    def _discover(self, card: DataCard
                  ) -> tuple[list[tuple[str, Path]], list[tuple[str, Path]]]:
        """The trajectory files to read for rows, as (split folder, path), and those of other
        task types (read only for the receptacles of the rooms); counts in ``card`` what
        gives no rows: the test splits (they carry no plan) and the task folders of other
        task types (their name says so in the official layout)."""
        alfred_dir = self.alfred_dir
        if not alfred_dir.exists():
            raise DataError(f"ALFRED folder {alfred_dir} does not exist")
        if not alfred_dir.is_dir():
            raise DataError(f"ALFRED folder {alfred_dir} is not a folder")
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
        elif self.single_split is not None:
            found = list(find_trajectory_files(alfred_dir))
            card.trajectories_found = len(found)
            files = [(alfred_dir.name, path) for path in found]
        else:
            raise DataError(
                f"{alfred_dir} has no ALFRED split folders "
                f"({', '.join(PLAN_SPLITS + TEST_SPLITS)}): give the json_2.1.0 folder, or use "
                "--single-split NAME to build one split from any folder of trajectories")
        if card.trajectories_found == 0:
            raise DataError(f"no {TRAJECTORY_FILE} files under {alfred_dir}")
        to_read, others = [], []
        for split_folder, path in files:
            task_type = folder_task_type(path)
            if task_type is None or task_type == TASK_TYPE:
                to_read.append((split_folder, path))
            else:
                card.other_task_types[task_type] = card.other_task_types.get(task_type, 0) + 1
                others.append((split_folder, path))
        return to_read, others

    def _item(self, path: Path, split_folder: str, settings: PlacementSettings,
              card: DataCard) -> tuple[SourceItem, Trajectory]:
        try:
            trajectory = read_trajectory(path, split_folder)
        except DataError as error:
            raise Skip("unreadable or malformed file", str(error).removeprefix(f"{path}: "),
                       str(path)) from None
        if trajectory.plan is None:
            card.no_plan[split_folder] = card.no_plan.get(split_folder, 0) + 1
            raise Skip("no plan")
        if trajectory.task_type != TASK_TYPE:
            card.other_task_types[trajectory.task_type] = (
                card.other_task_types.get(trajectory.task_type, 0) + 1)
            raise Skip("other task type")
        shape = trajectory.plan_actions()
        if shape != PLAN_SHAPE:
            key = ", ".join(shape) or "(empty)"
            card.plan_shapes[key] = card.plan_shapes.get(key, 0) + 1
            raise Skip("plan of another shape")
        steps = [step for step in trajectory.plan if step.action != "NoOp"]
        target, receptacle = steps[1].object_id, steps[3].receptacle_id
        if target is None:
            raise Skip("object position missing", f"plan step {steps[1].high_idx} "
                       "(PickupObject) has no planner_action.objectId", str(path))
        if receptacle is None:
            raise Skip("object position missing", f"plan step {steps[3].high_idx} (PutObject) "
                       "has no planner_action.receptacleObjectId", str(path))
        start = trajectory.scene.agent_start
        known = [start.point, target.point, receptacle.point]
        known += [pose.point for pose in trajectory.scene.object_poses]
        known += [step.location.point for step in steps if step.location is not None]
        room = Room.around(known, settings.room_pad_m, settings.min_room_side_m)
        real = RealScene(start.point, start.rotation_deg, target.point, receptacle.point, room)
        roles = {"target": target.kind, "receptacle": receptacle.kind,
                 "origin": steps[1].holder_type}
        return SourceItem(path=str(trajectory.path), scene=trajectory.scene.floor_plan,
                          trial_id=trajectory.task_id, target_type=target.kind,
                          receptacle_type=receptacle.kind, real=real,
                          annotations=_annotations(trajectory, roles),
                          origin_type=steps[1].holder_type), trajectory


def _annotations(trajectory: Trajectory, roles: dict[str, str | None]
                 ) -> tuple[SourceAnnotation, ...]:
    annotations = []
    for ann in trajectory.annotations:
        problem = _annotation_problem(ann.task_desc, ann.high_descs)
        if problem:
            annotations.append(SourceAnnotation(ann.index, {}, problem))
            continue
        texts = {c: command_text(c, ann.task_desc, ann.high_descs) for c in geometry.COMMANDS}
        entities, segment_roles = _command_entities(ann.task_desc, ann.high_descs, roles, texts)
        annotations.append(SourceAnnotation(ann.index, texts, None, entities, segment_roles))
    return tuple(annotations)


def _command_entities(task_desc: str, high_descs: tuple[str, ...],
                      roles: dict[str, str | None], texts: dict[str, str]
                      ) -> tuple[dict[str, list[dict]], dict[str, tuple[str, ...]]]:
    """The entities of each command's text (as row values): each segment's instruction
    labelled once, a run's entities joined with the offsets of its text; and the roles each
    segment's instruction names."""
    pieces = {"H": segment_text(task_desc)}
    pieces.update((s, segment_text(high_descs[i])) for s, i in SEGMENT_INDEX.items())
    own = {segment: label_segment(text, segment, roles) for segment, text in pieces.items()}
    entities: dict[str, list[dict]] = {}
    for command in geometry.COMMANDS:
        segments = ("H",) if command == "H" else geometry.command_segments(command)
        if " ".join(pieces[s] for s in segments) != texts[command]:  # a bug otherwise
            raise RuntimeError(f"entity offsets of {command} are not into its text")
        entities[command] = [e.to_dict() for e in join_segments(
            [(pieces[s], own[s]) for s in segments])]
    segment_roles = {s: tuple(sorted({e.entity for e in found})) for s, found in own.items()}
    return entities, segment_roles


def _annotation_problem(task_desc: str, high_descs: tuple[str, ...]) -> str | None:
    if len(high_descs) != len(SEGMENT_INDEX):
        return f"high_descs has {len(high_descs)} entries: expected 4"
    for i, text in enumerate(high_descs):
        if not text.strip():
            return f"empty instruction: high_descs[{i}] is empty"
    if not task_desc.strip():
        return "empty task_desc: the high-level task has no text"
    # every command the annotation gives must pass the service's rules
    # (mmintent.core.inputs.command_problem)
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
