"""Real ALFRED rooms: every object a robot would see in a trajectory's room, with ids and
types as in the scene format, and where in it a task's target, receptacle and origin are.

ALFRED does not list a room's furniture, but its plans name it: a receptacle's object id
(``Drawer|+00.95|+00.83|-02.20``) holds its position, and receptacles do not move, so the
receptacles of a floor plan are those named by the plan of any trajectory of that floor plan
(put into, heated in, cooled in, cleaned in, switched on; every task type, every split with a
plan), and those a pick-up step says its object lay on (``coordinateReceptacleObjectId``, a
type and a position; its id is written from them, ``SideTable|+00.25|-00.00|-02.38``). Drawers and cabinets that no plan ever opens stay unknown, so a room holds fewer of
them than the real one. The movable objects are the trajectory's own
``scene.object_poses``.

In a room, objects get short ids ``<Type>_<n>``, numbered per type in the order of their
position (x, then z, then y), so a floor plan's receptacles have the same ids in every room of
it: ``Drawer_2``, ``Pen_3``. Each keeps the ALFRED name or id it came from (``alfred_id``).
"""

from __future__ import annotations

import math
import os
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from mmintent.core.errors import DataError
from mmintent.data.alfred import NO_OP, ObjectId, Trajectory

# Plan steps whose objectId is a fixed receptacle or appliance (the object the step uses).
_APPLIANCE_STEPS = ("HeatObject", "CoolObject", "CleanObject", "ToggleObject")
MATCH_TOLERANCE_M = 0.05  # a plan's object id and its object pose agree to this (x, z)
SAME_RECEPTACLE_M = 0.02  # a pick-up's holder point this near an id of its type is that id
# A part's id (``Sink|x|y|z|SinkBasin``, at its parent's position) and an id of the part's own
# type (``SinkBasin|x|y|z``) this near each other (x, z) name one object: ALFRED's plans use
# both forms for one basin, and a room with both would hold two basins where there is one.
PART_TWIN_M = 0.3


@dataclass(frozen=True)
class RoomObject:
    """One object of a room."""

    id: str  # ``<Type>_<n>``, unique in the room
    type: str  # the ALFRED type, e.g. ``Drawer``; a sink's basin is ``SinkBasin``
    x: float  # metres
    y: float  # metres (height)
    z: float  # metres
    alfred_id: str  # the object pose's name or the plan's object id it came from
    movable: bool  # from ``scene.object_poses`` (True) or a receptacle of the floor plan

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class RealRoom:
    """The room of one trajectory, and its task's objects in it."""

    trial_id: str
    floor_plan: str
    objects: tuple[RoomObject, ...]
    target_id: str | None  # the object picked up (None if no pose matches the plan's id)
    receptacle_id: str | None  # where it is put
    origin_id: str | None  # the receptacle it lies on at the start, where known

    def get(self, object_id: str) -> RoomObject:
        for room_object in self.objects:
            if room_object.id == object_id:
                return room_object
        raise KeyError(object_id)

    def of_type(self, object_type: str) -> list[RoomObject]:
        return [o for o in self.objects if o.type == object_type]


def plan_receptacles(trajectory: Trajectory) -> list[ObjectId]:
    """The fixed receptacles and appliances that ``trajectory``'s plan names: every
    ``PutObject`` receptacle and the object of every heat, cool, clean and switch step. Movable
    receptacles (a mug, a plate) are among them; ``FloorPlanReceptacles`` leaves them out."""
    found = []
    for step in trajectory.plan or ():
        if step.action == NO_OP:
            continue
        if step.receptacle_id is not None:
            found.append(step.receptacle_id)
        if step.action in _APPLIANCE_STEPS and step.object_id is not None:
            found.append(step.object_id)
    return found


class FloorPlanReceptacles:
    """The receptacles of each floor plan, gathered from the plans of its trajectories."""

    def __init__(self) -> None:
        self._ids: dict[str, dict[str, ObjectId]] = defaultdict(dict)  # plan -> id text -> id
        self._holders: dict[str, set[tuple]] = defaultdict(set)  # plan -> (type, x, y, z)
        self.movable_types_: set[str] = set()  # types seen among object poses: never fixed

    def add(self, trajectory: Trajectory) -> None:
        """Take the receptacles of ``trajectory``'s plan and the types of its movable objects."""
        self.movable_types_.update(pose.object_type for pose in trajectory.scene.object_poses)
        floor_plan = trajectory.scene.floor_plan
        known = self._ids[floor_plan]
        for object_id in plan_receptacles(trajectory):
            known.setdefault(_id_text(object_id), object_id)
        for step in trajectory.plan or ():
            if step.action == "PickupObject" and step.holder_type and step.holder_point:
                self._holders[floor_plan].add((step.holder_type, *step.holder_point))

    def of(self, floor_plan: str) -> list[tuple[str, ObjectId]]:
        """The fixed receptacles of ``floor_plan`` as (id text, id), sorted by id text: the
        plans' ids, then each holder point that is no known receptacle of its type (nearer
        than SAME_RECEPTACLE_M), in sorted order so that the result does not depend on the
        order the trajectories were read; a part's id with a twin of the part's own type is
        left out (``_twin``: one basin, not two)."""
        found = [(text, object_id) for text, object_id in self._ids.get(floor_plan, {}).items()
                 if object_id.kind not in self.movable_types_]
        for object_type, x, y, z in sorted(self._holders.get(floor_plan, ())):
            if object_type in self.movable_types_:
                continue
            if any(o.kind == object_type and math.dist(o.point, (x, z)) < SAME_RECEPTACLE_M
                   for _, o in found):
                continue
            holder = ObjectId(object_type, x, y, z, None)
            found.append((_id_text(holder), holder))
        return sorted((text, object_id) for text, object_id in found
                      if _twin(object_id, found) is None)


