"""The perturbations: seeded, their rates respected, the labels untouched."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from mmintent.core import geometry
from mmintent.core.errors import DataError, MmintentError
from mmintent.core.intents import intent_name
from mmintent.data.perturbations import (
    ERROR_KINDS, FILLERS, SceneRows, SoundAlike, perceived_features, recogniser_errors,
    recogniser_form, recogniser_words,
)
from mmintent.data.sources.synthetic import write_synthetic_dataset

DICTIONARY = """\
to T UW1
two T UW1
too T UW1
mug M AH1 G
mud M AH1 D
bug B AH1 G
pick P IH1 K
pick(2) P IY1 K
peek P IY1 K
the DH AH0
book B UH1 K
desk D EH1 S K
walk W AO1 K
"""

TEXTS = [
    "Turn right and walk to the stove. Pick up the tea pot on the left side of the stove.",
    "Go to the desk, then pick up the mug!", "Put the book on the shelf.",
    "Walk forward two steps and turn left to face the counter top.",
] * 50


@pytest.fixture
def sound_alike(tmp_path) -> SoundAlike:
    path = tmp_path / "tiny.dict"
    path.write_text(DICTIONARY)
    return SoundAlike.read(path)


def test_recogniser_form_lower_case_without_punctuation():
    assert recogniser_form("Pick up the pen. Walk to the desk, then STOP!") == \
        "pick up the pen walk to the desk then stop"
    assert recogniser_form("Don't drop the  tea-pot") == "don't drop the tea pot"
    for text in TEXTS:
        form = recogniser_form(text)
        assert form == form.lower() and not any(c in form for c in ".,!?;:")


def test_sound_alike_homophones_first_then_one_phoneme_away(sound_alike):
    assert sound_alike.homophones("to") == ["too", "two"]
    assert sound_alike.alternatives("to") == ["too", "two"]
    assert sound_alike.homophones("pick") == ["peek"]  # through its second pronunciation
    assert sound_alike.homophones("mug") == []
    assert sound_alike.alternatives("mug") == ["bug", "mud"]
    assert sound_alike.alternatives("sofa") == []  # not in the dictionary


def test_sound_alike_refuses_an_empty_dictionary(tmp_path):
    path = tmp_path / "empty.dict"
    path.write_text("\n")
    with pytest.raises(DataError, match="empty.dict: no pronunciations"):
        SoundAlike.read(path)


def test_recogniser_errors_are_seeded(sound_alike):
    text = TEXTS[0]
    first = recogniser_errors(text, 0.2, seed=3, sound_alike=sound_alike)
    assert first == recogniser_errors(text, 0.2, seed=3, sound_alike=sound_alike)
    others = {recogniser_errors(text, 0.2, seed=s, sound_alike=sound_alike).text
              for s in range(10)}
    assert len(others) > 5


@pytest.mark.parametrize("rate", [0.05, 0.1, 0.2])
def test_recogniser_errors_respect_the_rate(rate, sound_alike):
    texts = [f"{t} {i}" for i, t in enumerate(TEXTS)]  # distinct texts, distinct seeds
    results = [recogniser_errors(t, rate, sound_alike=sound_alike) for t in texts]
    words = sum(r.words for r in results)
    errors = sum(sum(r.errors.values()) for r in results)
    assert words == sum(len(recogniser_words(t)) for t in texts)
    # stochastic rounding: the mean is rate * words, each text within one error of it
    assert abs(errors / words - rate) < 0.25 * rate
    for text, result in zip(texts, results):
        assert abs(sum(result.errors.values()) - rate * result.words) < 1
    kinds = {k for r in results for k, n in r.errors.items() if n}
    assert kinds == set(ERROR_KINDS)


def test_each_error_kind_does_what_it_says(sound_alike):
    text = "walk to the desk and pick up the mug"
    words = text.split()
    dropped = recogniser_errors(text, 0.5, kinds=("drop",), sound_alike=sound_alike)
    assert len(dropped.text.split()) == len(words) - dropped.errors["drop"]
    repeated = recogniser_errors(text, 0.5, kinds=("repeat",), sound_alike=sound_alike)
    assert len(repeated.text.split()) == len(words) + repeated.errors["repeat"]
    filled = recogniser_errors(text, 0.5, kinds=("filler",), sound_alike=sound_alike)
    remaining = filled.text
    for filler in sorted(FILLERS, key=len, reverse=True):
        remaining = remaining.replace(f"{filler} ", "")
    assert remaining == text and filled.errors["filler"] in (4, 5)  # 0.5 of 9 words
    swapped = recogniser_errors(text, 1.0, kinds=("sound_alike",), sound_alike=sound_alike)
    out = swapped.text.split()
    assert len(out) == len(words)
    for before, after in zip(words, out):
        alternatives = sound_alike.alternatives(before)
        assert (after in alternatives) if alternatives else (after == before)
    assert swapped.errors["sound_alike"] == sum(1 for w in words if sound_alike.alternatives(w))


def test_recogniser_errors_never_empty_a_text(sound_alike):
    result = recogniser_errors("Stop.", 1.0, kinds=("drop",), sound_alike=sound_alike)
    assert result.text == "stop stop"


def test_recogniser_errors_refuse_bad_settings():
    with pytest.raises(MmintentError, match="rate must be in"):
        recogniser_errors("go", 1.5)
    with pytest.raises(MmintentError, match="unknown error kind"):
        recogniser_errors("go", 0.1, kinds=("shout",))


def test_the_pocketsphinx_dictionary_gives_real_sound_alikes():
    pytest.importorskip("pocketsphinx")
    from mmintent.data.perturbations import default_sound_alike

    words = default_sound_alike()
    assert "two" in words.homophones("to")
    assert "mud" in words.near_homophones("mug")


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    folder = write_synthetic_dataset(tmp_path_factory.mktemp("perturbed"), (20, 1, 1), seed=5)
    return pd.read_parquet(folder / "train.parquet")


def test_scene_rows_give_the_stored_features(frame):
    scenes = SceneRows.from_frame(frame, "frame")
    np.testing.assert_allclose(scenes.features(), np.stack(frame["features"]), atol=1e-12)
    np.testing.assert_allclose(perceived_features(scenes, 0.0, 0.0), scenes.features())


@pytest.mark.parametrize("sigma_m, sigma_deg", [(0.05, 0.0), (0.2, 0.0), (0.0, 10.0)])
def test_perception_noise_is_seeded_and_has_its_sigma(frame, sigma_m, sigma_deg):
    scenes = SceneRows.from_frame(frame, "frame")
    noisy = scenes.jittered(sigma_m, sigma_deg, seed=1)
    again = scenes.jittered(sigma_m, sigma_deg, seed=1)
    np.testing.assert_array_equal(noisy.agent, again.agent)
    assert not np.array_equal(noisy.agent, scenes.jittered(sigma_m, sigma_deg, seed=2).agent) \
        or sigma_m == 0
    deltas = np.concatenate([(noisy.agent - scenes.agent).ravel(),
                             (noisy.target - scenes.target).ravel(),
                             (noisy.receptacle - scenes.receptacle).ravel()])
    assert abs(deltas.std() - sigma_m) <= 0.12 * sigma_m + 1e-12
    turn = (noisy.heading_deg - scenes.heading_deg + 180.0) % 360.0 - 180.0
    assert abs(turn.std() - sigma_deg) <= 0.12 * sigma_deg + 1e-9
    # a row's noise depends on its id, not on its position in the file
    reversed_rows = SceneRows.from_frame(frame.iloc[::-1], "frame").jittered(
        sigma_m, sigma_deg, seed=1)
    np.testing.assert_array_equal(reversed_rows.agent[::-1], noisy.agent)


def test_perception_noise_leaves_the_labels_of_the_true_scene(frame):
    """The perturbation changes only the features; the label of the true scene stays, and
    it is the label rule applied to the true positions."""
    scenes = SceneRows.from_frame(frame, "frame")
    noisy = perceived_features(scenes, 0.2, 10.0)
    assert not np.allclose(noisy, scenes.features())
    for command, true, intent in zip(frame["command"], scenes.features(), frame["intent"]):
        assert intent_name(geometry.command_actions(command, tuple(true))) == intent
    held = frame["holding"].to_numpy()
    assert np.all(noisy[held, 0] == 0.0)  # a held target stays in the hands


def test_scene_rows_name_missing_columns(frame):
    with pytest.raises(DataError, match="data.parquet: perception noise needs .*agent_x"):
        SceneRows.from_frame(frame.drop(columns=["agent_x"]), "data.parquet")
    bad = frame.copy()
    bad.loc[3, "target_z"] = math.nan
    with pytest.raises(DataError, match="row 3 .*finite"):
        SceneRows.from_frame(bad, "data.parquet")
