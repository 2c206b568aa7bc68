"""Grounding's rules for the model's mentions: the receptacle among several mentions, a name
of several types spoken of again, the rules' mentions where the head names none, and asking
only about the objects the plan acts on."""

from __future__ import annotations

import math

import pytest

from mmintent.models.bilou import TaggedEntity
from mmintent.serving.grounding import (Entity, find_entities, ground, grounded_features,
                                        typed_entities)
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


def tagged(text, role, words, confidence=0.9):
    start = text.index(words)
    return TaggedEntity(role, start, start + len(words), words, confidence)


@pytest.mark.parametrize("text, words, name", [
    ("pick up the dog statue", "dog statue", "statue"),  # the head took a word too many
    ("pick up the coffee mug", "mug", "coffee mug"),  # one too few
    ("trash the paper box", "paper box", "box"),  # two names: the last, the head noun
    ("grab the thingamajig", "thingamajig", "thingamajig"),  # no name: the head's own span
])
def test_a_mention_is_the_name_it_tagged(text, words, name):
    (entity,) = typed_entities(text, [tagged(text, "target", words, 0.87)])
    start = text.index(name)
    assert (entity.start, entity.end, entity.value) == (start, start + len(name), name)
    assert entity.confidence_entity == 0.87 and entity.extractor == "DIETClassifier"


def test_two_tagged_pieces_of_one_name_are_one_mention():
    text = "pick up the coffee mug"
    found = typed_entities(text, [tagged(text, "target", "coffee"), tagged(text, "target", "mug")])
    assert [(e.entity, e.value) for e in found] == [("target", "coffee mug")]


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


def test_a_route_goes_to_the_last_place_it_names():
    scene = room(("Pen_1", "Pen", 4.0, 4.0), ("Desk_1", "Desk", 2.0, 2.0),
                 ("Bed_1", "Bed", 3.0, 0.0), ("SideTable_1", "SideTable", -2.0, 1.0),
                 ("SideTable_2", "SideTable", 3.5, 0.5))
    text = "turn left and walk to the desk, then go to the table left of the bed"
    grounding = ground(text, scene, [])  # the head found no entity at all
    assert grounding.target is None and grounding.origin is None
    assert grounding.place.id == "SideTable_2"  # the table, by its landmark; not the bed
    plan, decision, reason = room_decision("GoToLocation", scene, grounding)
    assert decision == "act" and reason == ""
    assert [a.text() for a in plan.actions] == ["GoToLocation(SideTable_2)"]
    assert any("goes to SideTable_2" in note for note in plan.notes)
    # its features are taken there, not at the agent
    values, notes = grounded_features(scene, grounding)
    assert values.agent_target_m == pytest.approx(math.dist((0, 0), (3.5, 0.5)), abs=1e-6)
    # picking up an object the words do not name still asks
    _, decision, reason = room_decision("GoToLocation+PickUpObject", scene, grounding)
    assert decision == "ask" and reason == "the command names no target: which object?"
    # a place the robot could mean two ways asks, where the plan goes there
    grounding = ground("walk over to the side table", scene, [])
    assert room_decision("GoToLocation", scene, grounding)[1] == "act"
    far = room(("SideTable_1", "SideTable", -2.0, 0.0), ("SideTable_2", "SideTable", 2.0, 0.0))
    grounding = ground("walk over to the side table", far, [])
    plan, decision, reason = room_decision("GoToLocation", far, grounding)
    assert decision == "ask" and "2 SideTable objects are equally near" in reason
    # while holding, the place is where the held object goes
    held = room(("Pen_1", "Pen", 0.0, 0.0), ("Desk_1", "Desk", 2.0, 2.0), holding="Pen_1")
    plan, decision, _ = room_decision("GoToLocation", held, ground("face the desk", held, []))
    assert decision == "act" and plan.actions[0].args["destination"] == "Desk_1"


