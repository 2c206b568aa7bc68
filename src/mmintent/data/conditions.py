"""Seeded placement of the agent and the objects in the conditions of docs/dataset.md.

Each annotation gives 28 instances (``INSTANCE_PLAN``): a command and the condition its scene
is placed in. A placement moves the agent (and, for ``recep_near`` / ``recep_far``, the target)
relative to the real ALFRED positions, inside the scene's room (``Room``), with distances and
bearings kept a small margin away from the label boundaries (R = 0.5 m, 60 degrees), so that a
label recomputed from the stored positions never flips by floating-point rounding.

All randomness comes from the generator passed in; ``annotation_rng`` derives one generator per
annotation from the seed and the annotation's identity, so a build does not depend on the order
in which annotations are visited.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from mmintent.core.geometry import (
    FAR, FIELD_OF_ACTION_DEG, NEAR_ANGLED, NEAR_FACING, RECEP_FAR, RECEP_NEAR, REACH_M,
    Point, command_holding, direction_deg, distance_m,
)

FAR_SAMPLED = "far_sampled"  # far, always sampled (never the real start pose)
RANDOM = "random"  # any of the conditions: for commands whose label does not depend on the scene
REAL = "real"  # target and receptacle stay at their ALFRED positions

# The 28 instances of one annotation: (command, condition of the next object, condition of
# the target vs the receptacle). ``far`` is the real ALFRED start pose where it is far (in
# the not-holding case), else sampled (docs/dataset.md, "Conditions" and "Labels").
INSTANCE_PLAN: tuple[tuple[str, str, str], ...] = (
    *(("H", pre, carry)
      for pre in (NEAR_FACING, NEAR_ANGLED, FAR, FAR_SAMPLED)
      for carry in (RECEP_NEAR, RECEP_FAR)),
    ("G1", RANDOM, RANDOM), ("G1", RANDOM, RANDOM),
    ("P", NEAR_FACING, REAL), ("P", NEAR_ANGLED, REAL), ("P", FAR, REAL),
    ("G2", RANDOM, REAL), ("G2", RANDOM, REAL),
    ("U", NEAR_FACING, REAL), ("U", NEAR_ANGLED, REAL), ("U", FAR, REAL),
    ("G1P", RANDOM, RANDOM),
    ("PG2", NEAR_FACING, REAL), ("PG2", NEAR_ANGLED, REAL), ("PG2", FAR, REAL),
    ("G2U", RANDOM, REAL),
    ("G1PG2", RANDOM, RANDOM),
    ("PG2U", NEAR_FACING, REAL), ("PG2U", NEAR_ANGLED, REAL), ("PG2U", FAR, REAL),
    ("G1PG2U", RANDOM, RANDOM),
)


@dataclass(frozen=True)
class PlacementSettings:
    """How instances are placed; the defaults are those of docs/dataset.md."""

    reach_m: float = REACH_M  # R: farther objects need a GoToLocation first
    field_of_action_deg: float = FIELD_OF_ACTION_DEG  # wider bearings need a RotateAgent first
    min_near_m: float = 0.15  # the closest the agent stands to the object it acts on
    max_far_m: float = 5.0  # the farthest a sampled "far" object is from the agent
    min_recep_m: float = 0.05  # the closest a target moved next to its receptacle comes to it
    min_clearance_m: float = 0.1  # the agent never stands closer than this to the receptacle
    margin_m: float = 0.01  # sampled distances stay this far from R on either side
    margin_deg: float = 0.5  # sampled bearings stay this far from 60 degrees on either side
    room_pad_m: float = 0.25  # the room is the box of the scene's known positions grown by this
    min_room_side_m: float = 2.0  # ... and widened to at least this on each axis
    max_attempts: int = 64  # directions tried before a placement gives up


@dataclass(frozen=True)
class Room:
    """The axis-aligned box in which positions of a scene are placed."""

    x_min: float
    x_max: float
    z_min: float
    z_max: float

    @classmethod
    def around(cls, points: Iterable[Point], pad_m: float, min_side_m: float) -> Room:
        """The bounding box of ``points`` grown by ``pad_m`` and widened to ``min_side_m``."""
        xs, zs = zip(*points, strict=True)
        bounds = []
        for low, high in ((min(xs), max(xs)), (min(zs), max(zs))):
            low, high = low - pad_m, high + pad_m
            if high - low < min_side_m:
                middle = (low + high) / 2.0
                low, high = middle - min_side_m / 2.0, middle + min_side_m / 2.0
            bounds.extend((low, high))
        return cls(*bounds)

    def contains(self, point: Point) -> bool:
        return self.x_min <= point[0] <= self.x_max and self.z_min <= point[1] <= self.z_max

    def ray_extent(self, origin: Point, heading_deg: float) -> float:
        """How far one can go from ``origin`` (inside the room) along ``heading_deg``
        before leaving the room."""
        dx, dz = math.sin(math.radians(heading_deg)), math.cos(math.radians(heading_deg))
        extent = math.inf
        for delta, position, low, high in (
            (dx, origin[0], self.x_min, self.x_max), (dz, origin[1], self.z_min, self.z_max),
        ):
            if delta > 1e-12:
                extent = min(extent, (high - position) / delta)
            elif delta < -1e-12:
                extent = min(extent, (low - position) / delta)
        return extent


@dataclass(frozen=True)
class Placement:
    """Where everything is for one instance."""

    agent: Point  # (x, z) of the agent
    heading_deg: float  # the agent's heading in [0, 360)
    target: Point  # (x, z) of the target; the agent's position when holding
    receptacle: Point  # (x, z) of the receptacle
    holding: bool  # whether the agent holds the target
    condition: str  # e.g. near_facing, random, far+recep_near (H)
    start_pose: bool  # whether the agent is at its real ALFRED start pose


@dataclass(frozen=True)
class RealScene:
    """The real ALFRED positions of one trajectory that placements start from."""

    start: Point  # the agent's start position
    start_heading_deg: float  # the agent's start heading
    target: Point  # the target's position (from the PickupObject objectId)
    receptacle: Point  # the receptacle's position (from the PutObject receptacleObjectId)
    room: Room


class PlacementError(Exception):
    """No placement was found in ``max_attempts`` tries (a degenerate room)."""


def annotation_rng(seed: int, trial_id: str, ann_idx: int) -> np.random.Generator:
    """The generator of one annotation's instances: a function of the seed and the
    annotation's identity only (a SHA-256 digest, not Python's per-process ``hash``)."""
    digest = hashlib.sha256(f"{trial_id}/{ann_idx}".encode()).digest()
    words = [int.from_bytes(digest[i:i + 4], "little") for i in range(0, 16, 4)]
    return np.random.default_rng(np.random.SeedSequence([seed, *words]))


def sample_annotation(
    rng: np.random.Generator, real: RealScene, settings: PlacementSettings = PlacementSettings()
) -> list[tuple[str, Placement]]:
    """The 28 (command, placement) pairs of ``INSTANCE_PLAN`` for one annotation, in order.
    Raises PlacementError if the room leaves no room for a placement."""
    return [
        (command, place(rng, real, command_holding(command), pre, carry, settings))
        for command, pre, carry in INSTANCE_PLAN
    ]


def place(
    rng: np.random.Generator, real: RealScene, holding: bool, pre: str, carry: str,
    settings: PlacementSettings = PlacementSettings(),
) -> Placement:
    """One placement: the target relative to the receptacle by ``carry`` (not holding),
    then the agent relative to the next object by ``pre``."""
    condition = pre if carry in (REAL, RANDOM) else f"{FAR if pre == FAR_SAMPLED else pre}+{carry}"
    if pre == RANDOM:
        choices = (NEAR_FACING, NEAR_ANGLED, FAR_SAMPLED if holding else FAR)
        pre = choices[int(rng.integers(len(choices)))]
    if carry == RANDOM:
        carry = (RECEP_NEAR, RECEP_FAR)[int(rng.integers(2))]
    receptacle = real.receptacle
    if holding:
        agent, heading, start_pose = _place_agent(
            rng, real, receptacle, (), pre, False, settings)
        return Placement(agent, heading, agent, receptacle, True, condition, start_pose)
    target = _place_target(rng, real, carry, settings)
    agent, heading, start_pose = _place_agent(
        rng, real, target, (receptacle,), pre, True, settings)
    return Placement(agent, heading, target, receptacle, False, condition, start_pose)


def _place_target(
    rng: np.random.Generator, real: RealScene, carry: str, settings: PlacementSettings
) -> Point:
    near = distance_m(real.target, real.receptacle) <= settings.reach_m - settings.margin_m
    far = distance_m(real.target, real.receptacle) > settings.reach_m + settings.margin_m
    if carry == REAL or (carry == RECEP_NEAR and near) or (carry == RECEP_FAR and far):
        return real.target
    if carry == RECEP_NEAR:
        low, high = settings.min_recep_m, settings.reach_m - settings.margin_m
    else:
        low, high = settings.reach_m + settings.margin_m, settings.max_far_m
    return _point_around(rng, real.room, real.receptacle, low, high, (), settings)


def _place_agent(
    rng: np.random.Generator, real: RealScene, next_object: Point, others: tuple[Point, ...],
    pre: str, allow_start: bool, settings: PlacementSettings,
) -> tuple[Point, float, bool]:
    """(agent position, heading, whether it is the real start pose); ``far`` takes the real
    start pose if ``allow_start`` and it is far from ``next_object``."""
    reach, margin = settings.reach_m, settings.margin_m
    if pre == FAR and allow_start and distance_m(real.start, next_object) > reach + margin:
        return real.start, _wrap_deg(real.start_heading_deg), True
    if pre in (FAR, FAR_SAMPLED):
        agent = _point_around(
            rng, real.room, next_object, reach + margin, settings.max_far_m, others, settings)
        return agent, _wrap_deg(360.0 * rng.random()), False
    agent = _point_around(
        rng, real.room, next_object, settings.min_near_m, reach - margin, others, settings)
    field, margin_deg = settings.field_of_action_deg, settings.margin_deg
    if pre == NEAR_FACING:
        offset = (2.0 * rng.random() - 1.0) * (field - margin_deg)
    elif pre == NEAR_ANGLED:
        low = field + margin_deg
        offset = (low + (180.0 - low) * rng.random()) * (1.0 if rng.random() < 0.5 else -1.0)
    else:
        raise ValueError(f"unknown condition {pre!r}")
    return agent, _wrap_deg(direction_deg(agent, next_object) + offset), False


def _wrap_deg(angle_deg: float) -> float:
    """``angle_deg`` in [0, 360) (``%`` alone can round a tiny negative angle up to 360)."""
    angle_deg %= 360.0
    return 0.0 if angle_deg >= 360.0 else angle_deg


def _point_around(
    rng: np.random.Generator, room: Room, center: Point, low_m: float, high_m: float,
    avoid: tuple[Point, ...], settings: PlacementSettings,
) -> Point:
    """A point at a distance in [low_m, high_m] from ``center``, inside ``room`` and at least
    ``min_clearance_m`` from every point of ``avoid``: a uniform direction, then a uniform
    distance up to where that direction leaves the room."""
    for _ in range(settings.max_attempts):
        direction = 360.0 * rng.random()
        top = min(high_m, room.ray_extent(center, direction))
        if top < low_m:
            continue
        distance = low_m + (top - low_m) * rng.random()
        radians = math.radians(direction)
        point = (center[0] + distance * math.sin(radians), center[1] + distance * math.cos(radians))
        if all(distance_m(point, other) >= settings.min_clearance_m for other in avoid):
            return point
    raise PlacementError(
        f"no point {low_m:.2f}-{high_m:.2f} m from ({center[0]:.2f}, {center[1]:.2f}) "
        f"inside the room after {settings.max_attempts} tries")
