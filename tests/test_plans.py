import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmintent.core import geometry
from mmintent.core.errors import ModelError
from mmintent.core.intents import GO_TO, INTENTS, PICK_UP, PUT, ROTATE, intent_actions
from mmintent.serving.plans import build_plan, features_holding, plan_for_features, plan_for_scene
from mmintent.serving.scene import parse_scene


def make_scene(target=(0.3, 0.0), receptacle=(-2.0, 3.0), heading=0.0, holding=False):
    return parse_scene({
        "agent": {"x": 0.0, "z": 0.0, "heading_deg": heading},
        "holding": holding,
        "target": {"type": "Book", "x": target[0], "z": target[1]},
        "receptacle": {"type": "Shelf", "x": receptacle[0], "z": receptacle[1]},
    })


@pytest.mark.parametrize("intent", INTENTS)
def test_every_intent_gives_its_actions_in_order(intent):
    for plan in (plan_for_scene(intent, make_scene()),
                 plan_for_features(intent, (0.3, 3.0, 3.0, 90.0))):
        assert tuple(step.action for step in plan.actions) == intent_actions(intent)
        assert plan.intent == intent


def test_the_three_pick_up_scenes():
    facing = make_scene(target=(0.1, 0.3))  # 0.32 m away, 18 degrees to the right
    angled = make_scene(target=(0.3, -0.1))  # 0.32 m away, 108 degrees to the right
    far = make_scene(target=(2.0, 2.0))
    assert plan_for_scene("PickUpObject", facing).text() == "PickUpObject(Book)"
    assert plan_for_scene("RotateAgent+PickUpObject", angled).text() == (
        "RotateAgent(toward=Book, degrees=108), PickUpObject(Book)")
    assert plan_for_scene("GoToLocation+PickUpObject", far).text() == (
        "GoToLocation(Book), PickUpObject(Book)")


def test_degrees_sign_positive_is_clockwise():
    right = plan_for_scene("RotateAgent+PickUpObject", make_scene(target=(0.3, 0.0)))
    left = plan_for_scene("RotateAgent+PickUpObject", make_scene(target=(-0.3, 0.0)))
    assert right.actions[0].args == {"toward": "Book", "degrees": 90}
    assert left.actions[0].args == {"toward": "Book", "degrees": -90}
    behind = plan_for_scene("RotateAgent+PickUpObject", make_scene(target=(-1e-9, -0.3)))
    assert behind.actions[0].args["degrees"] == 180  # never -180
    # heading 270 faces -x: a target at +x is straight behind, at +z a quarter turn right
    turned = plan_for_scene("RotateAgent+PickUpObject", make_scene(target=(0.0, 0.3),
                                                                   heading=270))
    assert turned.actions[0].args["degrees"] == 90


def test_put_side_rotates_toward_the_receptacle():
    scene = make_scene(receptacle=(0.0, -0.4), holding=True)
    plan = plan_for_scene("RotateAgent+PutObject", scene)
    assert plan.text() == "RotateAgent(toward=Shelf, degrees=180), PutObject(Book, Shelf)"
    assert plan.notes == ()


def test_go_to_destinations_follow_the_state():
    scene = make_scene()
    full = plan_for_scene("GoToLocation+PickUpObject+GoToLocation+PutObject", scene)
    assert [s.args.get("destination") for s in full.actions if s.action == GO_TO] == [
        "Book", "Shelf"]
    assert plan_for_scene("PickUpObject+GoToLocation", scene).text() == (
        "PickUpObject(Book), GoToLocation(Shelf)")
    assert plan_for_scene("GoToLocation", scene).text() == "GoToLocation(Book)"
    holding = make_scene(holding=True)
    assert plan_for_scene("GoToLocation", holding).text() == "GoToLocation(Shelf)"
    assert plan_for_scene("GoToLocation+PutObject", holding).text() == (
        "GoToLocation(Shelf), PutObject(Book, Shelf)")