def test_objects_side_by_side_are_no_tie_but_apart_or_stacked_they_are():
    side_by_side = room(("SprayBottle_1", "SprayBottle", 1.0, 1.0),
                        ("SprayBottle_2", "SprayBottle", 1.1, 0.9))
    text = "pick up the spray bottle"
    entities = [mention(text, "target", "spray bottle", ["SprayBottle"])]
    grounding = ground(text, side_by_side, entities)
    assert grounding.decision == "act" and grounding.target.id == "SprayBottle_1"
    assert grounding.rules["target"] == "the nearest of 2 SprayBottle side by side"
    in_reach = room(("Pillow_1", "Pillow", 1.0, 0.4), ("Pillow_2", "Pillow", 1.0, -0.4))
    pillow = "pick up the pillow"
    grounding = ground(pillow, in_reach, [mention(pillow, "target", "pillow", ["Pillow"])])
    assert grounding.decision == "act"  # 0.8 m apart at one level: one place, both in reach
    apart = room(("SprayBottle_1", "SprayBottle", 1.0, 1.0),
                 ("SprayBottle_2", "SprayBottle", 1.0, -1.0))
    grounding = ground(text, apart, entities)
    assert grounding.decision == "ask"
    assert grounding.candidates["target"] == ["SprayBottle_1", "SprayBottle_2"]
    stacked = parse_scene({"agent": AGENT, "holding": None, "objects": [
        {"id": "Drawer_1", "type": "Drawer", "x": 1.0, "z": 1.0, "y": 0.8},
        {"id": "Drawer_2", "type": "Drawer", "x": 1.0, "z": 1.0, "y": 0.3}]})
    text = "open the drawer"
    grounding = ground(text, stacked, [mention(text, "target", "drawer", ["Drawer"])])
    assert grounding.decision == "ask"  # a top and a bottom drawer are two places


def test_every_object_on_its_origin_counts_not_only_the_one_nearest_its_middle():
    # a long counter: both mugs are on it; the one nearer the robot is meant, not the one
    # nearer the counter's middle
    scene = room(("Mug_1", "Mug", 1.0, 0.0), ("Mug_2", "Mug", 2.6, 0.2),
                 ("Mug_3", "Mug", -3.0, 0.0), ("CounterTop_1", "CounterTop", 2.0, 0.0))
    text = "pick up the mug from the counter"
    entities = [mention(text, "target", "mug", ["Mug"]),
                mention(text, "origin", "counter", ["CounterTop"])]
    grounding = ground(text, scene, entities)
    assert grounding.target.id == "Mug_1"
    assert grounding.rules["target"].startswith("the one by the CounterTop")


BEDROOM = (("Pen_1", "Pen", 0.5, 0.5), ("SideTable_1", "SideTable", 2.0, 1.0),
           ("Desk_1", "Desk", 3.0, 0.0), ("Bed_1", "Bed", 2.0, 2.5))


def test_while_holding_the_place_the_words_go_to_is_the_receptacle():
    scene = room(*BEDROOM, holding="Pen_1")
    text = "turn around and walk to the desk"  # the head took the desk for the pen's origin
    found = typed_entities(text, [tagged(text, "origin", "desk")], scene)
    assert [(e.entity, e.value, e.extractor) for e in found] == [
        ("receptacle", "desk", "DIETClassifier")]
    # a place the held object came from stays its origin
    text = "take the pen from the desk to the bed"
    found = typed_entities(text, [tagged(text, "origin", "desk")], scene)
    assert ("origin", "desk") in [(e.entity, e.value) for e in found]
    # nothing tagged while holding: the rules' receptacle
    text = "take a step to the right to face the desk"
    assert [(e.entity, e.value, e.extractor) for e in typed_entities(text, [], scene)] == [
        ("receptacle", "desk", "NamesTable")]


def test_with_nothing_held_the_place_a_route_goes_to_is_the_origin():
    scene = room(*BEDROOM)
    # the head tagged nothing: the route's place (no landmark) is where the target lies
    text = "turn left and face the night stand by the bed"
    assert [(e.entity, e.value) for e in typed_entities(text, [], scene)] == [
        ("origin", "night stand")]
    # a receptacle the words go to before anything is taken or named
    text = "walk to the desk"
    found = typed_entities(text, [tagged(text, "receptacle", "desk")], scene)
    assert [(e.entity, e.value) for e in found] == [("origin", "desk")]
    # after the pen is picked up, the desk is where it goes
    text = "pick up the pen and walk to the desk"
    found = typed_entities(text, [tagged(text, "target", "pen"),
                                  tagged(text, "receptacle", "desk")], scene)
    assert [(e.entity, e.value) for e in found] == [("target", "pen"), ("receptacle", "desk")]
    # without a room nothing is known of what is held: the head's roles stand
    text = "walk to the desk"
    assert [e.entity for e in typed_entities(text, [tagged(text, "receptacle", "desk")])] == [
        "receptacle"]
    assert typed_entities(text, []) == []


@pytest.mark.parametrize("text, is_name", [
    ("turn around and stand in front of the toilet", False),
    ("go to stand by the sink", False),
    ("Stand the goblet in the sink", False),
    ("put the keys on the night stand", True),
    ("put the keys on the black stand", True),
])
def test_stand_said_as_a_verb_is_no_object(text, is_name):
    scene = room(("KeyChain_1", "KeyChain", 0.5, 0.5), ("SideTable_1", "SideTable", 2.0, 1.0),
                 ("Toilet_1", "Toilet", 3.0, 0.0), ("SinkBasin_1", "SinkBasin", 1.0, 2.0))
    word = "stand" if "stand" in text else "Stand"
    found = typed_entities(text, [tagged(text, "receptacle", word)], scene)
    rules = find_entities(text, scene)
    assert (word in [e.value.split()[-1] for e in found]) == is_name
    assert (word in [e.value.split()[-1] for e in rules]) == is_name


