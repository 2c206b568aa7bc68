import json
from pathlib import Path

import pytest

from mmintent.data.alfred import (
    GridLocation, ObjectId, find_trajectory_files, folder_task_type, parse_location,
    parse_object_id, read_trajectory,
)
from mmintent.core.errors import DataError

FIXTURES = Path(__file__).parent / "fixtures"
ROOT = FIXTURES / "alfred" / "json_2.1.0"
MALFORMED = FIXTURES / "alfred_malformed"
MUG = ROOT / ("train/pick_and_place_simple-Mug-None-CoffeeTable-201/"
              "trial_T20200101_000000_000001/traj_data.json")


def test_parse_location():
    location = parse_location("loc|1|-7|2|45")
    assert location == GridLocation(1, -7, 2, 45.0)
    assert location.point == (0.25, -1.75)
    assert location.rotation_deg == 180.0
    assert parse_location("loc|-4|0|7|-30").rotation_deg == 270.0


@pytest.mark.parametrize("text", [
    "loc|1|-7|2", "pos|1|-7|2|45", "loc|1.5|-7|2|45", "loc|a|b|c|d", "", "loc|1|2|3|nan",
])
def test_parse_location_rejects(text):
    with pytest.raises(ValueError, match="bad location"):
        parse_location(text)


def test_parse_location_rejects_non_strings():
    with pytest.raises(ValueError, match="bad location"):
        parse_location(12)  # type: ignore[arg-type]


def test_parse_object_id():
    object_id = parse_object_id("AlarmClock|+00.25|+00.81|-02.51")
    assert object_id == ObjectId("AlarmClock", 0.25, 0.81, -2.51, None)
    assert object_id.point == (0.25, -2.51)
    assert object_id.kind == "AlarmClock"
    basin = parse_object_id("Sink|-01.99|+01.14|-00.98|SinkBasin")
    assert (basin.object_type, basin.part, basin.kind) == ("Sink", "SinkBasin", "SinkBasin")
    assert basin.point == (-1.99, -0.98)
    assert parse_object_id("Apple|+01.00|+00.90|-01.00|AppleSliced_0").kind == "AppleSliced"


@pytest.mark.parametrize("text", [
    "AlarmClock|+00.25|+00.81", "AlarmClock", "|1|2|3", "Mug|one|0.9|2.0", "Mug|1|2|3|a|b",
    "Mug|inf|0|0",
])
def test_parse_object_id_rejects(text):
    with pytest.raises(ValueError, match="bad object id"):
        parse_object_id(text)


def test_read_trajectory_gives_typed_records():
    trajectory = read_trajectory(MUG, split="train")
    assert trajectory.path == MUG
    assert trajectory.split == "train"
    assert trajectory.task_type == "pick_and_place_simple"
    assert trajectory.task_id == "trial_T20200101_000000_000001"
    assert trajectory.scene.floor_plan == "FloorPlan201"
    start = trajectory.scene.agent_start
    assert (start.x, start.z, start.rotation_deg, start.horizon_deg) == (-2.5, 2.5, 0.0, 30.0)
    assert trajectory.plan_actions() == (
        "GotoLocation", "PickupObject", "GotoLocation", "PutObject")
    assert trajectory.plan[-1].action == "NoOp"
    pick, put = trajectory.plan[1], trajectory.plan[3]
    assert pick.object_id.point == (-0.31, 5.99)
    assert put.receptacle_id.kind == "CoffeeTable"
    assert trajectory.plan[0].location is not None
    assert len(trajectory.annotations) == 3
    assert trajectory.annotations[1].index == 1
    assert len(trajectory.annotations[0].high_descs) == 4
    assert trajectory.scene.object_poses[0].object_type == "Mug"
    assert trajectory.pddl_params["parent_target"] == "CoffeeTable"


def test_test_split_trajectory_has_no_plan():
    path = next(find_trajectory_files(ROOT / "tests_seen"))
    trajectory = read_trajectory(path)
    assert trajectory.plan is None
    assert trajectory.plan_actions() == ()


def test_find_trajectory_files_is_sorted_and_complete():
    files = list(find_trajectory_files(ROOT))
    assert files == sorted(files)
    assert len(files) == 15


