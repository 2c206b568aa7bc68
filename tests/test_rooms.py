"""Real ALFRED rooms: objects, ids, and the task's objects in them."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
import pytest

from mmintent.core.errors import DataError
from mmintent.data.alfred import ObjectId, read_trajectory
from mmintent.data.dataset import prepare
from mmintent.data.rooms import FloorPlanReceptacles, build_room, read_rooms

ROOT = Path(__file__).parent / "fixtures" / "alfred" / "json_2.1.0"
MUG = ROOT / "train" / "pick_and_place_simple-Mug-None-CoffeeTable-201"
SPLITS = ("train", "valid", "test")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("rooms")
    card = prepare(ROOT, out, progress=False)
    frames = pd.concat([pd.read_parquet(out / f"{s}.parquet") for s in SPLITS])
    return out, card, frames, read_rooms(out / "rooms.parquet")


def test_every_trajectory_has_its_room_and_the_rows_ids_are_in_it(built):
    out, card, frames, rooms = built
    assert set(rooms) == set(frames["trial_id"])
    assert "rooms.parquet" in card.files and card.rooms["rooms"] == len(rooms)
    for row in frames.drop_duplicates("trial_id").itertuples(index=False):
        room = rooms[row.trial_id]
        ids = [o.id for o in room.objects]
        assert len(ids) == len(set(ids))
        assert room.receptacle_id == row.receptacle_id
        assert room.get(row.receptacle_id).type == row.receptacle_type
        if not pd.isna(row.target_id):
            assert room.get(row.target_id).type == row.target_type
            assert room.get(row.target_id).movable


def test_receptacles_come_from_every_task_type_of_the_floor_plan(built):
    """FloorPlan303's desk lamp is switched on only by a look_at_obj_in_light plan, yet it is
    in the room of the pick-and-place trajectory of that floor plan."""
    _, _, frames, rooms = built
    trial = frames.loc[frames["scene"] == "FloorPlan303", "trial_id"].iloc[0]
    assert [o.type for o in rooms[trial].objects if not o.movable] == ["DeskLamp", "Drawer"]


def test_ids_are_stable_across_rooms_of_a_floor_plan(built):
    _, _, _, rooms = built
    a, b = rooms["trial_T20200101_000000_000001"], rooms["trial_T20200101_000000_000002"]
    fixed = lambda room: [(o.id, o.alfred_id) for o in room.objects if not o.movable]  # noqa: E731
    assert fixed(a) == fixed(b) and fixed(a)


def test_several_objects_of_a_type_are_numbered_by_position():
    trajectory = read_trajectory(MUG / "trial_T20200101_000000_000001" / "traj_data.json")
    receptacles = FloorPlanReceptacles()
    receptacles.add(trajectory)
    steps = [s for s in trajectory.plan if s.action != "NoOp"]
    target, receptacle = steps[1].object_id, steps[3].receptacle_id
    room = build_room(trajectory, receptacles, target, receptacle, "SideTable")
    # the pick-up step says the mug lay on a side table: it is a receptacle of the room now
    origin = room.get(room.origin_id)
    assert origin.type == "SideTable" and not origin.movable
    assert (round(origin.x, 2), round(origin.z, 2)) == (-0.31, 5.99)
    far_table = ObjectId("SideTable", 3.0, 0.0, 1.0, None, "SideTable|+03.00|+00.00|+01.00")
    receptacles._ids[trajectory.scene.floor_plan][far_table.text] = far_table
    room = build_room(trajectory, receptacles, target, receptacle, "SideTable")
    tables = room.of_type("SideTable")
    assert [t.id for t in tables] == ["SideTable_1", "SideTable_2"]
    assert tables[0].x < tables[1].x
    assert room.origin_id == "SideTable_1"  # the one at the holder point, not the far one


def test_read_rooms_refuses_another_file(tmp_path, built):
    out = built[0]
    with pytest.raises(DataError, match="not a rooms file"):
        read_rooms(out / "test.parquet")
    with pytest.raises(DataError, match="cannot read rooms"):
        read_rooms(tmp_path / "absent.parquet")


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("MMINTENT_ALFRED"), reason="needs $MMINTENT_ALFRED")
def test_real_rooms(tmp_path):
    """Every trajectory's target and receptacle are found in its real room, and the rooms are
    ALFRED-sized (20 to 80 objects)."""
    card = prepare(Path(os.environ["MMINTENT_ALFRED"]), tmp_path, progress=False)
    stats = card.rooms
    assert stats["target_located"] == stats["receptacle_located"] == stats["rooms"]
    assert 15 <= stats["objects_min"] and stats["objects_max"] <= 100
    assert 20 <= stats["objects_median"] <= 50
    assert stats["target_several_of_type"] > 0.3 * stats["rooms"]


def test_a_part_id_and_its_own_types_id_are_one_object():
    """ALFRED's plans name one basin as ``Sink|..|SinkBasin`` (at the sink's position) and as
    ``SinkBasin|..``: the room holds one basin, and a plan's part id finds it."""
    trajectory = read_trajectory(MUG / "trial_T20200101_000000_000001" / "traj_data.json")
    receptacles = FloorPlanReceptacles()
    receptacles.add(trajectory)
    steps = [s for s in trajectory.plan if s.action != "NoOp"]
    target = steps[1].object_id
    plan = receptacles._ids[trajectory.scene.floor_plan]
    basin = ObjectId("SinkBasin", 2.0, 0.8, 1.0, None, "SinkBasin|+02.00|+00.80|+01.00")
    part = ObjectId("Sink", 2.05, 0.9, 1.02, "SinkBasin", "Sink|+02.05|+00.90|+01.02|SinkBasin")
    other = ObjectId("Sink", 4.0, 0.9, 1.0, "SinkBasin", "Sink|+04.00|+00.90|+01.00|SinkBasin")
    for object_id in (basin, part, other):
        plan[object_id.text] = object_id
    room = build_room(trajectory, receptacles, target, part, None)
    basins = room.of_type("SinkBasin")
    assert sorted(b.alfred_id for b in basins) == [basin.text, other.text]  # a second sink
    assert room.get(room.receptacle_id).alfred_id == basin.text
