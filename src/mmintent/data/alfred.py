"""A reader for ALFRED's official ``json_2.1.0`` annotations, into typed records.

The layout is ``json_2.1.0/<split>/<task folder>/<trial_id>/traj_data.json`` (test splits
drop the task folder). One ``traj_data.json`` becomes one ``Trajectory``: its scene and the
agent's start pose, the high-level plan (``None`` for the test splits, which hide it) and
the crowd-sourced annotations. A file that is missing, unreadable or malformed raises a
``DataError`` that names the file and says what is wrong.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mmintent.core.errors import DataError
from mmintent.core.inputs import coordinate_problem
from mmintent.core.jsonfiles import read_json

TRAJECTORY_FILE = "traj_data.json"
MAX_TRAJECTORY_BYTES = 16 * 2**20  # ALFRED's traj_data.json files are at most a few hundred kB
GRID_STEP_M = 0.25  # one step of the grid of ``loc|gx|gz|rot|horizon`` strings
ROTATION_STEP_DEG = 90.0  # one step of the ``rot`` field of a location string
PLAN_SPLITS = ("train", "valid_seen", "valid_unseen")  # splits that carry a ``plan``
TEST_SPLITS = ("tests_seen", "tests_unseen")  # splits whose ``plan`` the benchmark hides
NO_OP = "NoOp"  # the plan's closing step; not an action of the task
TASK_TYPES = (  # ALFRED's seven task types, the first part of a task folder's name
    "look_at_obj_in_light", "pick_and_place_simple", "pick_and_place_with_movable_recep",
    "pick_clean_then_place_in_recep", "pick_cool_then_place_in_recep",
    "pick_heat_then_place_in_recep", "pick_two_obj_and_place",
)

Point = tuple[float, float]  # (x, z) in metres


@dataclass(frozen=True)
class GridLocation:
    """A ``GotoLocation`` destination, ``loc|gx|gz|rot|horizon``, on ALFRED's 0.25 m grid."""

    grid_x: int  # x in grid steps
    grid_z: int  # z in grid steps
    rotation_steps: int  # heading in steps of 90 degrees
    horizon_deg: float  # camera pitch in degrees (positive looks down)

    @property
    def point(self) -> Point:
        """The destination's (x, z) in metres."""
        return (self.grid_x * GRID_STEP_M, self.grid_z * GRID_STEP_M)

    @property
    def rotation_deg(self) -> float:
        """The heading at the destination in degrees, in [0, 360)."""
        return (self.rotation_steps * ROTATION_STEP_DEG) % 360.0


@dataclass(frozen=True)
class ObjectId:
    """An AI2-THOR object id, ``Type|x|y|z`` or ``Type|x|y|z|Part`` (e.g. ``Sink|..|SinkBasin``)."""

    object_type: str  # the object's type, e.g. ``Sink``
    x: float  # metres
    y: float  # metres (height)
    z: float  # metres
    part: str | None  # the sub-object the id names, e.g. ``SinkBasin``; None for most objects
    text: str = field(default="", compare=False)  # as ALFRED writes it: ``Sink|..|SinkBasin``

    @property
    def point(self) -> Point:
        """The object's (x, z) in metres."""
        return (self.x, self.z)

    @property
    def kind(self) -> str:
        """The type of what the id names: the part's type if there is one (``SinkBasin``,
        ``AppleSliced`` for ``AppleSliced_0``), else the object's type."""
        if self.part:
            return self.part.split("_", 1)[0]
        return self.object_type


@dataclass(frozen=True)
class AgentPose:
    """The agent's start pose, ``scene.init_action``."""

    x: float  # metres
    y: float  # metres (height)
    z: float  # metres
    rotation_deg: float  # heading about the vertical axis; 0 faces +z, 90 faces +x
    horizon_deg: float  # camera pitch in degrees

    @property
    def point(self) -> Point:
        return (self.x, self.z)


