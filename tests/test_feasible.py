"""Feasible intents: the decoder chooses among the intents the scene allows, and the true
label of an exact scene is always among them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mmintent.core.geometry import (
    COMMANDS,
    command_actions,
    command_holding,
    feasible_key,
    hands_intents,
    possible_intents,
)
from mmintent.core.errors import ModelError
from mmintent.core.intents import INTENTS, intent_name
from mmintent.models.classifier import IntentClassifier
from mmintent.evaluation.scope import ScoredRows, decisions
from mmintent.models.feasible import (
    INFEASIBLE_SCORE,
    feasible_mask,
    fits_hands,
    hands_share,
    restrict,
)
from mmintent.models.registry import PAPER_PRESET
from mmintent.scope.decisions import (
    ACT,
    ASK,
    FALLBACK_INTENT,
    STOP,
    Calibration,
    Thresholds,
    decide,
)
from mmintent.training.training import resolved_defaults, train

distance = st.floats(0.0, 8.0, allow_nan=False)
bearing = st.floats(0.0, 180.0, allow_nan=False)


def _scene(command: str, target_m: float, receptacle_m: float, between_m: float,
           bearing_deg: float) -> list[float]:
    """Scene features as ``scene_features`` gives them: a held target is at the agent."""
    return [0.0 if command_holding(command) else target_m, receptacle_m, between_m, bearing_deg]


@given(st.sampled_from(COMMANDS), distance, distance, distance, bearing)
def test_the_label_rules_intent_is_always_possible(command, target_m, receptacle_m, between_m,
                                                   bearing_deg):
    features = _scene(command, max(target_m, 1e-3), receptacle_m, between_m, bearing_deg)
    label = intent_name(command_actions(command, features))
    assert label in possible_intents(features)


@given(st.lists(st.tuples(st.booleans(), distance, distance, distance, bearing),
                min_size=1, max_size=40))
def test_the_mask_is_each_rows_possible_intents(scenes):
    features = np.array([[0.0 if held else max(t, 1e-3), r, b, a]
                         for held, t, r, b, a in scenes])
    mask = feasible_mask(features, INTENTS)
    for row, values in zip(mask, features):
        allowed = possible_intents(values)
        assert {intent for intent, on in zip(INTENTS, row) if on} == allowed
        assert allowed  # there is always something to do


def test_what_a_scene_rules_out():
    facing_within_reach = [0.3, 2.0, 1.8, 30.0]
    allowed = possible_intents(facing_within_reach)
    assert not any(i.startswith("RotateAgent") for i in allowed)  # it already faces it
    assert {"PickUpObject", "GoToLocation", "PickUpObject+GoToLocation+PutObject",
            "GoToLocation+PickUpObject"} <= allowed  # "go to the desk, pick up the pen" too
    out_of_reach = [2.0, 2.0, 1.8, 30.0]
    assert "PickUpObject" not in possible_intents(out_of_reach)  # it must go there first
    assert not any(i.startswith("RotateAgent") for i in possible_intents(out_of_reach))
    angled_within_reach = [0.3, 2.0, 1.8, 120.0]
    assert "PickUpObject" not in possible_intents(angled_within_reach)
    assert "RotateAgent+PickUpObject" in possible_intents(angled_within_reach)
    holding = [0.0, 3.0, 3.0, 10.0]
    assert possible_intents(holding) == {"GoToLocation", "GoToLocation+PutObject"}
    assert feasible_key(holding) == (True, "near_facing", "far", "recep_far")


def test_restrict_leaves_feasible_scores_and_a_missing_mask_alone():
    scores = np.arange(6, dtype=np.float32).reshape(2, 3)
    assert (restrict(scores.copy(), None) == scores).all()
    mask = np.array([[True, False, True], [False, True, True]])
    out = restrict(scores.copy(), mask)
    assert (out[mask] == scores[mask]).all() and (out[~mask] == INFEASIBLE_SCORE).all()


def test_dietm_defaults_choose_feasible_intents_and_the_paper_preset_does_not():
    assert resolved_defaults("diet-m", None)[1]["feasible_intents"] is True
    assert resolved_defaults("diet-m", PAPER_PRESET)[1]["feasible_intents"] is False


@pytest.fixture(scope="module")
def folders(tiny_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Two tiny DIET-Ms trained alike, one choosing feasible intents and one not."""
    made = []
    for feasible in (True, False):
        out = tmp_path_factory.mktemp(f"feasible_{feasible}")
        train("diet-m", tiny_data_dir, out, epochs=1, progress=False,
              overrides={"model": {"transformer_size": 32, "num_heads": 2,
                                   "feasible_intents": feasible}})
        made.append(out)
    return made[0], made[1]


