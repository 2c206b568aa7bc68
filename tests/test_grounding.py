"""Grounding: entities from the words and the objects they mean in a room."""

from __future__ import annotations

import pytest

from mmintent.serving.grounding import find_entities, ground, grounded_features
from mmintent.serving.scene import parse_scene

AGENT = {"x": 0.0, "z": 0.0, "heading_deg": 0.0}  # at the origin, facing +z


def room(*objects, holding=None, agent=AGENT):
    return parse_scene({"agent": agent, "holding": holding, "objects": [
        {"id": i, "type": t, "x": x, "z": z, **({"y": y} if y is not None else {})}
        for i, t, x, z, y in objects]})


KITCHEN = room(
    ("Mug_1", "Mug", 0.5, 1.0, 0.9), ("Mug_2", "Mug", 2.5, 2.0, 0.9),
    ("SinkBasin_1", "SinkBasin", 2.6, 2.2, 0.8), ("CounterTop_1", "CounterTop", 0.6, 1.0, 0.9),
    ("Drawer_1", "Drawer", -1.0, 1.0, 0.8), ("Drawer_2", "Drawer", -1.0, 1.02, 0.3),
    ("Cabinet_1", "Cabinet", 1.0, -1.0, 0.5), ("Cabinet_2", "Cabinet", -1.0, -1.0, 0.5),
)


def roles(text, scene):
    return [(e.entity, e.value, e.object_type) for e in find_entities(text, scene)]


def test_entities_take_roles_from_the_words_before_them():
    assert roles("put the mug from the sink in the drawer", KITCHEN) == [
        ("target", "mug", "Mug"), ("origin", "sink", "SinkBasin"),
        ("receptacle", "drawer", "Drawer")]
    # no placing word: "on the counter" says where the mug is
    assert roles("pick up the mug on the counter", KITCHEN) == [
        ("target", "mug", "Mug"), ("origin", "counter", "CounterTop")]
    entity = find_entities("grab the cup", KITCHEN)[0]
    assert entity.object_type == "Mug"  # 'cup' names Cup and Mug; the room holds mugs
    assert entity.to_dict()["extractor"] == "NamesTable"
    assert set(entity.to_dict()) == {"entity", "start", "end", "value", "object_type",
                                     "confidence_entity", "extractor"}


def test_a_towel_is_the_hand_towel_where_there_is_one_and_the_cloth_where_not():
    """'towel' names the cloth only loosely (the names table's ``loosely``): the nearer cloth
    is not taken when the room holds a hand towel."""
    bathroom = room(("Cloth_1", "Cloth", 0.3, 0.5, 0.5),
                    ("HandTowel_1", "HandTowel", 2.0, 1.0, 1.2))
    grounding = ground("take the towel", bathroom)
    assert grounding.target.id == "HandTowel_1"
    assert find_entities("take the towel", bathroom)[0].object_type == "HandTowel"
    only_cloth = room(("Cloth_1", "Cloth", 0.3, 0.5, 0.5), ("Mug_1", "Mug", 1.0, 1.0, 0.9))
    assert ground("take the towel", only_cloth).target.id == "Cloth_1"
    assert ground("take the rag", bathroom).target.id == "Cloth_1"


def test_a_place_after_the_target_with_no_cue_word_is_where_it_lies():
    assert roles("pick up the mug from the left side of the sink", KITCHEN) == [
        ("target", "mug", "Mug"), ("origin", "sink", "SinkBasin")]
    # after a word of moving on, the place is where the mug goes
    assert roles("pick up the mug and walk over toward the sink", KITCHEN)[-1] == (
        "receptacle", "sink", "SinkBasin")


def test_one_object_of_the_type():
    grounding = ground("open the sink", KITCHEN)
    assert grounding.target.id == "SinkBasin_1" and grounding.decision == "act"


def test_nearest_of_several_is_the_baseline():
    grounding = ground("pick up the mug", KITCHEN)
    assert grounding.target.id == "Mug_1"
    assert grounding.rules["target"] == "the nearest of 2 Mug"


def test_the_origin_tells_them_apart():
    grounding = ground("pick up the mug by the sink", KITCHEN)
    assert grounding.target.id == "Mug_2" and grounding.origin.id == "SinkBasin_1"
    assert ground("pick up the mug by the sink", KITCHEN, cues=False).target.id == "Mug_1"


def test_top_and_bottom_drawer():
    assert ground("put the mug in the top drawer", KITCHEN).receptacle.id == "Drawer_1"
    assert ground("put the mug in the bottom drawer", KITCHEN).receptacle.id == "Drawer_2"
    # without a cue the two drawers are equally near: ask, with both as candidates
    grounding = ground("put the mug in the drawer", KITCHEN)
    assert grounding.decision == "ask"
    assert grounding.candidates["receptacle"] == ["Drawer_1", "Drawer_2"]
    assert "Drawer objects are equally near" in grounding.reason


def test_left_and_right_as_the_agent_sees_them():
    assert ground("put the mug in the cabinet on the left", KITCHEN).receptacle.id == "Cabinet_2"
    assert ground("put the mug in the right cabinet", KITCHEN).receptacle.id == "Cabinet_1"


def test_the_target_takes_no_word_cues():
    # said along a route, "on the right" is seen from a pose the robot has not reached
    grounding = ground("turn left and pick up the mug on the right", KITCHEN)
    assert grounding.target.id == "Mug_1" and grounding.rules["target"] == "the nearest of 2 Mug"


def test_held_object_is_it():
    holding = room(("Pen_1", "Pen", 0.0, 0.0, None), ("Pen_2", "Pen", 0.3, 0.3, None),
                   ("Desk_1", "Desk", 2.0, 2.0, None), holding="Pen_2")
    grounding = ground("put it on the desk", holding)
    assert grounding.target.id == "Pen_2" and grounding.receptacle.id == "Desk_1"
    assert grounding.rules["target"] == "the held object"
    assert ground("walk to the desk", holding).target.id == "Pen_2"
    assert ground("put the pen on the desk", holding).target.id == "Pen_2"


def test_no_object_of_the_named_type_asks():
    grounding = ground("pick up the book", KITCHEN)
    assert grounding.target is None and grounding.decision == "ask"
    assert grounding.reason == "no Book in the scene"
    assert grounding.candidates == {"target": []}
    # a name of several types names them all, a sliced type beside its whole one left out
    shelf = ground("put the mug on the shelf", KITCHEN)
    assert shelf.decision == "ask" and shelf.reason == "no Cart or Shelf in the scene"
    assert ground("pick up the apple", KITCHEN).reason == "no Apple in the scene"


def test_features_of_a_grounded_room():
    grounding = ground("pick up the mug", KITCHEN)
    values, notes = grounded_features(KITCHEN, grounding)
    assert values.agent_target_m == pytest.approx((0.5 ** 2 + 1.0) ** 0.5)
    assert values.target_receptacle_m == 0.0  # the unnamed receptacle stands at the target
    assert notes == ["no receptacle named: its features are taken at the target"]
    both = ground("put the mug in the top drawer", KITCHEN)
    values, notes = grounded_features(KITCHEN, both)
    assert values.target_receptacle_m == pytest.approx(1.5) and notes == []
