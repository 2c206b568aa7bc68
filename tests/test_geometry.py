import math

import pytest

from mmintent.core import geometry
from mmintent.core.intents import GO_TO, INTENTS, PICK_UP, PUT, ROTATE, intent_name


def test_heading_vector_follows_alfred_convention():
    assert geometry.heading_vector(0) == pytest.approx((0.0, 1.0))
    assert geometry.heading_vector(90) == pytest.approx((1.0, 0.0))
    assert geometry.heading_vector(180) == pytest.approx((0.0, -1.0), abs=1e-12)


def test_bearing_and_signed_turn():
    agent = (0.0, 0.0)
    assert geometry.bearing_deg(agent, 0, (0.0, 2.0)) == pytest.approx(0.0)
    assert geometry.bearing_deg(agent, 0, (1.0, 0.0)) == pytest.approx(90.0)
    assert geometry.bearing_deg(agent, 0, (0.0, -1.0)) == pytest.approx(180.0)
    assert geometry.bearing_deg(agent, 90, (0.0, 1.0)) == pytest.approx(90.0)
    assert geometry.signed_turn_deg(agent, 0, (1.0, 0.0)) == pytest.approx(90.0)
    assert geometry.signed_turn_deg(agent, 0, (-1.0, 0.0)) == pytest.approx(-90.0)
    assert geometry.signed_turn_deg(agent, 270, (1.0, 1.0)) == pytest.approx(135.0)
    assert geometry.bearing_deg(agent, 0, agent) == 0.0


def test_scene_features_holding_puts_target_at_agent():
    features = geometry.scene_features((0, 0), 0, (3, 4), (0, 1), holding=True)
    assert features == pytest.approx((0.0, 1.0, 1.0, 0.0))
    features = geometry.scene_features((0, 0), 0, (3, 4), (0, 1), holding=False)
    assert features[0] == pytest.approx(5.0)
    assert features[3] == pytest.approx(math.degrees(math.atan2(3, 4)))


@pytest.mark.parametrize(
    ("command", "features", "expected"),
    [
        ("P", (0.3, 2.0, 2.0, 10.0), (PICK_UP,)),
        ("P", (0.3, 2.0, 2.0, 61.0), (ROTATE, PICK_UP)),
        ("P", (0.6, 2.0, 2.0, 0.0), (GO_TO, PICK_UP)),
        ("U", (0.0, 0.4, 0.4, 90.0), (ROTATE, PUT)),
        ("H", (0.3, 0.5, 0.2, 0.0), (PICK_UP, PUT)),
        ("H", (2.0, 3.0, 0.6, 0.0), (GO_TO, PICK_UP, GO_TO, PUT)),
        ("PG2U", (0.3, 3.0, 3.0, 100.0), (ROTATE, PICK_UP, GO_TO, PUT)),
        ("G1PG2U", (0.3, 3.0, 3.0, 100.0), (GO_TO, PICK_UP, GO_TO, PUT)),
        ("G2U", (0.0, 0.1, 0.1, 100.0), (GO_TO, PUT)),
    ],
)
def test_command_actions(command, features, expected):
    assert geometry.command_actions(command, features) == expected


def test_every_label_is_one_of_the_16_intents():
    seen = set()
    for command in geometry.COMMANDS:
        for distance in (0.3, 0.6):
            for bearing in (0.0, 90.0):
                for carry in (0.2, 0.9):
                    features = (distance, distance, carry, bearing)
                    seen.add(intent_name(geometry.command_actions(command, features)))
    assert seen == set(INTENTS)
    assert len(INTENTS) == 16


def test_unknown_command_is_rejected():
    with pytest.raises(ValueError, match="unknown command"):
        geometry.command_actions("X", (0, 0, 0, 0))


# Property-based tests: the label rules of docs/dataset.md ("Labels") for random geometry.
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

distances = st.floats(0.0, 8.0, allow_nan=False)
bearings = st.floats(0.0, 180.0, allow_nan=False)
coordinates = st.floats(-5.0, 5.0, allow_nan=False)
points = st.tuples(coordinates, coordinates)
headings = st.floats(0.0, 360.0, allow_nan=False, exclude_max=True)


