"""Scene geometry and the label rules of the assistive agent, shared by the dataset builder
and by prediction on a live scene (docs/dataset.md, "Geometry and the rules of the
assistive agent", "Labels").

Everything is in ALFRED's horizontal plane: positions are (x, z) in metres, headings in
degrees about the vertical axis, 0 facing +z and 90 facing +x, so the heading unit vector at
rotation r is (sin r, cos r) and a positive turn is clockwise seen from above.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

from mmintent.core.intents import GO_TO, PICK_UP, PUT, ROTATE, intent_name
from mmintent.core.scene_features import SCENE_DIM, SceneFeatureValues

REACH_M = 0.5  # an object farther than this needs a GoToLocation first
FIELD_OF_ACTION_DEG = 60.0  # an object within reach but at a larger bearing needs a RotateAgent

Point = tuple[float, float]  # (x, z) in metres

# The ten contiguous runs of the four ALFRED segments, and H, the high-level task.
SEGMENTS: tuple[str, ...] = ("G1", "P", "G2", "U")
COMMANDS: tuple[str, ...] = (
    "H", "G1", "P", "G2", "U", "G1P", "PG2", "G2U", "G1PG2", "PG2U", "G1PG2U",
)


def heading_vector(heading_deg: float) -> Point:
    """The unit vector the agent faces at ALFRED rotation ``heading_deg``."""
    rad = math.radians(heading_deg)
    return (math.sin(rad), math.cos(rad))


def distance_m(a: Point, b: Point) -> float:
    """Euclidean distance between two (x, z) points."""
    return math.hypot(b[0] - a[0], b[1] - a[1])


def direction_deg(origin: Point, point: Point) -> float:
    """The ALFRED heading in [0, 360) that faces ``point`` from ``origin`` (0 if they coincide)."""
    dx, dz = point[0] - origin[0], point[1] - origin[1]
    if dx == 0.0 and dz == 0.0:
        return 0.0
    return math.degrees(math.atan2(dx, dz)) % 360.0


def signed_turn_deg(agent: Point, heading_deg: float, point: Point) -> float:
    """The turn in (-180, 180] that makes the agent face ``point``; positive is clockwise
    (towards larger ALFRED rotation), 0 if the point is at the agent's position."""
    if agent[0] == point[0] and agent[1] == point[1]:
        return 0.0
    turn = (direction_deg(agent, point) - heading_deg) % 360.0
    return turn - 360.0 if turn > 180.0 else turn


def bearing_deg(agent: Point, heading_deg: float, point: Point) -> float:
    """The angle in [0, 180] between the agent's heading and the direction to ``point``;
    0 for a point at the agent's position."""
    dx, dz = point[0] - agent[0], point[1] - agent[1]
    norm = math.hypot(dx, dz)
    if norm == 0.0:
        return 0.0
    hx, hz = heading_vector(heading_deg)
    cosine = (hx * dx + hz * dz) / norm
    return math.degrees(math.acos(max(-1.0, min(1.0, cosine))))


def scene_features(
    agent: Point, heading_deg: float, target: Point, receptacle: Point, holding: bool
) -> SceneFeatureValues:
    """The scene features of ``mmintent.core.scene_features`` for this scene; the next object
    is the receptacle when holding, else the target. A held target is at the agent's
    position, whatever ``target`` says."""
    if holding:
        target = agent
    next_object = receptacle if holding else target
    return SceneFeatureValues(
        agent_target_m=distance_m(agent, target),
        agent_receptacle_m=distance_m(agent, receptacle),
        target_receptacle_m=distance_m(target, receptacle),
        bearing_deg=bearing_deg(agent, heading_deg, next_object),
    )


def pre_actions(next_distance_m: float, next_bearing_deg: float) -> tuple[str, ...]:
    """What must come before acting on the next object: GoToLocation if it is out of reach,
    RotateAgent if it is within reach but outside the field of action, nothing otherwise."""
    if next_distance_m > REACH_M:
        return (GO_TO,)
    if next_bearing_deg > FIELD_OF_ACTION_DEG:
        return (ROTATE,)
    return ()


# The conditions of docs/dataset.md, "Conditions": where the next object is relative to the agent,
# and where the target is relative to its receptacle.
NEAR_FACING, NEAR_ANGLED, FAR = "near_facing", "near_angled", "far"
RECEP_NEAR, RECEP_FAR = "recep_near", "recep_far"


def reach_condition(next_distance_m: float, next_bearing_deg: float) -> str:
    """The condition of the next object: ``far`` (out of reach), ``near_angled`` (within
    reach, outside the field of action) or ``near_facing``; the cases of ``pre_actions``."""
    if next_distance_m > REACH_M:
        return FAR
    return NEAR_ANGLED if next_bearing_deg > FIELD_OF_ACTION_DEG else NEAR_FACING


def receptacle_condition(target_receptacle_m: float) -> str:
    """``recep_near`` if the target is within reach of its receptacle, else ``recep_far``;
    the cases of ``carry_actions``."""
    return RECEP_NEAR if target_receptacle_m <= REACH_M else RECEP_FAR


def carry_actions(target_receptacle_m: float) -> tuple[str, ...]:
    """What must come between picking up the target and putting it on the receptacle."""
    return () if target_receptacle_m <= REACH_M else (GO_TO,)


def command_holding(command: str) -> bool:
    """Whether a command is given with the agent holding the target (it starts with G2 or U)."""
    _check_command(command)
    return command.startswith(("G2", "U"))


