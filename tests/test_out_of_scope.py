"""The out-of-scope dataset: its sources, its environment-disjoint split, the card, the CLI."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pandas as pd
import pytest

from mmintent.cli import main
from mmintent.data.dataset import prepare
from mmintent.core.errors import DataError
from mmintent.data.out_of_scope import (
    OUT_OF_SCOPE, SKILL_STEPS, WRITTEN_SETS, hashed_split, read_written_set, split_file,
    written_items,
)

ROOT = Path(__file__).parent / "fixtures" / "alfred" / "json_2.1.0"
SPLITS = ("train", "valid", "test")
ALFRED = os.environ.get("MMINTENT_ALFRED")


def _digests(folder: Path, names) -> dict[str, str]:
    return {name: hashlib.sha256((folder / name).read_bytes()).hexdigest() for name in names}


HEAT_DESCS = ["Walk to the counter.", "Pick up the apple.", "Walk to the microwave.",
              "Heat the apple in the microwave and take it out.", "Walk to the table.",
              "Put the apple on the table."]


def _with_heat_task(folder: Path, task_id: str = "trial_T20200101_000000_009999",
                    anns: list[dict] | None = None) -> Path:
    """The fixture tree plus one pick_heat_then_place_in_recep trajectory, made from a
    pick-and-place one: Goto, Pickup, Goto, HeatObject, Goto, Put; ``anns`` its annotations
    (by default one, of HEAT_DESCS)."""
    shutil.copytree(ROOT, folder)
    source = next((folder / "train").glob("pick_and_place_simple-Apple-*/*/traj_data.json"))
    raw = json.loads(source.read_text())
    goto, pickup, goto2, put, noop = raw["plan"]["high_pddl"]
    heat = {"high_idx": 3, "discrete_action": {"action": "HeatObject", "args": ["apple"]},
            "planner_action": {"action": "HeatObject"}}
    raw["plan"]["high_pddl"] = [goto, pickup, goto2, heat, goto2, put, noop]
    raw["task_type"] = "pick_heat_then_place_in_recep"
    raw["task_id"] = task_id
    raw["turk_annotations"]["anns"] = anns or [{"task_desc": "Put a heated apple on the table.",
                                                "high_descs": HEAT_DESCS, "assignment_id": "x"}]
    target = folder / "train" / "pick_heat_then_place_in_recep-Apple-None-DiningTable-1" / \
        raw["task_id"] / "traj_data.json"
    target.parent.mkdir(parents=True)
    target.write_text(json.dumps(raw))
    return folder


@pytest.fixture(scope="module")
def alfred_root(tmp_path_factory) -> Path:
    return _with_heat_task(tmp_path_factory.mktemp("alfred") / "json_2.1.0")


@pytest.fixture(scope="module")
def built(tmp_path_factory, alfred_root):
    out = tmp_path_factory.mktemp("oos")
    card = prepare(alfred_root, out, progress=False, out_of_scope=True)
    frames = {s: pd.read_parquet(out / split_file(s)) for s in SPLITS}
    return out, card, frames


def test_in_scope_files_are_the_same_bytes_with_or_without(built, alfred_root, tmp_path):
    out, _, _ = built
    card = prepare(alfred_root, tmp_path, progress=False)
    in_scope = [f"{s}.parquet" for s in SPLITS]
    assert _digests(out, in_scope) == _digests(tmp_path, in_scope)
    assert not any((tmp_path / split_file(s)).exists() for s in SPLITS)
    assert "out_of_scope" not in json.loads((tmp_path / "datacard.json").read_text())
    assert card.out_of_scope == {}


def test_same_seed_same_bytes(built, alfred_root, tmp_path):
    out, _, _ = built
    prepare(alfred_root, tmp_path, progress=False, out_of_scope=True)
    names = [split_file(s) for s in SPLITS]
    assert _digests(out, names) == _digests(tmp_path, names)


def test_rows_of_the_fixture(built):
    out, card, frames = built
    rows = pd.concat(frames.values())
    assert set(rows["intent"]) == {OUT_OF_SCOPE}
    alfred = rows[rows["source"] != "written"]
    # the heat trajectory: the instruction aligned to its HeatObject step, and its task
    heat = alfred[alfred["trial_id"] == "trial_T20200101_000000_009999"]
    assert sorted(zip(heat["category"], heat["text"])) == [
        ("HeatObject", HEAT_DESCS[3]),
        ("pick_heat_then_place_in_recep", "Put a heated apple on the table.")]
    # a pick_and_place_simple fixture whose plan slices: its SliceObject step and its task
    assert {"SliceObject", "pick_and_place_simple"} <= set(alfred["category"])
    # pick_and_place_simple trajectories give no out-of-scope rows
    in_scope = pd.concat(pd.read_parquet(out / f"{s}.parquet") for s in SPLITS)
    assert not set(alfred["trial_id"]) & set(in_scope["trial_id"])
    assert rows["id"].is_unique
    for features in rows["features"]:
        assert len(features) == 4
    written = rows[rows["source"] == "written"]
    assert len(written) == len(written_items())
    assert card.out_of_scope["splits"]["test"]["rows"] == len(frames["test"])


def test_alfred_rows_follow_the_scene_split(built):
    out, _, frames = built
    in_scope = pd.concat(pd.read_parquet(out / f"{s}.parquet") for s in SPLITS)
    scene_split = dict(zip(in_scope["scene"], in_scope["split"]))
    for split, frame in frames.items():
        for scene in frame.loc[frame["source"] != "written", "scene"]:
            expected = scene_split.get(scene)
            assert expected in (None, split)
            if expected is None:
                assert hashed_split(0, f"scene/{scene}") == split


def test_written_sets():
    lines = {name: read_written_set(name) for name in WRITTEN_SETS}
    assert sum(len(v) for v in lines.values()) >= 300
    assert all(len(v) >= 50 for v in lines.values())
    assert not any(line.startswith("#") for v in lines.values() for line in v)
    with pytest.raises(DataError, match="unknown written"):
        read_written_set("jokes")


def test_written_split_depends_on_the_text_only():
    assert hashed_split(0, "noise/erm") == hashed_split(0, "noise/erm")
    splits = [hashed_split(0, f"noise/{i}") for i in range(2000)]
    shares = [splits.count(s) / len(splits) for s in SPLITS]
    assert abs(shares[0] - 0.70) < 0.04 and abs(shares[1] - 0.15) < 0.03


def test_card_counts_it(built):
    out, card, _ = built
    data = json.loads((out / "datacard.json").read_text())
    assert set(data["out_of_scope"]["files"]) == {split_file(s) for s in SPLITS}
    assert "## Out-of-scope rows" in (out / "datacard.md").read_text()
    assert "out of scope   test" in card.summary()


def test_cli_writes_it_unless_told_not_to(tmp_path, capsys):
    assert main(["prepare", "--alfred", str(ROOT), "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert (tmp_path / "a" / split_file("test")).is_file()
    assert main(["prepare", "--alfred", str(ROOT), "--out", str(tmp_path / "b"), "--quiet",
                 "--no-out-of-scope"]) == 0
    assert not (tmp_path / "b" / split_file("test")).exists()
    capsys.readouterr()


def test_single_split_has_the_alfred_rows_only(alfred_root, tmp_path):
    prepare(alfred_root, tmp_path, progress=False, single_split="all", out_of_scope=True)
    frame = pd.read_parquet(tmp_path / split_file("all"))
    assert len(frame) > 0 and set(frame["source"]) <= {"alfred_step", "alfred_task"}


@pytest.mark.skipif(not ALFRED, reason="MMINTENT_ALFRED is not set")
def test_real_alfred_is_environment_disjoint(tmp_path):
    prepare(Path(ALFRED), tmp_path, progress=False, out_of_scope=True)
    oos = {s: pd.read_parquet(tmp_path / split_file(s)) for s in SPLITS}
    ins = {s: pd.read_parquet(tmp_path / f"{s}.parquet") for s in SPLITS}
    scenes = {s: set(oos[s]["scene"]) - {""} | set(ins[s]["scene"]) for s in SPLITS}
    assert not scenes["test"] & (scenes["train"] | scenes["valid"])
    assert not scenes["valid"] & scenes["train"]
    steps = set(pd.concat(oos.values())["category"])
    assert set(SKILL_STEPS) <= steps
    assert {"pick_two_obj_and_place", "pick_and_place_with_movable_recep"} <= steps
    for split in SPLITS:
        assert set(oos[split]["source"]) == {"alfred_step", "alfred_task", "written"}
