"""The everyday-phrasing set: the written commands, placed by the dataset's rules."""

from __future__ import annotations

import pandas as pd
import pytest

from mmintent.core import geometry
from mmintent.core.errors import DataError
from mmintent.data.everyday import (
    EVERYDAY_SETS, HOLDING_CONDITIONS, NOT_HOLDING_CONDITIONS, everyday_frame, read_commands,
    resolve_set, write_everyday,
)
from mmintent.core.intents import intent_name
from mmintent.data.perturbations import SceneRows
from mmintent.data.rows import read_labelled_rows


def test_the_set_has_several_commands_of_every_type():
    commands = read_commands()
    assert len(commands) >= 200
    for command_type in geometry.COMMANDS:
        assert sum(c.command == command_type for c in commands) >= 15
    assert len({c.text for c in commands}) >= 195
    texts = " ".join(c.text for c in commands)
    for phrase in ("bring me", "grab", "toss it", "please", " and ", " then ", " it "):
        assert phrase in texts


def test_every_command_in_every_condition_with_exact_labels():
    commands = read_commands()
    frame = everyday_frame(commands)
    expected = sum(len(HOLDING_CONDITIONS if geometry.command_holding(c.command)
                       else NOT_HOLDING_CONDITIONS) for c in commands)
    assert len(frame) == expected
    features = SceneRows.from_frame(frame, "everyday").features()
    for row, recomputed in zip(frame.itertuples(), features):
        assert list(recomputed) == pytest.approx(list(row.features), abs=1e-12)
        assert row.intent == intent_name(geometry.command_actions(row.command, row.features))
    # all three conditions of the next object occur for each command type
    for command_type, group in frame.groupby("command"):
        pres = {c.split("+")[0] for c in group["condition"]}
        assert pres == {"near_facing", "near_angled", "far"}, command_type
    assert frame["intent"].nunique() == 16


def test_seeded(tmp_path):
    first = everyday_frame(seed=1)
    pd.testing.assert_frame_equal(first, everyday_frame(seed=1))
    assert not first["features"].equals(everyday_frame(seed=2)["features"])


def test_written_like_the_test_split(tmp_path):
    path = write_everyday(tmp_path / "everyday.parquet")
    data = read_labelled_rows(path)
    assert len(data.texts) == len(everyday_frame())
    test_like = pd.read_parquet(path)
    assert list(test_like.columns)[:5] == ["id", "split", "scene", "trial_id", "ann_idx"]


def test_a_malformed_commands_file_names_its_line(tmp_path):
    bad = tmp_path / "commands.tsv"
    bad.write_text("command\ttarget_type\treceptacle_type\ttext\nP\tMug\tSink\tgrab it\n"
                   "X\tMug\tSink\tgrab it\n")
    with pytest.raises(DataError, match=r"commands.tsv: line 3: command type 'X'"):
        read_commands(bad)
    bad.write_text("command\ttarget_type\treceptacle_type\ttext\nP\tMug\tgrab it\n")
    with pytest.raises(DataError, match="line 2: expected 4 non-empty"):
        read_commands(bad)
    with pytest.raises(DataError, match="expected a file name ending in .parquet"):
        write_everyday(tmp_path / "everyday.csv")


def test_the_development_set_is_its_own_writing():
    dev, test = read_commands(set_name="dev"), read_commands(set_name="test")
    assert len(dev) >= 200
    for command_type in geometry.COMMANDS:
        assert sum(c.command == command_type for c in dev) >= 15
    assert not {c.text for c in dev} & {c.text for c in test}  # no line shared
    assert not {c.target_type for c in dev} & {c.target_type for c in test}  # other objects
    frame = everyday_frame(dev)
    assert len(frame) >= 1000 and frame["intent"].nunique() == 16
    assert read_commands() == test  # the test set stays the default


def test_a_set_by_name_or_file(tmp_path):
    commands, name = resolve_set("dev")
    assert name == "everyday dev" and commands == read_commands(set_name="dev")
    assert resolve_set("test")[1] == "everyday"
    own = tmp_path / "mine.tsv"
    own.write_text("command\ttarget_type\treceptacle_type\ttext\nP\tMug\tSink\tgrab the mug\n")
    commands, name = resolve_set(str(own))
    assert name == "everyday mine.tsv" and [c.text for c in commands] == ["grab the mug"]
    with pytest.raises(DataError, match="unknown everyday set 'train'"):
        read_commands(set_name="train")
    with pytest.raises(DataError, match="everyday set 'valid': expected one of test, dev"):
        resolve_set("valid")
    assert set(EVERYDAY_SETS) == {"test", "dev"}
    path = write_everyday(tmp_path / "dev.parquet", set_name="dev")
    assert len(pd.read_parquet(path)) == len(everyday_frame(read_commands(set_name="dev")))
