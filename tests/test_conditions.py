from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmintent.core import geometry
from mmintent.data.conditions import (
    FAR_SAMPLED, INSTANCE_PLAN, RANDOM, REAL, PlacementError, PlacementSettings, RealScene,
    Room, annotation_rng, place, sample_annotation,
)
from mmintent.core.intents import INTENTS, intent_name
from mmintent.data.datacard import PAPER_SHARES_PCT

SETTINGS = PlacementSettings()
ROOM = Room(-3.0, 3.0, -2.0, 4.0)
SCENE = RealScene(start=(-2.0, -1.5), start_heading_deg=90.0, target=(1.5, 2.5),
                  receptacle=(-1.0, 3.0), room=ROOM)

coordinate = st.floats(-4.0, 4.0, allow_nan=False)
point = st.tuples(coordinate, coordinate)


@st.composite
def real_scenes(draw):
    start, target, receptacle = draw(point), draw(point), draw(point)
    heading = draw(st.sampled_from([0.0, 90.0, 180.0, 270.0]))
    room = Room.around([start, target, receptacle], SETTINGS.room_pad_m, SETTINGS.min_room_side_m)
    return RealScene(start, heading, target, receptacle, room)


def test_instance_plan_is_28_instances_with_the_commands_of_dataset_md():
    assert len(INSTANCE_PLAN) == 28
    per_command = Counter(command for command, _, _ in INSTANCE_PLAN)
    assert per_command == {"H": 8, "G1": 2, "G2": 2, "P": 3, "U": 3, "G1P": 1, "PG2": 3,
                           "G2U": 1, "G1PG2": 1, "PG2U": 3, "G1PG2U": 1}


def test_one_annotation_gives_the_unit_pattern_of_table_5():
    pairs = sample_annotation(annotation_rng(0, "trial", 0), SCENE)
    intents = Counter()
    for command, placement in pairs:
        features = geometry.scene_features(placement.agent, placement.heading_deg,
                                           placement.target, placement.receptacle,
                                           placement.holding)
        intents[intent_name(geometry.command_actions(command, features))] += 1
    assert set(intents) == set(INTENTS)
    for intent, paper in zip(INTENTS, PAPER_SHARES_PCT["train"], strict=True):
        assert abs(100.0 * intents[intent] / 28 - paper) < 1.0


def test_room_around_pads_and_widens():
    room = Room.around([(0.0, 0.0), (4.0, 0.5)], pad_m=0.25, min_side_m=2.0)
    assert (room.x_min, room.x_max) == (-0.25, 4.25)
    assert room.z_max - room.z_min == pytest.approx(2.0)
    assert room.contains((4.0, 0.5)) and not room.contains((5.0, 0.0))


def test_ray_extent():
    room = Room(-1.0, 1.0, -1.0, 1.0)
    assert room.ray_extent((0.0, 0.0), 0.0) == pytest.approx(1.0)
    assert room.ray_extent((0.0, 0.0), 45.0) == pytest.approx(2 ** 0.5)
    assert room.ray_extent((0.5, 0.0), 90.0) == pytest.approx(0.5)
    assert room.ray_extent((0.5, 0.0), 270.0) == pytest.approx(1.5)


def test_annotation_rng_is_stable_and_keyed():
    first = annotation_rng(3, "trial_T1", 2).random(4)
    assert np.array_equal(first, annotation_rng(3, "trial_T1", 2).random(4))
    assert not np.array_equal(first, annotation_rng(4, "trial_T1", 2).random(4))
    assert not np.array_equal(first, annotation_rng(3, "trial_T1", 1).random(4))
    assert not np.array_equal(first, annotation_rng(3, "trial_T2", 2).random(4))
    # A fixed value: the generator depends on nothing of the process (no built-in hash()).
    assert annotation_rng(0, "trial_T20200101_000000_000001", 0).integers(1_000_000) == 79161