def _pre(distance, bearing):
    if distance > 0.5:
        return [GO_TO]
    return [ROTATE] if bearing > 60.0 else []


def _table(command, agent_target, agent_receptacle, target_receptacle, bearing):
    """The label table of docs/dataset.md, written out row by row."""
    pre_target = _pre(agent_target, bearing)
    return tuple({
        "G1": [GO_TO],
        "G2": [GO_TO],
        "P": pre_target + [PICK_UP],
        "U": _pre(agent_receptacle, bearing) + [PUT],
        "G1P": [GO_TO, PICK_UP],
        "PG2": pre_target + [PICK_UP, GO_TO],
        "G2U": [GO_TO, PUT],
        "G1PG2": [GO_TO, PICK_UP, GO_TO],
        "PG2U": pre_target + [PICK_UP, GO_TO, PUT],
        "G1PG2U": [GO_TO, PICK_UP, GO_TO, PUT],
        "H": pre_target + [PICK_UP] + ([GO_TO] if target_receptacle > 0.5 else []) + [PUT],
    }[command])


@given(st.sampled_from(geometry.COMMANDS), distances, distances, distances, bearings)
def test_command_actions_follow_the_table(command, d_at, d_ar, d_tr, bearing):
    actions = geometry.command_actions(command, (d_at, d_ar, d_tr, bearing))
    assert actions == _table(command, d_at, d_ar, d_tr, bearing)
    assert intent_name(actions) in INTENTS


@given(distances, bearings, distances)
def test_conditions_agree_with_pre_and_carry(distance, bearing, target_receptacle):
    condition = geometry.reach_condition(distance, bearing)
    expected = {(): geometry.NEAR_FACING, (ROTATE,): geometry.NEAR_ANGLED, (GO_TO,): geometry.FAR}
    assert condition == expected[geometry.pre_actions(distance, bearing)]
    carry = geometry.receptacle_condition(target_receptacle)
    assert (carry == geometry.RECEP_FAR) == (geometry.carry_actions(target_receptacle) == (GO_TO,))


@given(points, headings, points, points)
def test_labels_of_positions_need_rotate_exactly_when_near_and_turned_away(
    agent, heading, target, receptacle
):
    features = geometry.scene_features(agent, heading, target, receptacle, holding=False)
    dx, dz = target[0] - agent[0], target[1] - agent[1]
    distance = math.hypot(dx, dz)
    turn = abs((math.degrees(math.atan2(dx, dz)) - heading + 180.0) % 360.0 - 180.0)
    if distance == 0.0:
        turn = 0.0  # an object at the agent's position is straight ahead by convention
    assert features[0] == pytest.approx(distance)
    if distance > 1e-6:
        assert features[3] == pytest.approx(turn, abs=1e-5)  # acos is coarse near 0 and 180
    actions = geometry.command_actions("P", features)
    if abs(distance - 0.5) > 1e-9 and min(abs(features[3] - 60.0), abs(turn - 60.0)) > 1e-5:
        assert (actions[0] == ROTATE) == (distance <= 0.5 and turn > 60.0)
        assert (actions[0] == GO_TO) == (distance > 0.5)
    held = geometry.scene_features(agent, heading, target, receptacle, holding=True)
    assert held[0] == 0.0 and held[1] == held[2] == pytest.approx(
        math.hypot(receptacle[0] - agent[0], receptacle[1] - agent[1]))


@given(st.sampled_from(["G1", "G2", "G1P", "G2U", "G1PG2", "G1PG2U"]),
       distances, distances, distances, bearings)
def test_labels_of_scene_free_commands_do_not_depend_on_the_scene(
    command, d_at, d_ar, d_tr, bearing
):
    assert geometry.command_actions(command, (d_at, d_ar, d_tr, bearing)) == \
        geometry.command_actions(command, (9.0, 9.0, 9.0, 180.0))


