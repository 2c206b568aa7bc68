"""Everyday commands in real rooms: how the entities and the grounding hold for what people
say ("bring me my keys", "take the apple out of the fridge and put it on the counter"), not for
ALFRED's typed instructions alone.

The commands (``data/resources/everyday_rooms.tsv``) were written for this project, each with
the types it means: the target, where it goes (a type; ``Person``, the one who speaks; or
none), where it lies where the words say, and what the robot holds. Each is placed in up to
``ROOMS_PER_COMMAND`` real rooms of the test split (``rooms.parquet``, one room per floor plan,
drawn by a seed) that hold every type it names:

- the agent at a seeded random point of the room (within the extent of its objects), facing a
  random way; holding, where the command says, one of the room's objects of the held type,
  moved to the agent;
- the person who speaks, a ``Person`` object, at another random point, in every room (a
  command that does not send the target to them must not do so either).

Each answer comes from ``mmintent.serving.predict.interpret``, the path of the service and
``predict --scene``, and is scored by what it grounds:

- ``target``: the grounded target's type is the command's;
- ``receptacle``: the grounded receptacle's type is the command's, or the command names none
  and none is grounded;
- ``origin`` (commands that name one): the grounded origin's type;
- ``act``: the answer acts (rather than asks or refuses);
- ``plan``: it acts, and its last step puts the target on the receptacle
  (``PutObject(target, receptacle)``) where the command names one, else picks the target up;
  for the person, arriving with the target in hand (``GoToLocation(Person_1)`` after picking
  it up, or while holding it) hands it over too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from mmintent.core.errors import DataError
from mmintent.data.everyday import read_tsv
from mmintent.data.perturbations import content_rng
from mmintent.data.rooms import RealRoom, read_rooms
from mmintent.serving.grounding import PERSON_TYPE

COMMANDS_FILE = "everyday_rooms.tsv"
ROOMS_PER_COMMAND = 4
_HEADER = ("holding", "target", "receptacle", "origin", "text")
_NONE = "-"
FIGURES = ("target", "receptacle", "origin", "act", "plan")
_STREAM = "everyday-rooms"  # tells these draws apart from other uses of the seed


@dataclass(frozen=True)
class RoomCommand:
    """One written command and the types it means (None: none)."""

    holding: str | None
    target: str
    receptacle: str | None
    origin: str | None
    text: str

    @property
    def room_types(self) -> set[str]:
        """The types a room must hold for the command."""
        return {t for t in (self.holding, self.target, self.receptacle, self.origin)
                if t is not None and t != PERSON_TYPE}


def read_commands(path: Path | None = None) -> list[RoomCommand]:
    """The commands of ``path`` (default: the packaged set); DataError naming the line at
    fault for a malformed file."""
    name, rows = read_tsv(path, COMMANDS_FILE, _HEADER)
    commands, seen = [], set()
    for number, fields in rows:
        holding, target, receptacle, origin, text = (None if f == _NONE else f for f in fields)
        if target is None or text is None:
            raise DataError(f"{name}: line {number}: a command needs a target type and a text")
        if holding is not None and holding != target:
            raise DataError(f"{name}: line {number}: while holding a {holding}, the target is "
                            f"the held object, not a {target}")
        if text in seen:
            raise DataError(f"{name}: line {number}: {text!r} is listed twice")
        seen.add(text)
        commands.append(RoomCommand(holding, target, receptacle, origin, text))
    if not commands:
        raise DataError(f"{name}: no commands")
    return commands


def split_rooms(rooms_path: Path, split: str = "test") -> list[RealRoom]:
    """One room per floor plan of ``split`` in ``rooms_path``, the first trajectory's
    (by trial id)."""
    try:
        splits = pq.read_table(rooms_path, columns=["trial_id", "split"]).to_pydict()
    except Exception as error:  # pyarrow raises several types for damaged files
        raise DataError(f"{rooms_path}: cannot read its trial_id and split ({error})") from None
    rooms = read_rooms(rooms_path)
    chosen: dict[str, RealRoom] = {}
    for trial_id, room_split in sorted(zip(splits["trial_id"], splits["split"], strict=True)):
        room = rooms[trial_id]
        if room_split == split and room.floor_plan not in chosen:
            chosen[room.floor_plan] = room
    if not chosen:
        raise DataError(f"{rooms_path}: no room of the {split} split")
    return [chosen[k] for k in sorted(chosen)]


def placed_scene(command: RoomCommand, room: RealRoom, seed: int) -> dict[str, Any]:
    """``room`` as a scene for ``command`` (the module's placement), in the room form."""
    rng = content_rng(_STREAM, seed, command.text, room.trial_id)
    xs = [o.x for o in room.objects]
    zs = [o.z for o in room.objects]

    def point() -> tuple[float, float]:
        return (round(float(rng.uniform(min(xs), max(xs))), 3),
                round(float(rng.uniform(min(zs), max(zs))), 3))

    agent = point()
    heading = round(float(rng.uniform(0.0, 360.0)), 1)
    person = point()
    held = None
    if command.holding is not None:
        options = sorted(o.id for o in room.of_type(command.holding))
        held = options[int(rng.integers(len(options)))]
    objects = []
    for o in room.objects:
        x, z = agent if o.id == held else (o.x, o.z)
        objects.append({"id": o.id, "type": o.type, "x": x, "z": z, "y": o.y})
    objects.append({"id": "Person_1", "type": PERSON_TYPE, "x": person[0], "z": person[1]})
    return {"agent": {"x": agent[0], "z": agent[1], "heading_deg": heading},
            "holding": held, "objects": objects}


def score(command: RoomCommand, answer: dict[str, Any]) -> dict[str, bool | None]:
    """The figures of one answer (``Interpretation.to_dict``); None where one does not
    apply."""
    grounding = answer["grounding"] or {}

    def type_of(role: str) -> str | None:
        found = grounding.get(role)
        return found["type"] if found else None

    acts = answer["decision"] == "act"
    target = grounding.get("target")
    receptacle = grounding.get("receptacle")
    steps = [a["text"] for a in answer["actions"]]
    if command.receptacle is not None:
        last = {f"PutObject({target['id']}, {receptacle['id']})"} if target and receptacle \
            else set()
        if receptacle and receptacle["type"] == PERSON_TYPE and target and (
                command.holding is not None or f"PickUpObject({target['id']})" in steps):
            # the person takes it from the robot's hands: arriving with it hands it over, as
            # the lexicon's "bring it over there" is a carry (G2) without a put
            last.add(f"GoToLocation({receptacle['id']})")
    else:
        last = {f"PickUpObject({target['id']})"} if target else set()
    figures = {
        "target": type_of("target") == command.target,
        "receptacle": type_of("receptacle") == command.receptacle,
        "origin": None if command.origin is None else type_of("origin") == command.origin,
        "act": acts,
    }
    figures["plan"] = (acts and bool(steps) and steps[-1] in last and figures["target"]
                       and figures["receptacle"])
    return figures


def evaluate_everyday_rooms(classifier: Any, rooms_path: Path,
                            commands: list[RoomCommand] | None = None, seed: int = 0,
                            rooms_per_command: int = ROOMS_PER_COMMAND) -> dict[str, Any]:
    """Every command in its rooms through ``interpret``: the share right of each of
    ``FIGURES`` over the placed answers, per figure and for commands that send the target to
    the person, the commands no test room could hold, and every answer that missed."""
    from mmintent.serving.predict import interpret
    from mmintent.serving.scene import parse_scene

    commands = read_commands() if commands is None else commands
    rooms = split_rooms(Path(rooms_path))
    results, unplaced = [], []
    for command in commands:
        fitting = [r for r in rooms if command.room_types <= {o.type for o in r.objects}]
        if not fitting:
            unplaced.append(command.text)
            continue
        order = content_rng(_STREAM, seed, command.text).permutation(len(fitting))
        for index in order[:rooms_per_command]:
            room = fitting[int(index)]
            scene = parse_scene(placed_scene(command, room, seed), source=room.trial_id)
            answer = interpret(classifier, command.text, scene).to_dict()
            results.append((command, room.trial_id, answer, score(command, answer)))

    def shares(chosen: list) -> dict[str, Any]:
        out: dict[str, Any] = {"answers": len(chosen)}
        for figure in FIGURES:
            marks = [s[figure] for *_, s in chosen if s[figure] is not None]
            out[figure] = round(sum(marks) / len(marks), 4) if marks else None
        return out

    misses = [{"text": c.text, "room": trial, "decision": a["decision"], "reason": a["reason"],
               "entities": [(e["entity"], e["value"], e["object_type"]) for e in a["entities"]],
               "grounding": {k: (a["grounding"] or {}).get(k) for k in
                             ("target", "receptacle", "origin")},
               "actions": [x["text"] for x in a["actions"]],
               "wrong": [f for f in FIGURES if s[f] is False]}
              for c, trial, a, s in results if not all(v in (True, None) for v in s.values())]
    return {
        "commands": len(commands),
        "placed_commands": len(commands) - len(unplaced),
        "rooms_per_command": rooms_per_command,
        "seed": seed,
        "all": shares(results),
        "to_the_person": shares([r for r in results if r[0].receptacle == PERSON_TYPE]),
        "holding": shares([r for r in results if r[0].holding is not None]),
        "unplaced": unplaced,
        "misses": misses,
    }
