import math

import pytest

from mmintent import geometry
from mmintent.intents import GO_TO, INTENTS, PICK_UP, PUT, ROTATE, intent_name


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
