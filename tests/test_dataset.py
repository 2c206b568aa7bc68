import json
import os
import shutil
from collections import Counter
from pathlib import Path

import pandas as pd
import pytest

from mmintent.cli import main
from mmintent.core import geometry
from mmintent.core.errors import DataError, MmintentError
from mmintent.core.intents import INTENTS, intent_name
from mmintent.data.datacard import PAPER_SHARES_PCT
from mmintent.data.dataset import prepare
from mmintent.data.rows import COLUMN_NAMES as COLUMNS
from mmintent.data.sources.alfred import command_text, segment_text

FIXTURES = Path(__file__).parent / "fixtures"
ROOT = FIXTURES / "alfred" / "json_2.1.0"
MALFORMED = FIXTURES / "alfred_malformed"
SPLITS = ("train", "valid", "test")
MULTI = {"G1P", "PG2", "G2U", "G1PG2", "PG2U", "G1PG2U"}


def _build(out, **kwargs):
    kwargs.setdefault("progress", False)
    return prepare(ROOT, out, **kwargs)


def _frames(folder, names=SPLITS):
    return {name: pd.read_parquet(folder / f"{name}.parquet") for name in names}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("build") / "seed0"
    card = _build(out)
    return out, card, _frames(out)


def check_rows(frame: pd.DataFrame) -> None:
    """Every property a row must have, whatever the build (shared with the integration test)."""
    assert tuple(frame.columns) == COLUMNS
    assert frame["id"].is_unique
    assert set(frame["intent"]) <= set(INTENTS)
    for row in frame.itertuples(index=False):
        features = tuple(row.features)
        holding = geometry.command_holding(row.command)
        assert row.holding == holding
        assert features == geometry.scene_features(
            (row.agent_x, row.agent_z), row.agent_heading, (row.target_x, row.target_z),
            (row.receptacle_x, row.receptacle_z), holding)
        actions = geometry.command_actions(row.command, features)
        assert row.intent == intent_name(actions)
        assert tuple(row.actions) == actions
        assert row.multi_intent == (row.command in MULTI) == row.augmented
        if holding:
            assert (row.target_x, row.target_z) == (row.agent_x, row.agent_z)
        assert 0.0 <= row.agent_heading < 360.0
        assert (row.agent_x, row.agent_z) != (row.target_x, row.target_z) or holding
        if row.condition != "random":
            pre, _, carry = row.condition.partition("+")
            next_distance = features[1] if holding else features[0]
            assert geometry.reach_condition(next_distance, features[3]) == pre
            if carry:
                assert geometry.receptacle_condition(features[2]) == carry
            if pre != "far":
                assert 0.15 <= next_distance <= 0.5 and abs(features[3] - 60.0) > 0.4


def check_shares(frames: dict, tolerance_pp: float = 1.0) -> None:
    for name, frame in frames.items():
        shares = frame["intent"].value_counts(normalize=True) * 100
        for intent, paper in zip(INTENTS, PAPER_SHARES_PCT[name], strict=True):
            assert abs(shares.get(intent, 0.0) - paper) <= tolerance_pp, (name, intent)


def test_files_and_columns(built):
    out, card, frames = built
    assert sorted(p.name for p in out.iterdir()) == [
        "datacard.json", "datacard.md", "rooms.parquet", "test.parquet", "train.parquet",
        "valid.parquet"]
    for name, frame in frames.items():
        assert tuple(frame.columns) == COLUMNS
        assert set(frame["split"]) == {name}
        assert all(len(features) == 4 for features in frame["features"])


def test_every_row_follows_the_rules(built):
    for frame in built[2].values():
        check_rows(frame)


def test_28_instances_per_annotation_and_the_16_intents(built):
    _, card, frames = built
    everything = pd.concat(frames.values())
    per_annotation = everything.groupby(["trial_id", "ann_idx"]).size()
    assert (per_annotation == 28).all()
    assert len(per_annotation) == card.annotations_used == 25
    assert set(everything["intent"]) == set(INTENTS)
    commands = Counter(everything["command"])
    assert commands["H"] == 8 * 25 and commands["P"] == 3 * 25 and commands["G1"] == 2 * 25


def test_intent_shares_within_1pp_of_table_5(built):
    check_shares(built[2])


