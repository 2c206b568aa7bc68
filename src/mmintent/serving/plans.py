"""From an intent and the scene to the concrete plan a robot executes.

An intent names the actions (``RotateAgent+PickUpObject``); a plan gives each its arguments:

| action | arguments | text |
|---|---|---|
| RotateAgent | ``toward`` (object type), ``degrees`` (int) | ``RotateAgent(toward=Book, degrees=95)`` |
| GoToLocation | ``destination`` (object type) | ``GoToLocation(Shelf)`` |
| PickUpObject | ``object`` (target type) | ``PickUpObject(Book)`` |
| PutObject | ``object``, ``receptacle`` (types) | ``PutObject(Book, Shelf)`` |

Conventions:
- ``degrees`` is ``geometry.signed_turn_deg`` rounded to a whole degree, in (-180, 180]:
  positive turns clockwise seen from above (towards a larger ALFRED rotation, i.e. to the
  right), negative counter-clockwise (to the left); turning by it makes the agent face the
  object.
- The object of a RotateAgent or GoToLocation is the object of the manipulation that follows
  it: the target before PickUpObject, the receptacle before PutObject. A GoToLocation that
  ends the plan goes to the next object of the agent's state at that point: the receptacle
  when it holds the target (as after PickUpObject), else the target. So in
  ``GoToLocation+PickUpObject+GoToLocation+PutObject`` the first goes to the target, the
  second to the receptacle.
- The agent's state starts from the scene's ``holding``; PickUpObject makes it hold the
  target, PutObject empties its hands. A step the state makes odd (PickUpObject while already
  holding, PutObject with empty hands) stays in the plan, which follows the predicted intent,
  and gets a note.
- With only the 4 features there are no types and no positions: the arguments are the roles
  ``target`` and ``receptacle``, RotateAgent's ``degrees`` is ``None`` (unknown: the turn's
  sign needs positions) and ``bearing_deg`` gives its size when the features' bearing is to
  the same object; the agent is taken to hold the target when d(agent, target) is 0, as
  ``geometry.scene_features`` makes it for a held target. ``Plan.grounded`` is False then.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from mmintent.core.errors import ModelError
from mmintent.core.geometry import signed_turn_deg
from mmintent.core.intents import GO_TO, PICK_UP, PUT, ROTATE, intent_actions
from mmintent.core.scene_features import SceneFeatureValues
from mmintent.serving.grounding import PLACE_ROLE
from mmintent.serving.scene import Scene

TARGET_ROLE = "target"  # the generic argument for the target when only features are known
RECEPTACLE_ROLE = "receptacle"  # ... and for the receptacle


@dataclass(frozen=True)
class PlanAction:
    """One step of a plan: an action name and its arguments."""

    action: str  # one of intents.ACTIONS
    args: dict[str, Any]  # see the module docstring for each action's arguments

    def text(self) -> str:
        """The step as text, e.g. ``RotateAgent(toward=Book, degrees=95)``."""
        if self.action == ROTATE:
            degrees = self.args["degrees"]
            shown = "unknown" if degrees is None else str(degrees)
            extra = ""
            if degrees is None and self.args.get("bearing_deg") is not None:
                extra = f", bearing_deg={self.args['bearing_deg']}"
            return f"{ROTATE}(toward={self.args['toward']}, degrees={shown}{extra})"
        if self.action == GO_TO:
            return f"{GO_TO}({self.args['destination']})"
        if self.action == PICK_UP:
            return f"{PICK_UP}({self.args['object']})"
        return f"{PUT}({self.args['object']}, {self.args['receptacle']})"

    def to_dict(self) -> dict[str, Any]:
        return {"action": self.action, "args": dict(self.args), "text": self.text()}


@dataclass(frozen=True)
class Plan:
    """The concrete steps of an intent in a scene."""

    intent: str  # the intent the plan executes, e.g. "RotateAgent+PickUpObject"
    actions: tuple[PlanAction, ...]  # the steps, in order
    grounded: bool  # True when built from a scene (types, positions), False from features
    notes: tuple[str, ...] = field(default=())  # what the plan could not know or found odd

    def text(self) -> str:
        """All steps, e.g. ``GoToLocation(Book), PickUpObject(Book)``."""
        return ", ".join(step.text() for step in self.actions)


@dataclass
class _State:
    holding: bool


def _intent_steps(intent: str) -> tuple[str, ...]:
    try:
        return intent_actions(intent)
    except ValueError as error:
        raise ModelError(f"the model predicted {error}") from None


def object_role(steps: Sequence[str], index: int, holding: bool) -> str:
    """Which object the RotateAgent or GoToLocation at ``index`` is for."""
    for later in steps[index + 1:]:
        if later == PICK_UP:
            return TARGET_ROLE
        if later == PUT:
            return RECEPTACLE_ROLE
    return RECEPTACLE_ROLE if holding else TARGET_ROLE


def _walk(
    intent: str, holding: bool, target: str, receptacle: str,
    rotate_args: Callable[[str], dict[str, Any]], places: dict[str, str] | None = None,
) -> tuple[list[PlanAction], list[str]]:
    """The steps of ``intent`` from the given holding state; ``rotate_args(role)`` gives a
    RotateAgent's arguments besides ``toward``; ``places`` (role -> name), where a RotateAgent
    or GoToLocation for a role goes when that is not the object itself."""
    steps = _intent_steps(intent)
    names = {TARGET_ROLE: target, RECEPTACLE_ROLE: receptacle, **(places or {})}
    state = _State(holding=holding)
    actions: list[PlanAction] = []
    notes: list[str] = []
    for index, step in enumerate(steps):
        if step == ROTATE:
            role = object_role(steps, index, state.holding)
            actions.append(PlanAction(ROTATE, {"toward": names[role], **rotate_args(role)}))
        elif step == GO_TO:
            role = object_role(steps, index, state.holding)
            actions.append(PlanAction(GO_TO, {"destination": names[role]}))
        elif step == PICK_UP:
            if state.holding:
                notes.append(f"{PICK_UP}({target}) comes while the agent already holds the "
                             f"{target}")
            actions.append(PlanAction(PICK_UP, {"object": target}))
            state.holding = True
        else:
            if not state.holding:
                notes.append(f"{PUT}({target}, {receptacle}) comes while the agent does not "
                             f"hold the {target}")
            actions.append(PlanAction(PUT, {"object": target, "receptacle": receptacle}))
            state.holding = False
    return actions, notes


def _whole_degrees(turn_deg: float) -> int:
    """A signed turn rounded to a whole degree, kept in (-180, 180]."""
    degrees = int(round(turn_deg))
    return 180 if degrees == -180 else degrees


def plan_for_scene(intent: str, scene: Scene) -> Plan:
    """The plan of ``intent`` in ``scene``: object types as arguments and RotateAgent's
    signed degrees from the positions."""
    agent = scene.agent.position
    # a held target is at the agent's position, as geometry.scene_features has it
    target_at = agent if scene.holding else scene.target.position
    positions = {TARGET_ROLE: target_at, RECEPTACLE_ROLE: scene.receptacle.position}

    def rotate_args(role: str) -> dict[str, Any]:
        turn = signed_turn_deg(agent, scene.agent.heading_deg, positions[role])
        return {"degrees": _whole_degrees(turn)}

    actions, notes = _walk(
        intent, scene.holding, scene.target.type, scene.receptacle.type, rotate_args
    )
    return Plan(intent=intent, actions=tuple(actions), grounded=True, notes=tuple(notes))


def plan_for_room(intent: str, scene: Scene, grounding: Any) -> tuple[Plan, list[str]]:
    """The plan of ``intent`` in the room ``scene`` on its own object ids (the grounding's
    target and receptacle), and what the plan needs that the grounding could not give: the
    object of a step whose object the words do not name (the plan then names its role, as
    with features only, and the answer asks)."""
    agent = scene.agent.position
    holding = scene.held is not None
    objects = {TARGET_ROLE: grounding.target, RECEPTACLE_ROLE: grounding.receptacle}
    # Where a RotateAgent or GoToLocation goes for an object the words do not name: the place
    # they name instead ("go to the sink": where the target is; "face the toilet" while
    # holding: where it goes). Picking up or putting an unnamed object still asks.
    place = grounding.place
    stand_ins = {TARGET_ROLE: grounding.origin or grounding.receptacle or place,
                 RECEPTACLE_ROLE: grounding.origin or place}
    places = {role: stand_ins[role] for role, obj in objects.items()
              if obj is None and stand_ins[role] is not None
              and not (role == TARGET_ROLE and holding)}
    positions = {role: (agent if role == TARGET_ROLE and holding else obj.position)
                 for role, obj in {**objects, **places}.items() if obj is not None}

    def rotate_args(role: str) -> dict[str, Any]:
        if role not in positions:
            return {"degrees": None}
        return {"degrees": _whole_degrees(signed_turn_deg(agent, scene.agent.heading_deg,
                                                          positions[role]))}

    names = {role: (obj.id if obj is not None else role) for role, obj in objects.items()}
    actions, notes = _walk(intent, holding, names[TARGET_ROLE], names[RECEPTACLE_ROLE],
                           rotate_args, {role: place.id for role, place in places.items()})
    for role, place in places.items():
        if any(place.id in step.args.values() for step in actions):
            notes.append(f"the command names no {role}: the robot goes to {place.id}, the "
                         "place the words name")
    missing = []
    for step in actions:
        for value in step.args.values():
            if value in (TARGET_ROLE, RECEPTACLE_ROLE) and objects[value] is None:
                missing.append(value)
    return Plan(intent=intent, actions=tuple(actions), grounded=not missing,
                notes=tuple(notes)), sorted(set(missing))


def features_holding(features: Sequence[float]) -> bool:
    """Whether 4 scene features describe an agent holding the target: then d(agent, target)
    is exactly 0 (``geometry.scene_features`` puts a held target at the agent)."""
    return SceneFeatureValues(*features).agent_target_m == 0.0


def plan_for_features(intent: str, features: Sequence[float]) -> Plan:
    """The plan of ``intent`` when only the 4 scene features are known: generic arguments,
    and RotateAgent's degrees unknown (its size is the bearing when it is to that object)."""
    values = SceneFeatureValues(*features)
    holding = features_holding(values)
    bearing_role = RECEPTACLE_ROLE if holding else TARGET_ROLE

    def rotate_args(role: str) -> dict[str, Any]:
        bearing = int(round(values.bearing_deg)) if role == bearing_role else None
        return {"degrees": None, "bearing_deg": bearing}

    actions, notes = _walk(intent, holding, TARGET_ROLE, RECEPTACLE_ROLE, rotate_args)
    notes.insert(0, (
        "built from scene features only: object types and positions are unknown, so the "
        f"arguments are the roles '{TARGET_ROLE}' and '{RECEPTACLE_ROLE}'"
        + (", and the sign of RotateAgent's turn is unknown (degrees=None; bearing_deg is "
           "its size)" if ROTATE in _intent_steps(intent) else "")
        + f"; the agent is taken {'to hold' if holding else 'not to hold'} the target"
        + " (d(agent, target) " + ("= 0)" if holding else "> 0)")
    ))
    return Plan(intent=intent, actions=tuple(actions), grounded=False, notes=tuple(notes))