@dataclass(frozen=True)
class ObjectPose:
    """One entry of ``scene.object_poses``: a movable object's position."""

    name: str  # e.g. ``CellPhone_3bc3970e``
    x: float
    y: float
    z: float

    @property
    def object_type(self) -> str:
        return self.name.split("_", 1)[0]

    @property
    def point(self) -> Point:
        return (self.x, self.z)


@dataclass(frozen=True)
class Scene:
    """The environment and its initial state."""

    floor_plan: str  # e.g. ``FloorPlan214``: the environment, the unit of the splits
    agent_start: AgentPose  # ``scene.init_action``
    object_poses: tuple[ObjectPose, ...]  # ``scene.object_poses`` (empty if absent)


@dataclass(frozen=True)
class PlanStep:
    """One step of ``plan.high_pddl``."""

    high_idx: int  # position in the plan
    action: str  # ``discrete_action.action``: GotoLocation, PickupObject, PutObject, NoOp, ...
    args: tuple[str, ...]  # ``discrete_action.args``
    location: GridLocation | None  # ``planner_action.location`` (GotoLocation steps)
    object_id: ObjectId | None  # ``planner_action.objectId``: the manipulated object
    receptacle_id: ObjectId | None  # ``planner_action.receptacleObjectId`` (PutObject steps)
    # The type of the receptacle that holds the manipulated object when the step starts
    # (``planner_action.coordinateReceptacleObjectId[0]``, e.g. ``SideTable`` for the table a
    # picked-up alarm clock lay on); None where the plan does not say.
    holder_type: str | None = None
    # Where that receptacle is, (x, y, z) in metres: the same field's coordinates are in
    # quarter metres, [x, x, z, z, y, y] (they agree with the receptacle's own object id to
    # 2 cm in 86 % of ALFRED's pick-up steps; the rest name a receptacle no id gives).
    holder_point: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Annotation:
    """One crowd-sourced annotation, ``turk_annotations.anns[index]``."""

    index: int  # position in ``anns``
    task_desc: str  # the high-level goal
    high_descs: tuple[str, ...]  # one instruction per high-level action, NoOp excluded
    assignment_id: str  # the crowd worker's assignment ('' if absent)


@dataclass(frozen=True)
class Trajectory:
    """One ``traj_data.json``."""

    path: Path  # the file it was read from
    split: str  # the ALFRED split folder it lies in ('' if unknown)
    task_type: str  # e.g. ``pick_and_place_simple``
    task_id: str  # the trial id, e.g. ``trial_T20190907_072303_146844``
    scene: Scene
    plan: tuple[PlanStep, ...] | None  # None where the split hides it (tests_*)
    annotations: tuple[Annotation, ...]
    pddl_params: Mapping[str, Any] = field(default_factory=dict)  # e.g. object_target

    def plan_actions(self) -> tuple[str, ...]:
        """The high-level plan's actions without ``NoOp``; () if there is no plan."""
        if self.plan is None:
            return ()
        return tuple(step.action for step in self.plan if step.action != NO_OP)


def parse_location(text: str) -> GridLocation:
    """Parse ``loc|gx|gz|rot|horizon``, e.g. ``loc|1|-7|2|45``; ValueError if malformed."""
    parts = text.split("|") if isinstance(text, str) else []
    if len(parts) != 5 or parts[0] != "loc":
        raise ValueError(f"bad location {text!r}: expected 'loc|gx|gz|rot|horizon'")
    try:
        grid_x, grid_z, rotation = (int(part) for part in parts[1:4])
        horizon = float(parts[4])
    except ValueError:
        raise ValueError(
            f"bad location {text!r}: expected integer grid steps gx, gz, rot and a number horizon"
        ) from None
    if not math.isfinite(horizon):
        raise ValueError(f"bad location {text!r}: horizon is not a finite number")
    for steps in (grid_x, grid_z):
        problem = coordinate_problem(steps * GRID_STEP_M)
        if problem is not None:
            raise ValueError(f"bad location {text[:60]!r}: {problem}")
    return GridLocation(grid_x, grid_z, rotation, horizon)