@pytest.mark.parametrize("text, place, role", [
    ("bring me the pen from the desk", "desk", "origin"),
    ("i need the pen off the night stand", "night stand", "origin"),
    ("take the pen out of the small desk", "desk", "origin"),
    # a "from" phrase ends where another place's begins
    ("move the pen from the night stand to the desk", "desk", "receptacle"),
    # stepping away from where it goes is no taking from it
    ("put the pen down and step away from the desk", "desk", "receptacle"),
    ("put the pen down and move back slightly from the desk", "desk", "receptacle"),
])
def test_a_place_the_target_is_taken_from_is_its_origin(text, place, role):
    scene = room(*BEDROOM)
    found = typed_entities(text, [tagged(text, "target", "pen"),
                                  tagged(text, "receptacle", place)], scene)
    assert (role, place) in [(e.entity, e.value) for e in found]
    # the words alone say so: without a room too
    found = typed_entities(text, [tagged(text, "target", "pen"),
                                  tagged(text, "receptacle", place)])
    assert (role, place) in [(e.entity, e.value) for e in found]


def test_the_person_who_speaks_is_where_bring_me_goes():
    person = ("Person_1", "Person", -1.0, 0.5)
    scene = room(*BEDROOM, person)
    full = "GoToLocation+PickUpObject+GoToLocation+PutObject"
    for text in ("bring me the pen", "hand the pen to me", "could you get me the pen please",
                 "bring the pen over here", "i need the pen", "can i have the pen"):
        found = typed_entities(text, [tagged(text, "target", "pen")], scene)
        assert [(e.entity, e.object_type) for e in found if e.entity == "receptacle"] == [
            ("receptacle", "Person")], text
        plan, decision, _ = room_decision(full, scene, ground(text, scene, found))
        assert decision == "act" and [a.text() for a in plan.actions][-1] == (
            "PutObject(Pen_1, Person_1)"), text
        # the rules alone say so too
        assert ("receptacle", "Person") in [(e.entity, e.object_type)
                                            for e in find_entities(text, scene)]
    # an opening is no asking for the object
    text = "i need you to put the pen on the desk"
    found = typed_entities(text, [tagged(text, "target", "pen"),
                                  tagged(text, "receptacle", "desk")], scene)
    assert [(e.entity, e.value) for e in found] == [("target", "pen"), ("receptacle", "desk")]
    # a place the head took for the receptacle is where the pen lies
    text = "give me the pen on the desk"
    found = typed_entities(text, [tagged(text, "target", "pen"),
                                  tagged(text, "receptacle", "desk")], scene)
    assert [(e.entity, e.value) for e in found] == [
        ("receptacle", "me"), ("target", "pen"), ("origin", "desk")]
    # a place to put it down comes before the speaker
    text = "fetch the pen for me and put it on the desk"
    found = typed_entities(text, [tagged(text, "target", "pen"),
                                  tagged(text, "receptacle", "desk")], scene)
    assert [(e.entity, e.value) for e in found] == [("target", "pen"), ("receptacle", "desk")]
    # nobody to bring it to, or two people: ask, never a guess
    text = "bring me the pen"
    alone = room(*BEDROOM)
    found = typed_entities(text, [tagged(text, "target", "pen")], alone)
    _, decision, reason = room_decision(full, alone, ground(text, alone, found))
    assert decision == "ask" and reason == "no Person in the scene: where should it go?"
    two = room(*BEDROOM, person, ("Person_2", "Person", 3.0, 3.0))
    grounding = ground(text, two, typed_entities(text, [tagged(text, "target", "pen")], two))
    _, decision, reason = room_decision(full, two, grounding)
    assert decision == "ask" and "which one is 'me' (Person_1, Person_2)" in reason
    assert grounding.candidates["receptacle"] == ["Person_1", "Person_2"]
    # while holding, "give it to me" hands over the held object
    held = room(*BEDROOM, person, holding="Pen_1")
    text = "give it to me"
    plan, decision, _ = room_decision("GoToLocation+PutObject", held,
                                      ground(text, held, typed_entities(text, [], held)))
    assert decision == "act" and [a.text() for a in plan.actions] == [
        "GoToLocation(Person_1)", "PutObject(Pen_1, Person_1)"]
