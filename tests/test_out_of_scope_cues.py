"""ALFRED out-of-scope rows whose words read as an in-scope command: the cues, the column
``prepare`` writes, loading it, and what the detector's training and the figures do with it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from service_model import service_data_dir, service_model_dir
from test_out_of_scope import _with_heat_task

from mmintent.core.errors import DataError
from mmintent.data.dataset import prepare
from mmintent.data.out_of_scope import load_out_of_scope, split_file
from mmintent.data.out_of_scope_cues import (
    PLURAL, RECEPTACLE_AND_OBJECT, TWO_OBJECTS, cue_words, cues, reads_in_scope,
)
from mmintent.evaluation.calibrate import detector_inputs
from mmintent.evaluation.evaluate import load_evaluation_data
from mmintent.evaluation.scope import ScoredRows, scope_metrics
from mmintent.models.classifier import IntentClassifier
from mmintent.scope.decisions import Calibration, Thresholds
from mmintent.scope.detector import DetectorConfig



@pytest.mark.parametrize(("text", "kind"), [
    ("Microwave the potato and put it on the counter.", "heat"),
    ("Put a warm mug in the cabinet.", "heat"),
    ("put a chilled apple on the table", "cool"),
    ("Take the tomato out of the refrigerator.", "cool"),
    ("Rinse the cloth off in the sink.", "clean"),
    ("cut the bread into slices", "slice"),
    ("Slice the lettuce.", "slice"),
    ("Turn on the lamp.", "toggle"),
    ("examine the watch", "toggle"),
    ("Put both candles on the shelf.", "several"),
    ("Move two spoons to the drawer.", "several"),
    ("Move cell phones to the dresser.", PLURAL),
    ("Put bars of soap in the bathtub.", PLURAL),
    ("Put the salt and the pepper on the rack.", TWO_OBJECTS),
    ("Put the phone in the box.", RECEPTACLE_AND_OBJECT),
    ("Put the bowl with the apple on the table.", RECEPTACLE_AND_OBJECT),
])
def test_each_kind_of_cue(text, kind):
    assert kind in cues(text)
    assert not reads_in_scope(text)


@pytest.mark.parametrize("text", [
    "Put the cup in the sink.",
    "Pick up the alarm clock.",
    "Move the soap from the sink to the tub.",
    "Walk closer to the dishwasher.",
    "put the mug in the cabinet",
])
def test_commands_the_intents_express_read_in_scope(text):
    assert cues(text) == []
    assert reads_in_scope(text)


def test_words_match_whole_words_and_stems():
    # "cut" is a word of its own, "heat*" any word it begins; "lit" is not "little"
    assert "slice" not in cues("Put the cutlery in the drawer.")
    assert "heat" in cues("Put the heated apple on the table.")
    assert "toggle" not in cues("Put the little apple on the table.")
    assert "toggle" in cues("Turn it on, then walk away.")  # a phrase over tokens


def test_the_lexicon_file():
    words = cue_words()
    assert {"heat", "cool", "clean", "slice", "toggle", "several"} == set(words)
    assert all(patterns for patterns in words.values())


DESCS = ["Walk to the counter.", "Pick up the apple.", "Walk to the microwave.",
         "Heat the apple and take it out.", "Walk to the table.", "Put the apple down."]
# two annotations of one heating task: one says "heat", one's task description does not
ANNS = [{"task_desc": "Put a heated apple on the table.", "high_descs": DESCS,
         "assignment_id": "x"},
        {"task_desc": "Put the apple on the table.", "high_descs": DESCS, "assignment_id": "y"}]


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    alfred = _with_heat_task(tmp_path_factory.mktemp("alfred") / "json_2.1.0",
                             "trial_T20200101_000000_009998", ANNS)
    out = tmp_path_factory.mktemp("prepared")
    card = prepare(alfred, out, progress=False, out_of_scope=True)
    return out, card


def test_prepare_marks_the_rows(prepared):
    out, card = prepared
    rows = pd.concat(pd.read_parquet(out / split_file(s)) for s in ("train", "valid", "test"))
    trial = rows[rows["trial_id"] == "trial_T20200101_000000_009998"]
    flags = dict(zip(trial["text"], trial["reads_in_scope"]))
    assert flags == {"Heat the apple and take it out.": False,
                     "Put a heated apple on the table.": False,
                     "Put the apple on the table.": True}
    assert not rows.loc[rows["source"] == "written", "reads_in_scope"].any()
    split = trial["split"].iloc[0]
    counted = card.out_of_scope["splits"][split]["reads_in_scope"]
    assert counted.get("pick_heat_then_place_in_recep", 0) >= 1
    assert "read as an in-scope command" in (out / "datacard.md").read_text()


def test_load_reads_the_column_or_computes_it(prepared, tmp_path):
    out, _ = prepared
    path = out / split_file("train")
    loaded = load_out_of_scope(path)
    frame = pd.read_parquet(path)
    assert loaded.reads_in_scope.tolist() == frame["reads_in_scope"].tolist()
    assert loaded.counted().tolist() == (~frame["reads_in_scope"]).tolist()
    # a file written before the column: the same flags, from the texts
    older = tmp_path / split_file("train")
    frame.drop(columns=["reads_in_scope"]).to_parquet(older)
    assert load_out_of_scope(older).reads_in_scope.tolist() == loaded.reads_in_scope.tolist()
    bad = frame.assign(reads_in_scope=["yes"] + ["no"] * (len(frame) - 1))
    bad.to_parquet(older)
    with pytest.raises(DataError, match=r"column 'reads_in_scope', row 0: expected true or false"):
        load_out_of_scope(older)


def test_metrics_count_only_the_rows_that_count():
    rng = np.random.default_rng(0)
    in_scope = ScoredRows(["a"] * 200, rng.normal(size=(200, 16)), rng.uniform(0, 0.5, 200),
                          np.zeros(200, dtype=bool), np.zeros(200, dtype=np.int64))
    # 10 out-of-scope rows: 8 over the threshold, 7 refused and 1 that the stop rule takes
    # first; the 2 that read in scope were acted on
    scores = np.r_[np.full(8, 0.9), np.full(2, 0.1)]
    stopped = np.zeros(10, dtype=bool)
    stopped[0] = True
    oos = ScoredRows(["b"] * 10, rng.normal(size=(10, 16)), scores, stopped, None)
    counted = np.r_[np.ones(8, dtype=bool), np.zeros(2, dtype=bool)]
    categories = ["HeatObject"] * 8 + ["pick_heat_then_place_in_recep"] * 2
    m = scope_metrics(in_scope, oos, Calibration(), Thresholds(None, 0.8), ["alfred_step"] * 10,
                      categories, counted)
    assert m["out_of_scope_rows"] == 8 and m["out_of_scope_refused"] == 7 / 8
    assert m["out_of_scope_detected"] == 1.0 and m["out_of_scope_not_acted"] == 1.0
    assert m["out_of_scope_refused_all_rows"] == 0.7
    assert m["out_of_scope_reads_in_scope"] == {
        "rows": 2, "decisions": {"act": 2, "ask": 0, "refuse": 0, "stop": 0}}
    assert m["auroc"] == 1.0
    assert set(m["out_of_scope_by_category"]) == {"HeatObject"}
    every = scope_metrics(in_scope, oos, Calibration(), Thresholds(None, 0.8),
                          ["alfred_step"] * 10, categories)
    assert every["out_of_scope_refused"] == 0.7 and every["out_of_scope_rows"] == 10
    assert every["out_of_scope_detected"] == 0.8


def test_the_detector_is_not_trained_on_them(tmp_path_factory):
    model_dir, data_dir = service_model_dir(tmp_path_factory), service_data_dir(tmp_path_factory)
    classifier = IntentClassifier.load(model_dir)
    valid = load_evaluation_data(data_dir / "valid.parquet")
    train = load_out_of_scope(data_dir / split_file("train"))
    oos_valid = load_out_of_scope(data_dir / split_file("valid"))
    marked = np.zeros(len(train.texts), dtype=bool)
    marked[::3] = True
    train = dataclasses.replace(train, reads_in_scope=marked)
    config = DetectorConfig(object_substitution=0.0, spoken_copies=0.0)
    inputs = detector_inputs(classifier, data_dir, valid, train, oos_valid, config)
    positives = {t for t, y in zip(inputs["texts"], inputs["labels"]) if y == 1}
    kept = {t for t, m in zip(train.texts, marked) if not m}
    dropped = {t for t, m in zip(train.texts, marked) if m} - kept
    assert dropped and not positives & dropped
    assert kept - set(pd.read_parquet(data_dir / "train.parquet")["text"]) <= positives


def _rows_in_scenes():
    """1,000 in-scope rows in 20 scenes; one scene's rows score high (its commands describe
    another task), so how many rows a threshold refuses depends on whether it is drawn."""
    rng = np.random.default_rng(5)
    scenes = np.repeat([f"FloorPlan{k}" for k in range(20)], 50)
    detector = rng.uniform(0.0, 0.5, 1000)
    detector[scenes == "FloorPlan7"] = rng.uniform(0.6, 1.0, 50)
    rows = ScoredRows(["x"] * 1000, rng.normal(size=(1000, 16)) * 3, detector,
                      np.zeros(1000, dtype=bool), np.zeros(1000, dtype=np.int64))
    return rows, scenes


def test_thresholds_hold_when_the_environments_are_resampled():
    from mmintent.evaluation.calibrate import (
        CalibrationTargets, _environment_samples, choose_thresholds,
    )

    rows, scenes = _rows_in_scenes()
    plain = choose_thresholds(rows, Calibration(), CalibrationTargets(environments=0.0), scenes)
    assert plain == choose_thresholds(rows, Calibration(), CalibrationTargets())  # no scenes
    targets = CalibrationTargets(refuse_budget=0.02, ask_budget=0.01)
    robust = choose_thresholds(rows, Calibration(), targets, scenes)
    assert robust == choose_thresholds(rows, Calibration(), targets, scenes)  # seeded
    plain = choose_thresholds(rows, Calibration(), CalibrationTargets(
        refuse_budget=0.02, ask_budget=0.01, environments=0.0), scenes)
    assert robust.refuse > plain.refuse and robust.ask <= plain.ask
    # the refuse budget holds in at least 90 % of the resamples
    refused = rows.out_of_scope >= robust.refuse
    held = [refused[s].mean() <= 0.02 for s in _environment_samples(scenes, targets)]
    assert np.mean(held) >= 0.9
    # between two scores, never on one
    assert not np.isin([robust.refuse, robust.ask], rows.out_of_scope).any()
    with pytest.raises(Exception, match="resamples must be a whole number"):
        CalibrationTargets(resamples=0)
    with pytest.raises(Exception, match="environments must be a share"):
        CalibrationTargets(environments=1.5)