def parse_object_id(text: str) -> ObjectId:
    """Parse ``Type|x|y|z`` or ``Type|x|y|z|Part``, e.g. ``AlarmClock|+00.25|+00.81|-02.51``;
    ValueError if malformed."""
    parts = text.split("|") if isinstance(text, str) else []
    if len(parts) not in (4, 5) or not parts[0]:
        raise ValueError(f"bad object id {text!r}: expected 'Type|x|y|z' or 'Type|x|y|z|Part'")
    try:
        x, y, z = (float(part) for part in parts[1:4])
    except ValueError:
        raise ValueError(f"bad object id {text!r}: x, y, z must be numbers") from None
    for value in (x, y, z):
        problem = coordinate_problem(value)
        if problem is not None:
            raise ValueError(f"bad object id {text[:60]!r}: {problem}")
    part = parts[4] if len(parts) == 5 and parts[4] else None
    return ObjectId(parts[0], x, y, z, part, text)


def read_trajectory(path: str | Path, split: str = "") -> Trajectory:
    """Read one ``traj_data.json``; DataError naming the file and the fault if it is missing,
    unreadable or malformed."""
    path = Path(path)
    raw = read_json(path, max_bytes=MAX_TRAJECTORY_BYTES)
    try:
        return _trajectory(raw, path, split)
    except _Malformed as error:
        raise DataError(f"{path}: {error}") from None


def find_trajectory_files(folder: Path) -> Iterator[Path]:
    """Every ``traj_data.json`` under ``folder``, in sorted order."""
    yield from sorted(folder.rglob(TRAJECTORY_FILE))


def folder_task_type(path: Path) -> str | None:
    """The task type that the official layout's task folder of ``path`` (a traj_data.json)
    names, e.g. ``pick_and_place_simple`` for ``pick_and_place_simple-Mug-None-Desk-301/
    trial_T.../traj_data.json``; None if that folder does not name a known task type."""
    task_type = Path(path).parent.parent.name.split("-", 1)[0]
    return task_type if task_type in TASK_TYPES else None


class _Malformed(Exception):
    """A fault in the content of a trajectory file; ``read_trajectory`` adds the path."""


def _get(node: Any, key: str, where: str) -> Any:
    if not isinstance(node, dict):
        raise _Malformed(f"{where or 'top level'} is not a JSON object")
    if key not in node:
        raise _Malformed(f"missing key '{where + '.' if where else ''}{key}'")
    return node[key]


def _number(node: Any, key: str, where: str) -> float:
    value = _get(node, key, where)
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(float(value)):
        raise _Malformed(f"'{where}.{key}' is {_shown(value)}, expected a finite number")
    problem = coordinate_problem(float(value))
    if problem is not None:
        raise _Malformed(f"'{where}.{key}': {problem}")
    return float(value)


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _string(node: Any, key: str, where: str) -> str:
    value = _get(node, key, where)
    if not isinstance(value, str):
        raise _Malformed(f"'{where + '.' if where else ''}{key}' is {value!r}, expected a string")
    return value


def _list(node: Any, key: str, where: str) -> list:
    value = _get(node, key, where)
    if not isinstance(value, list):
        raise _Malformed(f"'{where + '.' if where else ''}{key}' is not a list")
    return value


def _trajectory(raw: Any, path: Path, split: str) -> Trajectory:
    if not isinstance(raw, dict):
        raise _Malformed(f"expected a JSON object at the top level, got {type(raw).__name__}")
    plan = None
    if "plan" in raw:
        plan = tuple(
            _plan_step(step, f"plan.high_pddl[{i}]")
            for i, step in enumerate(_list(raw["plan"], "high_pddl", "plan"))
        )
    anns = _list(_get(raw, "turk_annotations", ""), "anns", "turk_annotations")
    pddl_params = raw.get("pddl_params", {})
    return Trajectory(
        path=path,
        split=split,
        task_type=_string(raw, "task_type", ""),
        task_id=_string(raw, "task_id", ""),
        scene=_scene(_get(raw, "scene", "")),
        plan=plan,
        annotations=tuple(
            _annotation(ann, i, f"turk_annotations.anns[{i}]") for i, ann in enumerate(anns)
        ),
        pddl_params=pddl_params if isinstance(pddl_params, dict) else {},
    )