def test_environment_disjoint_splits(built):
    _, card, frames = built
    scenes = {name: set(frame["scene"]) for name, frame in frames.items()}
    assert not scenes["train"] & scenes["valid"]
    assert not scenes["train"] & scenes["test"]
    assert not scenes["valid"] & scenes["test"]
    assert all(scenes.values())
    assert {s.name: set(s.scenes) for s in card.splits} == scenes


def test_rows_are_sorted(built):
    order = {command: i for i, command in enumerate(geometry.COMMANDS)}
    for frame in built[2].values():
        keys = list(zip(frame["scene"], frame["trial_id"], frame["ann_idx"],
                        frame["command"].map(order), frame["id"], strict=True))
        assert keys == sorted(keys)


def test_one_h_far_instance_is_the_real_start_pose(built):
    frame = built[2]["train"]
    start = {}
    for path in ROOT.rglob("traj_data.json"):
        data = json.loads(path.read_text())
        pose = data["scene"]["init_action"]
        start[data["task_id"]] = (pose["x"], pose["z"], float(pose["rotation"]))
    far_h = frame[(frame["command"] == "H") & frame["condition"].str.startswith("far")]
    at_start = [
        (row.agent_x, row.agent_z, row.agent_heading) == start[row.trial_id]
        for row in far_h.itertuples()]
    assert 0 < sum(at_start) <= len(far_h) // 2
    for (_, _), group in far_h.groupby(["trial_id", "ann_idx"]):
        assert sum((r.agent_x, r.agent_z, r.agent_heading) == start[r.trial_id]
                   for r in group.itertuples()) <= 2


def test_same_seed_same_bytes_other_seed_differs(built, tmp_path):
    out, card, _ = built
    again = _build(tmp_path / "again")
    for name in SPLITS:
        assert (out / f"{name}.parquet").read_bytes() == (
            tmp_path / "again" / f"{name}.parquet").read_bytes()
    first, second = (
        json.loads((folder / "datacard.json").read_text()) for folder in (out, tmp_path / "again"))
    first.pop("build_seconds"), second.pop("build_seconds")
    assert first == second
    assert again.files == card.files
    _build(tmp_path / "other", seed=1)
    for name in SPLITS:
        assert (out / f"{name}.parquet").read_bytes() != (
            tmp_path / "other" / f"{name}.parquet").read_bytes()


def test_result_does_not_depend_on_file_order(built, tmp_path):
    # A copy whose folders are renamed so that they list in another order.
    copy = tmp_path / "json_2.1.0"
    shutil.copytree(ROOT, copy)
    for i, folder in enumerate(sorted((copy / "train").iterdir(), reverse=True)):
        folder.rename(copy / "train" / f"{i:02d}-{folder.name}")
    prepare(copy, tmp_path / "out", progress=False)
    for name in SPLITS:
        assert (built[0] / f"{name}.parquet").read_bytes() == (
            tmp_path / "out" / f"{name}.parquet").read_bytes()


def test_augment_0_drops_multi_intent_from_train_only(built, tmp_path):
    out = built[0]
    card = _build(tmp_path / "a0", augment_pct=0)
    frames = _frames(tmp_path / "a0")
    assert not frames["train"]["multi_intent"].any()
    assert set(frames["train"]["command"]) == {"H", "G1", "P", "G2", "U"}
    for name in ("valid", "test"):
        assert (out / f"{name}.parquet").read_bytes() == (
            tmp_path / "a0" / f"{name}.parquet").read_bytes()
    single = built[2]["train"][~built[2]["train"]["multi_intent"]].reset_index(drop=True)
    pd.testing.assert_frame_equal(frames["train"], single)
    assert card.augment_pct == 0.0


def test_augment_50_keeps_multi_intent_of_half_the_train_annotations(built, tmp_path):
    _build(tmp_path / "a50", augment_pct=50)
    train = pd.read_parquet(tmp_path / "a50" / "train.parquet")
    annotations = train.groupby(["trial_id", "ann_idx"])
    with_multi = annotations["multi_intent"].any()
    assert with_multi.sum() == int(len(with_multi) * 0.5 + 0.5)
    sizes = annotations.size()
    assert set(sizes[with_multi]) == {28} and set(sizes[~with_multi]) == {28 - 10}


def test_single_split(tmp_path):
    card = prepare(ROOT / "valid_seen", tmp_path, single_split="unseen", progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "datacard.json", "datacard.md", "rooms.parquet", "unseen.parquet"]
    frame = pd.read_parquet(tmp_path / "unseen.parquet")
    assert set(frame["split"]) == {"unseen"}
    assert len(frame) == 28 * 4 == card.written_instances
    check_rows(frame)
    whole = prepare(ROOT, tmp_path / "all", single_split="all", progress=False)
    assert whole.written_instances == 28 * 25
    assert whole.no_plan == {"tests_seen": 1}