def _check(placement, pre, carry, real):
    features = geometry.scene_features(placement.agent, placement.heading_deg, placement.target,
                                       placement.receptacle, placement.holding)
    next_distance = features[1] if placement.holding else features[0]
    room = real.room
    assert room.contains(placement.agent) and room.contains(placement.target)
    assert placement.receptacle == real.receptacle
    assert 0.0 <= placement.heading_deg < 360.0
    if placement.holding:
        assert placement.target == placement.agent
    else:
        assert geometry.distance_m(placement.agent, placement.receptacle) >= \
            SETTINGS.min_clearance_m or placement.start_pose
    if pre != RANDOM:
        expected = geometry.FAR if pre == FAR_SAMPLED else pre
        assert geometry.reach_condition(next_distance, features[3]) == expected
        if expected != geometry.FAR:
            assert SETTINGS.min_near_m <= next_distance <= SETTINGS.reach_m - SETTINGS.margin_m
            bearing = features[3]
            assert abs(bearing - SETTINGS.field_of_action_deg) >= SETTINGS.margin_deg - 1e-9
        elif not placement.start_pose:
            assert next_distance >= SETTINGS.reach_m + SETTINGS.margin_m - 1e-9
            assert next_distance <= SETTINGS.max_far_m + 1e-9
    if placement.start_pose:
        assert pre in (geometry.FAR, RANDOM) and not placement.holding
        assert placement.agent == real.start
        assert next_distance > SETTINGS.reach_m + SETTINGS.margin_m
    if carry in (geometry.RECEP_NEAR, geometry.RECEP_FAR) and not placement.holding:
        assert geometry.receptacle_condition(features[2]) == carry
        assert abs(features[2] - SETTINGS.reach_m) >= SETTINGS.margin_m - 1e-9 or \
            placement.target == real.target
    if carry == REAL and not placement.holding:
        assert placement.target == real.target


@settings(max_examples=60, deadline=None)
@given(real=real_scenes(), seed=st.integers(0, 2**32 - 1))
def test_every_placement_meets_its_condition(real, seed):
    rng = np.random.default_rng(seed)
    for command, pre, carry in INSTANCE_PLAN:
        holding = geometry.command_holding(command)
        placement = place(rng, real, holding, pre, carry)
        _check(placement, pre, carry, real)


@settings(max_examples=40, deadline=None)
@given(real=real_scenes(), seed=st.integers(0, 2**32 - 1))
def test_labels_of_placements_follow_the_conditions(real, seed):
    pairs = sample_annotation(np.random.default_rng(seed), real)
    for (command, pre, carry), (_, placement) in zip(INSTANCE_PLAN, pairs, strict=True):
        features = geometry.scene_features(placement.agent, placement.heading_deg,
                                           placement.target, placement.receptacle,
                                           placement.holding)
        actions = geometry.command_actions(command, features)
        if pre == geometry.NEAR_FACING and command in ("P", "PG2", "PG2U", "H"):
            assert actions[0] == "PickUpObject"
        if pre == geometry.NEAR_ANGLED and command in ("P", "PG2", "PG2U", "H", "U"):
            assert actions[0] == "RotateAgent"
        if pre in (geometry.FAR, FAR_SAMPLED):
            assert actions[0] == "GoToLocation"
        if command == "H":
            carried = "GoToLocation" in actions[1:]
            assert carried == (carry == geometry.RECEP_FAR)


def test_real_start_pose_is_used_where_it_is_far():
    rng = np.random.default_rng(0)
    placement = place(rng, SCENE, False, geometry.FAR, REAL)
    assert placement.start_pose and placement.agent == SCENE.start
    assert placement.heading_deg == 90.0
    near_start = RealScene((1.6, 2.6), 0.0, SCENE.target, SCENE.receptacle, ROOM)
    placement = place(rng, near_start, False, geometry.FAR, REAL)
    assert not placement.start_pose
    assert geometry.distance_m(placement.agent, SCENE.target) > 0.5
    assert not place(rng, SCENE, False, FAR_SAMPLED, REAL).start_pose
    assert not place(rng, SCENE, True, geometry.FAR, REAL).start_pose


def test_conditions_strings():
    rng = np.random.default_rng(1)
    assert place(rng, SCENE, False, FAR_SAMPLED, geometry.RECEP_NEAR).condition == \
        "far+recep_near"
    assert place(rng, SCENE, False, geometry.NEAR_ANGLED, geometry.RECEP_FAR).condition == \
        "near_angled+recep_far"
    assert place(rng, SCENE, True, RANDOM, REAL).condition == "random"
    assert place(rng, SCENE, False, geometry.NEAR_FACING, REAL).condition == "near_facing"


def test_a_degenerate_room_raises_placement_error():
    tiny = RealScene((0.0, 0.0), 0.0, (0.0, 0.0), (0.0, 0.0), Room(-0.2, 0.2, -0.2, 0.2))
    with pytest.raises(PlacementError, match="inside the room"):
        place(np.random.default_rng(0), tiny, False, FAR_SAMPLED, REAL)
