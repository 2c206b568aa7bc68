"""Entities, grounding and plans measured in real rooms, on the fixture build."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from service_model import service_model_dir

from mmintent.cli import main
from mmintent.core.errors import DataError
from mmintent.data.dataset import prepare
from mmintent.data.rooms import read_rooms
from mmintent.evaluation.grounding import evaluate_grounding, evaluate_in_rooms

ROOT = Path(__file__).parent / "fixtures" / "alfred" / "json_2.1.0"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("rooms_eval")
    prepare(ROOT, out, progress=False)
    rows = pd.concat([pd.read_parquet(out / f"{s}.parquet") for s in ("train", "valid", "test")])
    return out, rows, read_rooms(out / "rooms.parquet")


def test_figures_count_what_they_say(built):
    _, rows, rooms = built
    figures = evaluate_grounding(rows, rooms)
    target = figures["entities"]["target"]
    assert target["support"] == sum(1 for e in rows["entities"] for x in e
                                    if x["entity"] == "target")
    assert 0 < target["f1"] <= 1
    grounding = figures["grounding"]["target"]
    one = grounding["one_of_type_cues"]
    assert one["right"] + one["wrong"] + one["ask"] == one["rows"] > 0
    # the fixture rooms hold one object of each type: names right are objects right
    assert "several_of_type_cues" not in grounding
    assert one["accuracy"] == pytest.approx(grounding["type_accuracy"])
    assert "end_to_end" not in figures


def test_cli_evaluate_with_rooms(built, tmp_path_factory, capsys):
    out, _, _ = built
    model_dir = service_model_dir(tmp_path_factory)
    eval_dir = tmp_path_factory.mktemp("eval")
    assert main(["evaluate", "--model", str(model_dir), "--data", str(out / "train.parquet"),
                 "--rooms", str(out / "rooms.parquet"), "--out", str(eval_dir)]) == 0
    printed = capsys.readouterr().out
    assert "in real rooms" in printed and "end to end" in printed
    figures = json.loads((eval_dir / "grounding.json").read_text())
    end = figures["end_to_end"]
    assert 0 <= end["plan_accuracy"] <= end["intent_accuracy"] <= 1
    assert end["plan_accuracy"] + end["plan_ask"] + end["plan_wrong"] == pytest.approx(1.0)
    # every object a plan acts on is one the words name (or the held one): the words' bound
    assert end["plan_accuracy"] <= end["words_name_plan"] <= 1
    assert "the words name every object of the plan in" in printed


@pytest.mark.parametrize("intent, holding, named, expected", [
    ("PickUpObject", False, {"Mug"}, True),
    ("PickUpObject", False, {"Cup", "SinkBasin"}, False),  # the mug is never named
    ("GoToLocation", False, {"CounterTop"}, True),  # going to the mug by its origin
    ("GoToLocation", False, {"SinkBasin"}, False),  # "walk to the sink" for the counter
    ("PutObject", True, {"Cabinet"}, True),  # the held mug needs no name
    ("PutObject", False, {"Cabinet"}, False),
    ("GoToLocation+PutObject", True, {"Cabinet"}, True),
    ("GoToLocation+PutObject", True, {"CounterTop"}, False),  # a counter is no cabinet
])
def test_words_name_plan(intent, holding, named, expected):
    from mmintent.evaluation.grounding import words_name_plan

    assert words_name_plan(intent, holding, named, "Mug", "Cabinet", "CounterTop") is expected


def test_rows_and_rooms_must_fit(built, tmp_path):
    out, rows, _ = built
    plain = tmp_path / "plain.parquet"
    rows[["text", "features", "intent"]].to_parquet(plain)
    with pytest.raises(DataError, match="missing column"):
        evaluate_in_rooms(None, plain, out / "rooms.parquet")
    other = tmp_path / "other.parquet"
    rows.assign(trial_id="trial_X").to_parquet(other)
    with pytest.raises(DataError, match="no room for trial 'trial_X'"):
        evaluate_in_rooms(None, other, out / "rooms.parquet")