def _twin(object_id: ObjectId, fixed: list[tuple[str, ObjectId]]) -> str | None:
    """For a part's id (``Sink|..|SinkBasin``), the text of the id of the part's own type
    (``SinkBasin|..``) within PART_TWIN_M among ``fixed``: the same object. None otherwise."""
    if not object_id.part:
        return None
    twins = sorted((math.dist(o.point, object_id.point), text) for text, o in fixed
                   if not o.part and o.kind == object_id.kind
                   and math.dist(o.point, object_id.point) <= PART_TWIN_M)
    return twins[0][1] if twins else None


def build_room(
    trajectory: Trajectory, receptacles: FloorPlanReceptacles, target: ObjectId,
    receptacle: ObjectId, origin_type: str | None,
) -> RealRoom:
    """The room of ``trajectory``: its object poses and its floor plan's receptacles, with
    the ids of the task's ``target`` (the object pose of its type nearest to the plan's id,
    within MATCH_TOLERANCE_M), ``receptacle`` (its plan id) and origin (the receptacle of
    ``origin_type`` nearest to where the pick-up step says the target lay)."""
    entries: list[tuple[str, float, float, float, str, bool]] = [
        (pose.object_type, pose.x, pose.y, pose.z, pose.name, True)
        for pose in trajectory.scene.object_poses]
    fixed = receptacles.of(trajectory.scene.floor_plan)
    known = {text for text, _ in fixed}
    near_pose = any(e[0] == receptacle.kind and math.dist((e[1], e[3]), receptacle.point)
                    <= MATCH_TOLERANCE_M for e in entries)
    receptacle_text = _twin(receptacle, fixed) or _id_text(receptacle)
    if receptacle_text not in known and not near_pose:
        fixed.append((receptacle_text, receptacle))  # a receptacle no pose gives
    entries += [(object_id.kind, object_id.x, object_id.y, object_id.z, text, False)
                for text, object_id in fixed]
    objects = _numbered(entries)
    target_obj = _nearest((o for o in objects if o.movable and o.type == target.kind),
                          target.point, MATCH_TOLERANCE_M)
    receptacle_obj = next((o for o in objects if o.alfred_id == receptacle_text), None)
    if receptacle_obj is None:  # a movable receptacle: its pose, matched like the target
        receptacle_obj = _nearest((o for o in objects if o.movable and o.type == receptacle.kind),
                                  receptacle.point, MATCH_TOLERANCE_M)
    origin_obj = None
    if origin_type:  # the receptacle of that type at the pick-up's holder point, else nearest
        pick_up = next((step for step in trajectory.plan or () if step.action == "PickupObject"
                        and step.holder_type == origin_type), None)
        point = (pick_up.holder_point[0], pick_up.holder_point[2]) if (
            pick_up and pick_up.holder_point) else target.point
        origin_obj = _nearest((o for o in objects if not o.movable and o.type == origin_type),
                              point, math.inf)
    return RealRoom(
        trajectory.task_id, trajectory.scene.floor_plan, tuple(objects),
        target_obj.id if target_obj else None, receptacle_obj.id if receptacle_obj else None,
        origin_obj.id if origin_obj else None)


def _id_text(object_id: ObjectId) -> str:
    """An id as ALFRED writes it (``Type|x|y|z`` or ``Type|x|y|z|Part``)."""
    if object_id.text:
        return object_id.text
    text = "|".join([object_id.object_type, *(f"{v:+06.2f}" for v in
                                              (object_id.x, object_id.y, object_id.z))])
    return f"{text}|{object_id.part}" if object_id.part else text