@pytest.mark.parametrize(("folder", "message"), [
    ("truncated", "invalid JSON at line"),
    ("missing_init_action", "missing key 'scene.init_action'"),
    ("bad_object_id", "'plan.high_pddl[1].planner_action.objectId': bad object id"),
    ("bad_location", "'plan.high_pddl[0].planner_action.location': bad location"),
    ("not_an_object", "expected a JSON object at the top level, got list"),
    ("non_string_instruction", "'turk_annotations.anns[0].high_descs[2]' is 42"),
])
def test_malformed_files_raise_data_error_with_path_and_reason(folder, message):
    path = next(find_trajectory_files(MALFORMED / f"pick_and_place_simple-{folder}-10"))
    with pytest.raises(DataError) as error:
        read_trajectory(path)
    assert str(error.value).startswith(f"{path}: ")
    assert message in str(error.value)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(DataError, match="file not found"):
        read_trajectory(tmp_path / "traj_data.json")
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(DataError, match="cannot read file"):
        read_trajectory(binary)


@pytest.mark.parametrize(("edit", "message"), [
    (lambda d: d["scene"]["init_action"].update(x="1.0"), "'scene.init_action.x' is '1.0'"),
    (lambda d: d["scene"]["init_action"].update(rotation=True), "expected a finite number"),
    (lambda d: d.pop("task_id"), "missing key 'task_id'"),
    (lambda d: d["scene"].pop("floor_plan"), "missing key 'scene.floor_plan'"),
    (lambda d: d["plan"].update(high_pddl={}), "'plan.high_pddl' is not a list"),
    (lambda d: d["plan"]["high_pddl"][2].pop("discrete_action"),
     "missing key 'plan.high_pddl[2].discrete_action'"),
    (lambda d: d["turk_annotations"]["anns"][1].pop("task_desc"),
     "missing key 'turk_annotations.anns[1].task_desc'"),
    (lambda d: d["scene"]["object_poses"][0].pop("position"),
     "missing key 'scene.object_poses[0].position'"),
])
def test_missing_keys_and_wrong_types_are_named(tmp_path, edit, message):
    data = json.loads(MUG.read_text())
    edit(data)
    path = tmp_path / "traj_data.json"
    path.write_text(json.dumps(data))
    with pytest.raises(DataError, match=message.replace("[", r"\[").replace("]", r"\]")):
        read_trajectory(path)


def test_optional_keys_may_be_absent(tmp_path):
    data = json.loads(MUG.read_text())
    del data["scene"]["object_poses"], data["pddl_params"]
    del data["scene"]["init_action"]["horizon"]
    path = tmp_path / "traj_data.json"
    path.write_text(json.dumps(data))
    trajectory = read_trajectory(path)
    assert trajectory.scene.object_poses == ()
    assert trajectory.pddl_params == {}
    assert trajectory.scene.agent_start.horizon_deg == 0.0



def test_folder_task_type():
    assert folder_task_type(MUG) == "pick_and_place_simple"
    other = Path("train/pick_and_place_with_movable_recep-Mug-Bowl-Desk-301/trial_T1/traj_data.json")
    assert folder_task_type(other) == "pick_and_place_with_movable_recep"
    assert folder_task_type(Path("tests_seen/trial_T1/traj_data.json")) is None
    assert folder_task_type(Path("mine/anything/traj_data.json")) is None


def test_pick_up_step_names_the_receptacle_the_object_lies_on():
    root = Path(__file__).parent / "fixtures" / "alfred" / "json_2.1.0" / "train"
    folder = root / "pick_and_place_simple-Mug-None-CoffeeTable-201"
    with_holder = read_trajectory(folder / "trial_T20200101_000000_000001" / "traj_data.json")
    without = read_trajectory(folder / "trial_T20200101_000000_000002" / "traj_data.json")
    assert with_holder.plan[1].holder_type == "SideTable"
    # quarter-metre [x, x, z, z, y, y] -> metres (x, y, z)
    assert with_holder.plan[1].holder_point == pytest.approx((-0.31, 0.0, 5.99))
    assert without.plan[1].holder_type is None and without.plan[1].holder_point is None