# One scene per condition, as 4-d features (d(agent, target), d(agent, receptacle),
# d(target, receptacle), bearing); holding scenes have the target at the agent.
NEAR_FACING_FREE = (0.3, 2.0, 1.9, 20.0)
NEAR_ANGLED_FREE = (0.3, 2.0, 1.9, 120.0)
FAR_FREE = (2.5, 3.0, 1.2, 20.0)
NEAR_FACING_HELD = (0.0, 0.4, 0.4, 30.0)
NEAR_ANGLED_HELD = (0.0, 0.4, 0.4, 90.0)
FAR_HELD = (0.0, 3.0, 3.0, 30.0)
RECEP_NEAR = 0.3
RECEP_FAR = 1.5


def _with_carry(features, target_receptacle):
    return (features[0], features[1], target_receptacle, features[3])


@pytest.mark.parametrize(("command", "features", "intent"), [
    # The label table of docs/dataset.md, one row per command and condition.
    ("G1", NEAR_FACING_FREE, "GoToLocation"),
    ("G1", FAR_FREE, "GoToLocation"),
    ("G2", NEAR_ANGLED_HELD, "GoToLocation"),
    ("P", NEAR_FACING_FREE, "PickUpObject"),
    ("P", NEAR_ANGLED_FREE, "RotateAgent+PickUpObject"),
    ("P", FAR_FREE, "GoToLocation+PickUpObject"),
    ("U", NEAR_FACING_HELD, "PutObject"),
    ("U", NEAR_ANGLED_HELD, "RotateAgent+PutObject"),
    ("U", FAR_HELD, "GoToLocation+PutObject"),
    ("G1P", NEAR_ANGLED_FREE, "GoToLocation+PickUpObject"),
    ("PG2", NEAR_FACING_FREE, "PickUpObject+GoToLocation"),
    ("PG2", NEAR_ANGLED_FREE, "RotateAgent+PickUpObject+GoToLocation"),
    ("PG2", FAR_FREE, "GoToLocation+PickUpObject+GoToLocation"),
    ("G2U", NEAR_FACING_HELD, "GoToLocation+PutObject"),
    ("G1PG2", NEAR_FACING_FREE, "GoToLocation+PickUpObject+GoToLocation"),
    ("PG2U", NEAR_FACING_FREE, "PickUpObject+GoToLocation+PutObject"),
    ("PG2U", NEAR_ANGLED_FREE, "RotateAgent+PickUpObject+GoToLocation+PutObject"),
    ("PG2U", FAR_FREE, "GoToLocation+PickUpObject+GoToLocation+PutObject"),
    ("G1PG2U", NEAR_FACING_FREE, "GoToLocation+PickUpObject+GoToLocation+PutObject"),
    ("H", _with_carry(NEAR_FACING_FREE, RECEP_NEAR), "PickUpObject+PutObject"),
    ("H", _with_carry(NEAR_FACING_FREE, RECEP_FAR), "PickUpObject+GoToLocation+PutObject"),
    ("H", _with_carry(NEAR_ANGLED_FREE, RECEP_NEAR), "RotateAgent+PickUpObject+PutObject"),
    ("H", _with_carry(NEAR_ANGLED_FREE, RECEP_FAR),
     "RotateAgent+PickUpObject+GoToLocation+PutObject"),
    ("H", _with_carry(FAR_FREE, RECEP_NEAR), "GoToLocation+PickUpObject+PutObject"),
    ("H", _with_carry(FAR_FREE, RECEP_FAR), "GoToLocation+PickUpObject+GoToLocation+PutObject"),
])
def test_label_table_of_dataset_md(command, features, intent):
    assert intent_name(geometry.command_actions(command, features)) == intent


@pytest.mark.parametrize(("distance", "bearing", "condition"), [
    (0.5, 60.0, "near_facing"), (0.5, 60.0001, "near_angled"), (0.5000001, 0.0, "far"),
    (0.15, 0.0, "near_facing"), (0.0, 180.0, "near_angled"),
])
def test_reach_condition_boundaries(distance, bearing, condition):
    assert geometry.reach_condition(distance, bearing) == condition


def test_receptacle_condition_boundary():
    assert geometry.receptacle_condition(0.5) == "recep_near"
    assert geometry.receptacle_condition(0.5000001) == "recep_far"