def _numbered(entries: Iterable[tuple[str, float, float, float, str, bool]]) -> list[RoomObject]:
    by_type: dict[str, list] = defaultdict(list)
    for entry in entries:
        by_type[entry[0]].append(entry)
    objects = []
    for object_type in sorted(by_type):
        ordered = sorted(by_type[object_type], key=lambda e: (e[1], e[3], e[2], e[4]))
        objects += [RoomObject(f"{object_type}_{n}", object_type, x, y, z, alfred_id, movable)
                    for n, (_, x, y, z, alfred_id, movable) in enumerate(ordered, start=1)]
    return objects


def _nearest(candidates: Iterable[RoomObject], point: tuple[float, float],
             tolerance: float) -> RoomObject | None:
    best, best_distance = None, tolerance
    for candidate in candidates:
        distance = math.dist((candidate.x, candidate.z), point)
        if distance <= best_distance:
            best, best_distance = candidate, distance
    return best


def room_stats(rooms: Mapping[str, RealRoom]) -> dict[str, object]:
    """What the data card says about the rooms: their sizes, and how often the task's target
    and receptacle share their type with other objects of the room (the cases where the type
    alone does not say which object is meant)."""
    sizes = sorted(len(room.objects) for room in rooms.values())
    stats: dict[str, object] = {
        "rooms": len(rooms),
        "objects_min": sizes[0] if sizes else 0,
        "objects_median": sizes[len(sizes) // 2] if sizes else 0,
        "objects_max": sizes[-1] if sizes else 0,
    }
    for role in ("target", "receptacle", "origin"):
        located = several = 0
        for room in rooms.values():
            object_id = getattr(room, f"{role}_id")
            if object_id is None:
                continue
            located += 1
            several += len(room.of_type(room.get(object_id).type)) > 1
        stats[f"{role}_located"] = located
        stats[f"{role}_several_of_type"] = several
    return stats


ROOM_OBJECT = pa.struct([
    ("id", pa.string()), ("type", pa.string()), ("x", pa.float64()), ("y", pa.float64()),
    ("z", pa.float64()), ("alfred_id", pa.string()), ("movable", pa.bool_())])
ROOMS_SCHEMA = pa.schema([
    ("trial_id", pa.string()), ("split", pa.string()), ("floor_plan", pa.string()),
    ("objects", pa.list_(ROOM_OBJECT)), ("target_id", pa.string()),
    ("receptacle_id", pa.string()), ("origin_id", pa.string()),
])


def write_rooms(path: Path, rooms: Mapping[str, RealRoom], split_of: Mapping[str, str]) -> None:
    """``rooms`` as one Parquet row per trajectory, sorted by trial id, written to a temporary
    name and renamed (a reader never sees half a file)."""
    ordered = [rooms[trial] for trial in sorted(rooms)]
    table = pa.table({
        "trial_id": [room.trial_id for room in ordered],
        "split": [split_of[room.trial_id] for room in ordered],
        "floor_plan": [room.floor_plan for room in ordered],
        "objects": [[o.to_dict() for o in room.objects] for room in ordered],
        "target_id": [room.target_id for room in ordered],
        "receptacle_id": [room.receptacle_id for room in ordered],
        "origin_id": [room.origin_id for room in ordered],
    }, schema=ROOMS_SCHEMA)
    temporary = path.with_name(f".{path.name}.tmp")
    pq.write_table(table, temporary, compression="zstd")
    os.replace(temporary, path)


def read_rooms(path: str | Path) -> dict[str, RealRoom]:
    """The rooms of a ``rooms.parquet``, by trial id; DataError naming the file if it is not
    one."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as error:
        raise DataError(f"{path}: cannot read rooms ({error})") from None
    missing = [name for name in ROOMS_SCHEMA.names if name not in table.column_names]
    if missing:
        raise DataError(f"{path}: not a rooms file, missing column(s) {', '.join(missing)}")
    rooms = {}
    for row in table.to_pylist():
        objects = tuple(RoomObject(**o) for o in row["objects"])
        rooms[row["trial_id"]] = RealRoom(row["trial_id"], row["floor_plan"], objects,
                                          row["target_id"], row["receptacle_id"], row["origin_id"])
    return rooms


def room_scene(room: RealRoom, agent: tuple[float, float], heading_deg: float,
               holding: bool, target_at: tuple[float, float] | None = None) -> dict:
    """``room`` as a scene in the room form (``docs/scene-format.md``), the agent at ``agent``
    facing ``heading_deg``; holding the task's target if ``holding``, else the target at
    ``target_at`` (a dataset row's placement) or where it is in the room."""
    objects = []
    for room_object in room.objects:
        x, z = room_object.x, room_object.z
        if room_object.id == room.target_id:
            x, z = agent if holding else (target_at or (x, z))
        objects.append({"id": room_object.id, "type": room_object.type, "x": x, "z": z,
                        "y": room_object.y})
    return {"agent": {"x": agent[0], "z": agent[1], "heading_deg": heading_deg},
            "holding": room.target_id if holding else None, "objects": objects}
