"""Broken ALFRED files: each is a counted skip of the data card with its path and reason,
never the end of the whole build, a traceback, a hang or a large allocation. The build runs
as the real ``mmintent prepare`` in a subprocess with a capped address space and a timeout.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

FIXTURES = Path(__file__).parent / "fixtures" / "alfred" / "json_2.1.0"
GOOD = FIXTURES / "train" / "pick_and_place_simple-Book-None-Bed-301"
MEMORY_LIMIT = 3 * 2**30


def limited() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def _good_trajectory() -> tuple[Path, dict]:
    path = next(GOOD.rglob("traj_data.json"))
    return path, json.loads(path.read_text())


def _with_instruction(text: str):
    def change(data: dict) -> str:
        data["turk_annotations"]["anns"][0]["high_descs"][1] = text
        return json.dumps(data)
    return change


def _with_start_x(raw: str):
    def change(data: dict) -> str:
        data["scene"]["init_action"]["x"] = "@@"
        return json.dumps(data).replace('"@@"', raw)
    return change


# name -> (how the file is made, the reason the data card gives)
BROKEN = {
    "deep": (lambda path, data: path.write_text("[" * 200_000 + "]" * 200_000),
             "nested too deeply"),
    "digits": (lambda path, data: path.write_text(_with_start_x("9" * 400)(data)),
               "400 digits"),
    "coordinate": (lambda path, data: path.write_text(_with_start_x("1e200")(data)),
                   "scene.init_action.x"),
    "overflow": (lambda path, data: path.write_text(_with_start_x("1e400")(data)),
                 "scene.init_action.x"),
    "zero": (lambda path, data: path.symlink_to("/dev/zero"), "not a regular file"),
    "fifo": (lambda path, data: os.mkfifo(path), "not a regular file"),
    "truncated": (lambda path, data: path.write_text(json.dumps(data)[:500]), "invalid JSON"),
}
# annotation problems: the file is used, the annotation skipped with its reason
BAD_ANNOTATIONS = {
    "blank": ("  \t ", "empty instruction"),
    "punctuation": ("?!... --", "instruction without words"),
    "huge": ("pick up the book " * 6000, "instruction too long"),
}


@pytest.fixture(scope="module")
def broken_alfred(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("broken_alfred") / "json_2.1.0"
    shutil.copytree(FIXTURES, root)
    source, data = _good_trajectory()
    for number, (name, (make, _)) in enumerate(BROKEN.items()):
        trial = root / "train" / f"pick_and_place_simple-{name}-None-Bed-9{number}" / \
            f"trial_T20300101_000000_00000{number}"
        trial.mkdir(parents=True)
        make(trial / "traj_data.json", json.loads(json.dumps(data)))
    for number, (name, (text, _)) in enumerate(BAD_ANNOTATIONS.items()):
        trial = root / "train" / f"pick_and_place_simple-{name}-None-Bed-8{number}" / \
            f"trial_T20300102_000000_00000{number}"
        trial.mkdir(parents=True)
        changed = json.loads(json.dumps(data))
        changed["task_id"] = trial.name
        (trial / "traj_data.json").write_text(_with_instruction(text)(changed))
    return root


def test_each_broken_file_is_a_counted_skip(broken_alfred, tmp_path):
    out = tmp_path / "data"
    done = subprocess.run(
        [sys.executable, "-m", "mmintent", "prepare", "--alfred", str(broken_alfred),
         "--out", str(out), "--quiet"],
        capture_output=True, text=True, timeout=300, preexec_fn=limited)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    card = json.loads((out / "datacard.json").read_text())
    reasons = {Path(entry["path"]).parent.parent.name.split("-")[1]: entry["reason"]
               for entry in card["skipped_files"]}
    for name, (_, reason) in BROKEN.items():
        assert name in reasons, (name, reasons)
        assert reason in reasons[name], (name, reasons[name])
    assert card["skipped_trajectories"]["unreadable or malformed file"] == len(BROKEN)
    skipped = {Path(entry["path"]).parent.parent.name.split("-")[1]: entry["reason"]
               for entry in card["skipped_annotation_list"]}
    for name, (_, reason) in BAD_ANNOTATIONS.items():
        assert reason in skipped[name], (name, skipped)
    # the good trajectories were all used, and no command of the dataset breaks the rules
    import pandas as pd

    from mmintent.core.inputs import command_problem

    texts = pd.concat(pd.read_parquet(out / f"{s}.parquet") for s in ("train", "valid", "test"))
    assert texts["text"].map(command_problem).isna().all()


def test_an_unusable_alfred_folder_is_one_line_exit_2(tmp_path):
    folder = tmp_path / "alfred" / "valid_seen" / "pick_and_place_simple-x-None-y-1" / "t1"
    folder.mkdir(parents=True)
    os.mkfifo(folder / "traj_data.json")
    done = subprocess.run(
        [sys.executable, "-m", "mmintent", "prepare", "--alfred", str(tmp_path / "alfred"),
         "--out", str(tmp_path / "data"), "--quiet"],
        capture_output=True, text=True, timeout=120, preexec_fn=limited)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "no usable pick-and-place trajectories" in lines[0], lines
    assert not (tmp_path / "data").exists()