def build_plan(
    intent: str, scene: Scene | None = None, features: Sequence[float] | None = None
) -> Plan:
    """The plan of ``intent`` from a scene when there is one, else from the features."""
    if scene is not None:
        return plan_for_scene(intent, scene)
    if features is None:
        raise ValueError("build_plan needs a scene or the 4 scene features")
    return plan_for_features(intent, features)


def room_decision(intent: str, scene: Scene, grounding: Any) -> tuple[Plan, str, str]:
    """The plan of ``intent`` in the room, whether to act on it and, if not, why: ``ask``
    where a step acts on an object the grounding could not choose for sure (two equally near,
    none of the named type: its reason for that role) or on one the words do not name. Doubt
    about an object the plan never touches ("the sofa" of "pick up the keys by the sofa", a
    place named on the way) is no reason to ask."""
    plan, missing = plan_for_room(intent, scene, grounding)
    named = {role: obj for role, obj in ((TARGET_ROLE, grounding.target),
                                         (RECEPTACLE_ROLE, grounding.receptacle))
             if obj is not None}
    place = grounding.place
    if place is not None:
        named[PLACE_ROLE] = place
    used = {role for role, obj in named.items()
            if any(obj.id in step.args.values() for step in plan.actions)} | set(missing)
    reasons = [grounding.reasons[role] for role in (TARGET_ROLE, RECEPTACLE_ROLE, PLACE_ROLE)
               if role in used and role in grounding.reasons]
    reasons += [f"the command names no {role}: which object?" for role in missing
                if role not in grounding.reasons]
    return plan, ("ask" if reasons else "act"), "; ".join(reasons)
