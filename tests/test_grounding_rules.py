"""Grounding's rules for the model's mentions: the receptacle among several mentions, a name
of several types spoken of again, the rules' mentions where the head names none, and asking
only about the objects the plan acts on."""

from __future__ import annotations

from mmintent.models.bilou import TaggedEntity
from mmintent.serving.grounding import Entity, ground, typed_entities
from mmintent.serving.plans import room_decision
from mmintent.serving.scene import parse_scene

AGENT = {"x": 0.0, "z": 0.0, "heading_deg": 0.0}


def room(*objects, holding=None):
    return parse_scene({"agent": AGENT, "holding": holding, "objects": [
        {"id": i, "type": t, "x": x, "z": z} for i, t, x, z in objects]})


KITCHEN = room(("DishSponge_1", "DishSponge", 0.5, 1.0), ("Microwave_1", "Microwave", 3.0, 3.0),
               ("Cabinet_1", "Cabinet", 1.0, 1.0), ("Cabinet_2", "Cabinet", 3.0, 3.3),
               ("SinkBasin_1", "SinkBasin", 1.5, 0.0), ("SinkBasin_2", "SinkBasin", -1.5, 0.0))


def mention(text, role, words, types, start=0):
    start = text.index(words, start)
    return Entity(role, start, start + len(words), words, types[0], tuple(types),
                  0.99, "DIETClassifier")


def test_a_landmark_after_a_relation_is_no_receptacle_and_tells_which_one():
    text = "put the sponge in the cabinet below the microwave"
    entities = [mention(text, "target", "sponge", ["DishSponge"]),
                mention(text, "receptacle", "cabinet", ["Cabinet"]),
                mention(text, "receptacle", "microwave", ["Microwave"])]
    grounding = ground(text, KITCHEN, entities)
    assert grounding.receptacle.id == "Cabinet_2"  # the cabinet by the microwave, not nearest
    assert ground(text, KITCHEN, entities, cues=False).receptacle.id == "Cabinet_1"
    # without the relation, the last mention is where it goes
    text = "take the sponge from the cabinet and put it in the microwave"
    entities = [mention(text, "target", "sponge", ["DishSponge"]),
                mention(text, "receptacle", "cabinet", ["Cabinet"]),
                mention(text, "receptacle", "microwave", ["Microwave"])]
    assert ground(text, KITCHEN, entities).receptacle.id == "Microwave_1"


def test_a_name_of_several_types_spoken_of_again_keeps_the_first_ones_type():
    scene = room(("Book_1", "Book", 0.5, 0.5), ("SideTable_1", "SideTable", 4.0, 0.0),
                 ("Desk_1", "Desk", 1.0, 0.0))
    text = "walk to the side table. put the book on the table"
    entities = [mention(text, "receptacle", "side table", ["SideTable"]),
                mention(text, "target", "book", ["Book"]),
                mention(text, "receptacle", "table", ["Desk", "SideTable"], start=20)]
    assert ground(text, scene, entities).receptacle.id == "SideTable_1"  # not the nearer desk


def test_the_rules_name_a_receptacle_the_head_did_not():
    scene = room(("Pen_1", "Pen", 0.5, 0.5), ("SideTable_1", "SideTable", 1.0, 1.0),
                 ("Desk_1", "Desk", 3.0, 0.0))
    text = "move the pen from the night stand to the desk"
    start = text.index("pen")
    found = typed_entities(text, [TaggedEntity("target", start, start + 3, "pen", 0.98)], scene)
    assert [(e.entity, e.value, e.extractor) for e in found if e.entity != "origin"] == [
        ("target", "pen", "DIETClassifier"), ("receptacle", "desk", "NamesTable")]
    assert ground(text, scene, found).receptacle.id == "Desk_1"
    # where the head names a receptacle, nothing is added
    start = text.index("desk")
    only = typed_entities(text, [TaggedEntity("receptacle", start, start + 4, "desk", 0.9)],
                          scene)
    assert [e.extractor for e in only if e.entity == "receptacle"] == ["DIETClassifier"]


def test_doubt_about_an_object_the_plan_never_touches_is_no_reason_to_ask():
    text = "pick up the sponge by the sink"
    entities = [mention(text, "target", "sponge", ["DishSponge"]),
                mention(text, "receptacle", "sink", ["SinkBasin"])]
    grounding = ground(text, KITCHEN, entities)
    assert grounding.decision == "ask" and "receptacle" in grounding.reasons  # two sinks tie
    plan, decision, reason = room_decision("GoToLocation+PickUpObject", KITCHEN, grounding)
    assert decision == "act" and reason == ""
    assert [a.text() for a in plan.actions] == ["GoToLocation(DishSponge_1)",
                                                "PickUpObject(DishSponge_1)"]
    plan, decision, reason = room_decision("GoToLocation+PickUpObject+GoToLocation+PutObject",
                                           KITCHEN, grounding)
    assert decision == "ask" and "SinkBasin objects are equally near" in reason


def test_going_to_the_place_the_words_name_when_they_name_no_object():
    text = "turn right and go to the microwave"
    entities = [mention(text, "origin", "microwave", ["Microwave"])]
    grounding = ground(text, KITCHEN, entities)
    assert grounding.target is None and grounding.origin.id == "Microwave_1"
    plan, decision, _ = room_decision("GoToLocation", KITCHEN, grounding)
    assert decision == "act" and [a.text() for a in plan.actions] == [
        "GoToLocation(Microwave_1)"]
    assert any("goes to Microwave_1" in note for note in plan.notes)
    # picking up an object the words do not name still asks
    plan, decision, reason = room_decision("GoToLocation+PickUpObject", KITCHEN, grounding)
    assert decision == "ask" and reason == "the command names no target: which object?"
    # holding: "face the microwave" is where the held object goes
    held = room(("DishSponge_1", "DishSponge", 0.0, 0.0), ("Microwave_1", "Microwave", 3.0, 3.0),
                holding="DishSponge_1")
    grounding = ground(text, held, entities)
    plan, decision, _ = room_decision("GoToLocation", held, grounding)
    assert decision == "act" and plan.actions[0].args["destination"] == "Microwave_1"


def test_plan_arguments_are_checked_step_by_step():
    from mmintent.evaluation.grounding import plan_arguments_right

    text = "put the sponge in the cabinet below the microwave"
    entities = [mention(text, "target", "sponge", ["DishSponge"]),
                mention(text, "receptacle", "cabinet", ["Cabinet"]),
                mention(text, "receptacle", "microwave", ["Microwave"])]
    plan, _, _ = room_decision("GoToLocation+PickUpObject+GoToLocation+PutObject", KITCHEN,
                               ground(text, KITCHEN, entities))
    assert plan_arguments_right(plan, KITCHEN, "DishSponge", "Cabinet", None)
    assert not plan_arguments_right(plan, KITCHEN, "DishSponge", "Microwave", None)
    # going for an unnamed target: right where it goes to the target's origin
    entities = [mention("go to the microwave", "origin", "microwave", ["Microwave"])]
    plan, _, _ = room_decision("GoToLocation", KITCHEN,
                               ground("go to the microwave", KITCHEN, entities))
    assert plan_arguments_right(plan, KITCHEN, "Mug", "Cabinet", "Microwave")
    assert not plan_arguments_right(plan, KITCHEN, "Mug", "Cabinet", "CounterTop")