def _scene(raw: Any) -> Scene:
    start = _get(raw, "init_action", "scene")
    where = "scene.init_action"
    agent = AgentPose(
        x=_number(start, "x", where),
        y=_number(start, "y", where) if isinstance(start, dict) and "y" in start else 0.0,
        z=_number(start, "z", where),
        rotation_deg=_number(start, "rotation", where),
        horizon_deg=(
            _number(start, "horizon", where) if isinstance(start, dict) and "horizon" in start
            else 0.0
        ),
    )
    poses = []
    for i, pose in enumerate(raw.get("object_poses", []) if isinstance(raw, dict) else []):
        where_pose = f"scene.object_poses[{i}]"
        position = _get(pose, "position", where_pose)
        where_position = f"{where_pose}.position"
        poses.append(ObjectPose(
            name=_string(pose, "objectName", where_pose),
            x=_number(position, "x", where_position),
            y=_number(position, "y", where_position),
            z=_number(position, "z", where_position),
        ))
    return Scene(_string(raw, "floor_plan", "scene"), agent, tuple(poses))


def _plan_step(raw: Any, where: str) -> PlanStep:
    discrete = _get(raw, "discrete_action", where)
    action = _string(discrete, "action", f"{where}.discrete_action")
    args = discrete.get("args", [])
    planner = raw.get("planner_action", {}) if isinstance(raw, dict) else {}
    if not isinstance(planner, dict):
        raise _Malformed(f"'{where}.planner_action' is not a JSON object")

    def parsed(key: str, parse):
        if key not in planner:
            return None
        try:
            return parse(planner[key])
        except ValueError as error:
            raise _Malformed(f"'{where}.planner_action.{key}': {error}") from None

    high_idx = raw.get("high_idx", 0)
    return PlanStep(
        high_idx=high_idx if isinstance(high_idx, int) else 0,
        action=action,
        args=tuple(str(arg) for arg in args) if isinstance(args, list) else (),
        location=parsed("location", parse_location),
        object_id=parsed("objectId", parse_object_id),
        receptacle_id=parsed("receptacleObjectId", parse_object_id),
        holder_type=_holder_type(planner.get("coordinateReceptacleObjectId")),
        holder_point=_holder_point(planner.get("coordinateReceptacleObjectId")),
    )


def _holder_type(raw: Any) -> str | None:
    """The type in ``coordinateReceptacleObjectId`` (``[type, [bounds]]``); None if absent or
    not of that shape (the field is informative, not needed to read a trajectory)."""
    if isinstance(raw, list) and raw and isinstance(raw[0], str) and raw[0]:
        return raw[0]
    return None


def _holder_point(raw: Any) -> tuple[float, float, float] | None:
    """The (x, y, z) in metres of ``coordinateReceptacleObjectId``'s quarter-metre
    ``[x, x, z, z, y, y]``; None if absent or not of that shape."""
    if _holder_type(raw) is None or len(raw) < 2 or not isinstance(raw[1], list):
        return None
    values = raw[1]
    if len(values) != 6 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in values):
        return None
    x, z, y = ((values[i] + values[i + 1]) / 8.0 for i in (0, 2, 4))
    return (x, y, z)


def _annotation(raw: Any, index: int, where: str) -> Annotation:
    high_descs = _list(raw, "high_descs", where)
    for i, text in enumerate(high_descs):
        if not isinstance(text, str):
            raise _Malformed(f"'{where}.high_descs[{i}]' is {text!r}, expected a string")
    assignment = raw.get("assignment_id", "")
    return Annotation(
        index=index,
        task_desc=_string(raw, "task_desc", where),
        high_descs=tuple(high_descs),
        assignment_id=assignment if isinstance(assignment, str) else "",
    )