def test_training_does_not_read_the_setting(folders):
    on, off = folders
    assert (on / "model.safetensors").read_bytes() == (off / "model.safetensors").read_bytes()


def test_predictions_are_feasible_and_the_same_on_both_paths(folders, tiny_frames):
    on = IntentClassifier.load(folders[0])
    off = IntentClassifier.load(folders[1])
    assert on.feasible_intents and not off.feasible_intents
    rng = np.random.default_rng(0)
    texts = list(tiny_frames["test"]["text"][:20])
    features = np.column_stack([rng.choice([0.0, 0.3, 2.0], 20), rng.uniform(0, 4, 20),
                                rng.uniform(0, 4, 20), rng.uniform(0, 180, 20)])
    batch = on.predict_batch(texts, features)
    unrestricted = off.predict_batch(texts, features)
    for text, values, mine, theirs in zip(texts, features, batch, unrestricted):
        allowed = possible_intents(values)
        assert mine.intent in allowed
        assert {intent for intent, _ in mine.ranking} == allowed  # only these are ranked
        assert sum(p for _, p in mine.ranking) == pytest.approx(1.0, abs=1e-5)
        one = on.predict(text, values)
        assert one.intent == mine.intent and one.confidence == pytest.approx(mine.confidence)
        assert [i for i, _ in one.ranking] == [i for i, _ in mine.ranking]
        best_allowed = max((p, intent) for intent, p in theirs.ranking if intent in allowed)
        if theirs.intent in allowed:  # the same answer where it already was feasible
            assert mine.intent == theirs.intent
        elif best_allowed[0] > 0.0:
            assert mine.intent == best_allowed[1]