def test_text_of_commands():
    assert segment_text("  Go to the shelf on your left.\n") == "Go to the shelf on your left."
    assert segment_text("take the mug") == "take the mug."
    assert segment_text("Place a  mug\non the table!") == "Place a mug on the table!"
    assert segment_text("walk to the desk,") == "walk to the desk,"
    descs = ("walk forward", "take the mug.", "turn right ", "set it down")
    assert command_text("G1P", "x", descs) == "walk forward. take the mug."
    assert command_text("G2U", "x", descs) == "turn right. set it down."
    assert command_text("PG2U", "x", descs) == "take the mug. turn right. set it down."
    assert command_text("H", " move the mug ", descs) == "move the mug."
    assert command_text("U", "x", descs) == "set it down."


def test_text_in_rows(built):
    frame = pd.concat(built[2].values())
    rows = frame[frame["trial_id"] == "trial_T20200101_000000_000001"]
    texts = dict(zip(zip(rows["ann_idx"], rows["command"]), rows["text"], strict=False))
    assert texts[(1, "G1P")] == "walk forward to the mug. take the mug."
    assert texts[(2, "H")] == "Place a mug on the coffee table!"
    assert texts[(2, "G1")] == "Go to the mug on your left."
    assert texts[(0, "G1PG2U")] == (
        "Turn left and walk to the mug. Pick up the mug. Turn around and go to the coffee "
        "table. Put the mug on the coffee table.")


def test_card_counts_and_skips(built):
    out, card, frames = built
    data = json.loads((out / "datacard.json").read_text())
    assert data["skipped_trajectories"] == {
        "no plan": 1, "other task type": 1, "plan of another shape": 1}
    assert data["other_task_types"] == {"look_at_obj_in_light": 1}
    assert data["no_plan"] == {"tests_seen": 1}
    assert data["plan_shapes"] == {"GotoLocation, PickupObject, GotoLocation, SliceObject": 1}
    assert data["skipped_annotations"] == {"high_descs has 3 entries": 1}
    (skip,) = data["skipped_annotation_list"]
    assert skip["ann_idx"] == 1 and "Egg" in skip["path"]
    assert data["trajectories_found"] == 15 and data["trajectories_used"] == 12
    assert data["seed"] == 0 and data["settings"]["reach_m"] == 0.5
    for entry, name in zip(data["splits"], SPLITS, strict=True):
        assert entry["name"] == name and entry["instances"] == len(frames[name])
        assert entry["max_deviation_pp"] <= 1.0
        assert sum(v["count"] for v in entry["intents"].values()) == entry["instances"]
    markdown = (out / "datacard.md").read_text()
    assert "Table 5" in markdown and "look_at_obj_in_light" in markdown
    assert "FloorPlan201" in markdown
    assert "train:" in card.summary()


def test_malformed_files_are_skipped_with_path_and_reason(tmp_path):
    card = prepare(MALFORMED, tmp_path, single_split="odd", progress=False)
    assert card.written_instances == 28
    reasons = {Path(entry["path"]).parent.parent.name: entry["reason"]
               for entry in card.skipped_files}
    assert set(reasons) == {f"pick_and_place_simple-{name}-10" for name in (
        "truncated", "missing_init_action", "bad_object_id", "bad_location", "not_an_object",
        "non_string_instruction")}
    assert "invalid JSON" in reasons["pick_and_place_simple-truncated-10"]
    assert card.skipped_trajectories == {
        "no usable annotation": 1, "plan of another shape": 1,
        "unreadable or malformed file": 6}
    assert card.plan_shapes == {"GotoLocation, PickupObject, PutObject": 1}
    assert card.skipped_annotations == {"empty instruction": 1}
    markdown = (tmp_path / "datacard.md").read_text()
    assert "pick_and_place_simple-truncated-10" in markdown


def test_nothing_usable_is_an_error(tmp_path):
    folder = tmp_path / "bad"
    for path in MALFORMED.rglob("traj_data.json"):
        if "Mug-None-Sink" not in str(path):
            target = folder / path.relative_to(MALFORMED)
            target.parent.mkdir(parents=True)
            shutil.copy(path, target)
    with pytest.raises(DataError, match="no usable pick-and-place trajectories among 8"):
        prepare(folder, tmp_path / "out", single_split="x", progress=False)