def test_odd_steps_are_kept_and_noted():
    not_holding = plan_for_scene("GoToLocation+PutObject", make_scene())
    assert not_holding.text() == "GoToLocation(Shelf), PutObject(Book, Shelf)"
    assert any("does not hold the Book" in note for note in not_holding.notes)
    holding = plan_for_scene("PickUpObject", make_scene(holding=True))
    assert any("already holds the Book" in note for note in holding.notes)
    assert plan_for_scene("PickUpObject+PutObject", make_scene()).notes == ()


def test_features_only_plans_are_generic_and_say_so():
    plan = plan_for_features("RotateAgent+PickUpObject+GoToLocation+PutObject",
                             (0.3, 3.0, 3.0, 95.4))
    assert not plan.grounded
    rotate = plan.actions[0]
    assert rotate.args == {"toward": "target", "degrees": None, "bearing_deg": 95}
    assert plan.text() == ("RotateAgent(toward=target, degrees=unknown, bearing_deg=95), "
                           "PickUpObject(target), GoToLocation(receptacle), "
                           "PutObject(target, receptacle)")
    assert "sign of RotateAgent's turn is unknown" in plan.notes[0]
    assert "not to hold" in plan.notes[0]


def test_features_only_holding_is_read_from_the_distance():
    assert features_holding((0.0, 0.4, 0.4, 90.0))
    assert not features_holding((0.2, 0.4, 0.4, 90.0))
    plan = plan_for_features("RotateAgent+PutObject", (0.0, 0.4, 0.4, 120.0))
    assert plan.actions[0].args == {"toward": "receptacle", "degrees": None, "bearing_deg": 120}
    assert plan_for_features("GoToLocation", (0.0, 2.0, 2.0, 10.0)).text() == (
        "GoToLocation(receptacle)")
    assert plan_for_features("GoToLocation", (2.0, 2.0, 2.0, 10.0)).text() == (
        "GoToLocation(target)")
    # a turn toward an object the bearing is not about has no known size
    odd = plan_for_features("RotateAgent+PutObject", (0.3, 0.4, 0.4, 120.0))
    assert odd.actions[0].args["bearing_deg"] is None


def test_unknown_intent_is_a_model_error():
    with pytest.raises(ModelError, match="unknown intent 'Dance'"):
        plan_for_scene("Dance", make_scene())


def test_build_plan_prefers_the_scene():
    scene = make_scene()
    assert build_plan(PICK_UP, scene=scene, features=scene.features()).grounded
    assert not build_plan(PICK_UP, features=scene.features()).grounded
    with pytest.raises(ValueError):
        build_plan(PICK_UP)


def test_plan_action_dicts():
    step = plan_for_scene(f"{PICK_UP}+{PUT}", make_scene()).actions[1]
    assert step.to_dict() == {"action": PUT, "args": {"object": "Book", "receptacle": "Shelf"},
                              "text": "PutObject(Book, Shelf)"}


coordinate = st.floats(min_value=-4.0, max_value=4.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(coordinate, coordinate, st.floats(min_value=-720, max_value=720), st.booleans())
def test_turn_size_is_the_bearing_feature_and_turning_faces_the_object(x, z, heading, holding):
    """RotateAgent's |degrees| is the scene's bearing feature (up to rounding), and turning by
    it makes the agent face the object (bearing ~ 0): plans and features agree."""
    if math.hypot(x, z) < 1e-3:
        return
    scene = make_scene(target=(x, z), receptacle=(x, z), heading=heading, holding=holding)
    intent = f"{ROTATE}+{PUT}" if holding else f"{ROTATE}+{PICK_UP}"
    degrees = plan_for_scene(intent, scene).actions[0].args["degrees"]
    bearing = scene.features()[3]
    assert abs(abs(degrees) - bearing) <= 0.5 + 1e-9 or abs(degrees) == 180
    after = geometry.bearing_deg((0.0, 0.0), heading + degrees, (x, z))
    assert after <= 0.5 + 1e-6