def test_a_folder_written_before_the_setting_scores_every_intent(folders, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(folders[0], old)
    config = json.loads((old / "config.json").read_text())
    del config["model_config"]["feasible_intents"]
    (old / "config.json").write_text(json.dumps(config))
    assert not IntentClassifier.load(old).feasible_intents


def test_the_intents_that_fit_the_agents_hands():
    assert hands_intents(True) == {"GoToLocation", "PutObject", "RotateAgent+PutObject",
                                   "GoToLocation+PutObject"}
    assert hands_intents(False) == {i for i in INTENTS if "PickUpObject" in i} | {"GoToLocation"}
    fits = fits_hands(INTENTS, np.array([True, False]))
    assert {i for i, on in zip(INTENTS, fits[0]) if on} == hands_intents(True)
    assert {i for i, on in zip(INTENTS, fits[1]) if on} == hands_intents(False)


def test_hands_share_is_the_softmax_on_the_intents_that_fit():
    scores = np.full((2, len(INTENTS)), -30.0)
    scores[:, INTENTS.index("PickUpObject")] = 5.0
    scores[:, INTENTS.index("GoToLocation")] = 5.0 + np.log(1 / 9)  # a tenth of the mass
    share = hands_share(scores, np.array([True, False]), INTENTS)
    assert share[0] == pytest.approx(0.1, abs=1e-6)  # held: only the go fits
    assert share[1] == pytest.approx(1.0, abs=1e-6)


def test_a_reading_that_does_not_fit_the_hands_is_asked_about():
    thresholds = Thresholds(ask=0.5, refuse=0.9)
    held = decide("pick up the book", "GoToLocation", 0.99, None, 0.0, thresholds,
                  hands=0.01, held=True)
    assert (held.decision, held.intent) == (ASK, FALLBACK_INTENT)
    assert "already holds" in held.reason and held.confidence == pytest.approx(0.01)
    empty = decide("put it down", "GoToLocation", 0.99, None, 0.0, thresholds, hands=0.01)
    assert empty.decision == ASK and "holds nothing" in empty.reason
    fits = decide("pick up the book", "PickUpObject", 0.99, None, 0.0, thresholds, hands=0.9)
    assert fits.decision == ACT
    stop = decide("stop", "GoToLocation", 0.99, None, 0.0, thresholds, hands=0.0)
    assert stop.decision == STOP  # the stop rule first, whatever the hands


def test_the_scope_decisions_ask_where_the_hands_do_not_fit():
    scores = np.zeros((3, len(INTENTS)))
    scores[:, 0] = 10.0
    rows = ScoredRows(["a", "b", "c"], scores, None, np.zeros(3, dtype=bool), None,
                      np.array([0.01, 0.06, 0.5]))
    made, _ = decisions(rows, Calibration(), Thresholds(ask=0.1))
    assert list(made) == [ASK, ACT, ACT]


def test_the_bundled_model_asks_to_pick_up_what_it_holds():
    model = IntentClassifier.load()
    holding = [0.0, 2.5, 2.5, 36.9]  # the target in hand, the shelf 2.5 m away
    asked = model.predict("pick up the book", holding)
    assert asked.decision == ASK and "already holds" in asked.reason
    assert model.predict_batch(["pick up the book"], np.array([holding]))[0].decision == ASK
    assert model.predict("put the book on the shelf", holding).intent == "GoToLocation+PutObject"
    free = model.predict("pick up the book", [0.3, 2.5, 2.8, 20.0])
    assert (free.decision, free.intent) == (ACT, "PickUpObject")


@given(st.booleans(), distance, distance, distance, bearing, st.floats(0.0, 0.3),
       st.floats(0.0, 20.0), st.tuples(*[st.floats(-1.0, 1.0)] * 4))
def test_a_perception_error_keeps_every_scene_within_it(held, target_m, receptacle_m,
                                                        between_m, bearing_deg, error_m,
                                                        error_deg, shift):
    features = [0.0 if held else max(target_m, 1e-3), receptacle_m, between_m, bearing_deg]
    wide = possible_intents(features, error_m, error_deg)
    assert possible_intents(features) <= wide
    nearby = [0.0 if held else max(1e-3, features[0] + shift[0] * error_m),
              max(0.0, receptacle_m + shift[1] * error_m),
              max(0.0, between_m + shift[2] * error_m),
              min(180.0, max(0.0, bearing_deg + shift[3] * error_deg))]
    assert possible_intents(nearby) <= wide  # the true scene's label is never ruled out
    mask = feasible_mask(np.array([features]), INTENTS, error_m, error_deg)[0]
    assert {i for i, on in zip(INTENTS, mask) if on} == wide


def test_a_perception_error_opens_only_the_boundaries_within_it():
    at_boundary = [0.3, 2.0, 1.8, 59.4]
    assert not any(i.startswith("RotateAgent") for i in possible_intents(at_boundary))
    assert "RotateAgent+PickUpObject" in possible_intents(at_boundary, 0.0, 1.0)
    clear = [0.2, 2.0, 1.8, 20.0]
    assert possible_intents(clear, 0.05, 5.0) == possible_intents(clear)


def test_the_perception_error_is_a_checked_setting_of_the_folder(folders, tmp_path):
    folder = tmp_path / "noisy"
    shutil.copytree(folders[0], folder)
    config = json.loads((folder / "config.json").read_text())
    config["model_config"].update(position_error_m=0.05, heading_error_deg=5.0)
    (folder / "config.json").write_text(json.dumps(config))
    model = IntentClassifier.load(folder)
    assert model.perception_error == (0.05, 5.0)
    at_boundary = [0.3, 2.0, 1.8, 57.0]
    ranked = {i for i, _ in model.predict("pick up the book", at_boundary).ranking}
    assert ranked == possible_intents(at_boundary, 0.05, 5.0)
    config["model_config"]["position_error_m"] = -1.0
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(ModelError, match="position_error_m"):
        IntentClassifier.load(folder)
