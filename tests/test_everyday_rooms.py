"""The everyday commands in real rooms (mmintent.evaluation.everyday_rooms): the written set, its
placement in rooms and its scoring, end to end with the bundled model."""

from __future__ import annotations

import pytest

from mmintent.core.errors import DataError
from mmintent.data.object_names import default_names
from mmintent.data.rooms import RealRoom, RoomObject, write_rooms
from mmintent.evaluation.everyday_rooms import (
    FIGURES, RoomCommand, evaluate_everyday_rooms, placed_scene, read_commands, score,
    split_rooms,
)
from mmintent.models.classifier import IntentClassifier
from mmintent.serving.scene import parse_scene

HEADER = "holding\ttarget\treceptacle\torigin\ttext\n"


def obj(object_id, object_type, x, z, y=0.5):
    return RoomObject(object_id, object_type, x, y, z, object_id, True)


BEDROOM = RealRoom("trial_bedroom", "FloorPlan301", (
    obj("Pen_1", "Pen", 0.5, 0.5), obj("Pen_2", "Pen", 3.5, 2.5), obj("Desk_1", "Desk", 3.0, 0.0),
    obj("Bed_1", "Bed", 1.0, 3.0), obj("Drawer_1", "Drawer", 3.2, 0.1, 0.2)), None, None, None)
KITCHEN = RealRoom("trial_kitchen", "FloorPlan1", (
    obj("Mug_1", "Mug", 0.0, 0.0), obj("SinkBasin_1", "SinkBasin", 2.0, 0.0)), None, None, None)


def test_the_packaged_commands_name_types_the_names_table_knows():
    commands = read_commands()
    assert len(commands) >= 100
    known = set(default_names().types) | {"Person"}
    for command in commands:
        assert {command.target, command.receptacle or "Person", command.origin or "Person"} \
            <= known, command.text
        assert command.text == command.text.lower(), command.text
    assert sum(c.receptacle == "Person" for c in commands) >= 20
    assert sum(c.holding is not None for c in commands) >= 10


@pytest.mark.parametrize("content, words", [
    ("target\ttext\n", "line 1: expected the header"),
    (HEADER + "-\tPen\tDesk\t-\n", "line 2: expected 5 non-empty"),
    (HEADER + "Book\tPen\tDesk\t-\tput it on the desk\n", "the target is the held object"),
    (HEADER + "-\tPen\tDesk\t-\tput the pen on the desk\n-\tPen\t-\t-\tput the pen on the desk\n",
     "line 3: 'put the pen on the desk' is listed twice"),
    ("# only a comment\n" + HEADER, "no commands"),
])
def test_a_malformed_commands_file_names_the_line(tmp_path, content, words):
    path = tmp_path / "commands.tsv"
    path.write_text(content)
    with pytest.raises(DataError, match=words) as caught:
        read_commands(path)
    assert str(path) in str(caught.value)


def test_a_placed_scene_is_seeded_holds_the_person_and_the_held_object():
    command = RoomCommand("Pen", "Pen", "Drawer", None, "put it in the drawer")
    first = placed_scene(command, BEDROOM, seed=0)
    assert first == placed_scene(command, BEDROOM, seed=0)
    assert first != placed_scene(command, BEDROOM, seed=1)
    scene = parse_scene(first)
    assert scene.held.type == "Pen" and scene.held.position == scene.agent.position
    assert [o.type for o in scene.objects].count("Person") == 1


def test_scores_follow_the_grounding_and_the_plan():
    command = RoomCommand(None, "Pen", "Person", None, "bring me the pen")
    grounding = {"target": {"id": "Pen_1", "type": "Pen"},
                 "receptacle": {"id": "Person_1", "type": "Person"}, "origin": None}
    answer = {"decision": "act", "grounding": grounding,
              "actions": [{"text": "PickUpObject(Pen_1)"},
                          {"text": "PutObject(Pen_1, Person_1)"}]}
    assert score(command, answer) == {"target": True, "receptacle": True, "origin": None,
                                      "act": True, "plan": True}
    asked = {**answer, "decision": "ask", "actions": []}
    assert score(command, asked)["plan"] is False and score(command, asked)["target"] is True
    picked_only = {**answer, "actions": [{"text": "PickUpObject(Pen_1)"}]}
    assert score(command, picked_only)["plan"] is False
    # arriving at the person with the pen in hand hands it over; arriving without it does not
    carried = {**answer, "actions": [{"text": "PickUpObject(Pen_1)"},
                                     {"text": "GoToLocation(Person_1)"}]}
    assert score(command, carried)["plan"] is True
    assert score(command, {**answer, "actions": [{"text": "GoToLocation(Person_1)"}]})[
        "plan"] is False
    none = RoomCommand(None, "Pen", None, "Desk", "pick up the pen from the desk")
    assert score(none, answer)["receptacle"] is False and score(none, answer)["origin"] is False


def test_end_to_end_in_written_rooms(tmp_path):
    path = tmp_path / "rooms.parquet"
    write_rooms(path, {r.trial_id: r for r in (BEDROOM, KITCHEN)},
                {"trial_bedroom": "test", "trial_kitchen": "train"})
    assert [r.trial_id for r in split_rooms(path)] == ["trial_bedroom"]
    commands = [RoomCommand(None, "Pen", "Person", "Desk", "bring me the pen from the desk"),
                RoomCommand(None, "Pen", "Drawer", None, "put the pen in the drawer"),
                RoomCommand(None, "Mug", "SinkBasin", None, "put the mug in the sink")]
    classifier = IntentClassifier.load()
    report = evaluate_everyday_rooms(classifier, path, commands, seed=0)
    assert report == evaluate_everyday_rooms(classifier, path, commands, seed=0)
    # the kitchen is a train room: the mug command has no test room to go to
    assert report["unplaced"] == ["put the mug in the sink"]
    assert report["placed_commands"] == 2 and report["all"]["answers"] == 2
    assert report["to_the_person"]["answers"] == 1
    for figure in FIGURES:
        value = report["all"][figure]
        assert value is None or 0.0 <= value <= 1.0
    # the pen lies on the desk, and "me" is the person the room holds
    assert report["to_the_person"]["target"] == report["to_the_person"]["receptacle"] == 1.0
    assert report["to_the_person"]["origin"] == 1.0