def command_segments(command: str) -> tuple[str, ...]:
    """The segments of a command in order, e.g. ``PG2U`` -> (P, G2, U); H is its own segment."""
    _check_command(command)
    if command == "H":
        return ("H",)
    segments, rest = [], command
    while rest:
        segment = next(s for s in SEGMENTS if rest.startswith(s))
        segments.append(segment)
        rest = rest[len(segment):]
    return tuple(segments)


def command_actions(command: str, features: Sequence[float]) -> tuple[str, ...]:
    """The label rule of docs/dataset.md: the actions that ``command`` asks for in the scene that
    ``features`` describes (as returned by ``scene_features`` for the command's holding state)."""
    if len(features) != SCENE_DIM:
        raise ValueError(f"scene features must have {SCENE_DIM} values, got {len(features)}")
    values = SceneFeatureValues(*features)
    agent_target_m, agent_receptacle_m = values.agent_target_m, values.agent_receptacle_m
    target_receptacle_m, next_bearing = values.target_receptacle_m, values.bearing_deg
    if command == "H":
        return (
            *pre_actions(agent_target_m, next_bearing),
            PICK_UP,
            *carry_actions(target_receptacle_m),
            PUT,
        )
    actions: list[str] = []
    for position, segment in enumerate(command_segments(command)):
        if segment in ("G1", "G2"):
            actions.append(GO_TO)
        elif segment == "P":
            if position == 0:
                actions.extend(pre_actions(agent_target_m, next_bearing))
            actions.append(PICK_UP)
        else:  # U
            if position == 0:
                actions.extend(pre_actions(agent_receptacle_m, next_bearing))
            actions.append(PUT)
    return tuple(actions)


def possible_intents(features: Sequence[float], position_error_m: float = 0.0,
                     heading_error_deg: float = 0.0) -> frozenset[str]:
    """The intents the label rule (``command_actions``) gives in the scene ``features``
    describe, over every command: those given holding the target if the target is at the
    agent (``agent_target_m`` 0, where ``scene_features`` puts a held target), else those given
    without it. Any other intent asks for what this scene does not need (a RotateAgent towards
    an object already in the field of action) or cannot take (a GoToLocation before picking up
    an object within reach): the decoder of a model with ``feasible_intents`` chooses among
    these (docs/models.md, "Feasible intents").

    With a perception error, those of every scene whose distances are within
    ``position_error_m`` of these and whose bearing is within ``heading_error_deg`` (the held
    state as it is). The answer depends on the features only through ``feasible_key`` of
    ``perceived_corners``."""
    return frozenset().union(*(
        _exact_possible_intents(corner)
        for corner in perceived_corners(features, position_error_m, heading_error_deg)))


def _exact_possible_intents(features: Sequence[float]) -> frozenset[str]:
    holding = SceneFeatureValues(*features).agent_target_m == 0.0
    return frozenset(intent_name(command_actions(command, features)) for command in COMMANDS
                     if command_holding(command) == holding)


def perceived_corners(features: Sequence[float], position_error_m: float = 0.0,
                      heading_error_deg: float = 0.0) -> list[tuple[float, ...]]:
    """The corners of the box of scenes within the errors of ``features``: each distance
    plus or minus ``position_error_m`` (never below 0, a target not held never at 0), the
    bearing plus or minus ``heading_error_deg`` (within [0, 180]). Every condition the label
    rule reads is a threshold on one feature, so every combination of conditions in the box
    holds at one of its corners."""
    values = SceneFeatureValues(*features)
    held = values.agent_target_m == 0.0

    def spread(value: float, error: float, low: float, high: float) -> tuple[float, ...]:
        if error <= 0.0:
            return (value,)
        return (max(low, value - error), min(high, value + error))

    smallest = 1e-6  # a target not held stays apart from the agent
    targets = (0.0,) if held else spread(values.agent_target_m, position_error_m, smallest,
                                         math.inf)
    return [(target, receptacle, between, bearing)
            for target in targets
            for receptacle in spread(values.agent_receptacle_m, position_error_m, 0.0, math.inf)
            for between in spread(values.target_receptacle_m, position_error_m, 0.0, math.inf)
            for bearing in spread(values.bearing_deg, heading_error_deg, 0.0, 180.0)]


@functools.cache
def hands_intents(holding: bool) -> frozenset[str]:
    """The intents the label rule gives in some scene to some command given with the target
    held (``holding``) or not: with it held, GoToLocation and the puts without a pick-up;
    without, GoToLocation and everything with a pick-up."""
    near, far = 0.3, 2.0
    scenes = [(0.0 if holding else target, receptacle, between, bearing)
              for target in (near, far) for receptacle in (near, far)
              for between in (near, far) for bearing in (30.0, 120.0)]
    return frozenset().union(*(possible_intents(scene) for scene in scenes))


def feasible_key(features: Sequence[float]) -> tuple[bool, str, str, str]:
    """What ``possible_intents`` reads of ``features``: whether the target is held, the reach
    conditions of the target and of the receptacle at the bearing, and the receptacle
    condition (3 x 3 x 2 x 2 cases)."""
    values = SceneFeatureValues(*features)
    return (values.agent_target_m == 0.0,
            reach_condition(values.agent_target_m, values.bearing_deg),
            reach_condition(values.agent_receptacle_m, values.bearing_deg),
            receptacle_condition(values.target_receptacle_m))


def _check_command(command: str) -> None:
    if command not in COMMANDS:
        raise ValueError(f"unknown command {command!r}: expected one of {', '.join(COMMANDS)}")