def test_bad_folders_give_clear_errors(tmp_path):
    with pytest.raises(DataError, match="does not exist"):
        prepare(tmp_path / "nowhere", tmp_path / "out", progress=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(DataError, match="is not a folder"):
        prepare(tmp_path / "file", tmp_path / "out", progress=False)
    (tmp_path / "empty" / "train").mkdir(parents=True)
    with pytest.raises(DataError, match="no traj_data.json files"):
        prepare(tmp_path / "empty", tmp_path / "out", progress=False)
    with pytest.raises(DataError, match="--single-split"):
        prepare(ROOT / "train", tmp_path / "out", progress=False)
    with pytest.raises(DataError, match="at least 3 scenes, found 2"):
        prepare(_only(tmp_path, "valid_seen"), tmp_path / "out", progress=False)


def _only(tmp_path, split):
    root = tmp_path / "only" / "json_2.1.0"
    shutil.copytree(ROOT / split, root / split)
    return root


def test_bad_settings(tmp_path):
    with pytest.raises(MmintentError, match="augment must be a percentage"):
        _build(tmp_path, augment_pct=150)
    with pytest.raises(MmintentError, match="seed must be a non-negative"):
        _build(tmp_path, seed=-1)
    with pytest.raises(MmintentError, match="single split name"):
        _build(tmp_path, single_split="../x")


def test_parent_of_json_folder_is_accepted(tmp_path):
    card = prepare(ROOT.parent, tmp_path, progress=False)
    assert card.alfred_dir == str(ROOT)


def test_cli_prepare(tmp_path, capsys):
    assert main(["prepare", "--alfred", str(ROOT), "--out", str(tmp_path), "--quiet"]) == 0
    assert "built 700 instances" in capsys.readouterr().out
    assert main(["prepare", "--alfred", str(tmp_path / "nowhere"), "--out", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert "does not exist" in error and "Traceback" not in error


def test_progress_goes_to_stderr(tmp_path, capsys):
    prepare(ROOT, tmp_path, progress=True)
    captured = capsys.readouterr()
    assert "reading ALFRED" in captured.err and captured.out == ""


ALFRED = os.environ.get("MMINTENT_ALFRED")


@pytest.mark.skipif(not ALFRED, reason="MMINTENT_ALFRED is not set")
def test_full_build_on_real_alfred(tmp_path):
    card = prepare(Path(ALFRED), tmp_path, progress=False)
    frames = _frames(tmp_path)
    assert card.written_instances == sum(len(f) for f in frames.values())
    assert card.written_instances == 28 * card.annotations_used
    for frame in frames.values():
        check_rows(frame)
    check_shares(frames)
    scenes = [set(frame["scene"]) for frame in frames.values()]
    assert not (scenes[0] & scenes[1] or scenes[0] & scenes[2] or scenes[1] & scenes[2])
    total = card.written_instances
    for frame, fraction in zip(frames.values(), (0.70, 0.15, 0.15), strict=True):
        assert abs(len(frame) / total - fraction) < 0.01
    assert card.skipped_trajectories.get("plan of another shape", 0) > 0
    assert all(n > 0 for n in card.no_plan.values())


def test_a_test_split_alone_has_nothing_usable(tmp_path):
    with pytest.raises(DataError, match=r"among 1 trajectory files \(no plan: 1\)"):
        prepare(ROOT / "tests_seen", tmp_path, single_split="t", progress=False)


def test_task_folders_of_other_types_are_counted_unread(tmp_path):
    root = tmp_path / "json_2.1.0"
    shutil.copytree(ROOT, root)
    broken = next((root / "train").glob("look_at_obj_in_light-*/*/traj_data.json"))
    broken.write_text("{ not JSON")
    card = prepare(root, tmp_path / "out", progress=False)
    assert card.other_task_types == {"look_at_obj_in_light": 1}
    assert card.skipped_files == []


def test_unwritable_output_is_a_clear_error(tmp_path):
    (tmp_path / "taken").write_text("a file, not a folder")
    with pytest.raises(MmintentError, match="taken: is a file, expected a folder"):
        _build(tmp_path / "taken")
    with pytest.raises(DataError, match="cannot create output folder"):
        _build(tmp_path / "taken" / "inside")
