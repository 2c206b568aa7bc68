"""The audio test set: espeak-ng speech, the recording-like variants, the manifest; and the
recogniser's seeded noise floor."""

import hashlib

import numpy as np
import pandas as pd
import pytest
from speech_model import needs_speech

from mmintent.core.errors import DataError
from mmintent.speech.audio import read_wav
from mmintent.speech.recognizer import raise_noise_floor
from mmintent.speech.synthesis import VARIANTS, Voice, degrade, samples, speak
from mmintent.speech.testset import build_audio_testset, read_manifest

pytestmark = needs_speech


@pytest.fixture(scope="module")
def spoken():
    return speak("Pick up the red apple.", Voice("en-us", 160))


def test_speak_is_16k_mono_and_deterministic(spoken):
    assert spoken.sample_rate == 16000 and 0.8 < spoken.seconds < 3.0
    assert np.abs(samples(spoken)).max() == pytest.approx(10 ** (-3 / 20), abs=0.01)
    assert speak("Pick up the red apple.", Voice("en-us", 160)) == spoken
    assert speak("Pick up the red apple.", Voice("en-us", 120)).seconds > spoken.seconds


@pytest.mark.parametrize("kind", list(VARIANTS))
def test_variants(spoken, kind):
    made = degrade(spoken, kind, seed=1)
    assert made.sample_rate == 16000 and made.pcm != spoken.pcm
    assert degrade(spoken, kind, seed=1) == made  # the same seed, the same samples
    if kind == "slower":
        assert made.seconds == pytest.approx(spoken.seconds / 0.8, rel=0.05)
    if kind == "far-quiet":
        ratio = np.abs(samples(made)).max() / np.abs(samples(spoken)).max()
        assert ratio == pytest.approx(0.1, rel=0.05)
    if kind.startswith("noise"):
        assert made.seconds == spoken.seconds
        assert degrade(spoken, kind, seed=2) != made
    with pytest.raises(ValueError, match="unknown variant"):
        degrade(spoken, "underwater", seed=1)


def test_the_noise_floor_is_seeded_and_only_raised(spoken):
    once = raise_noise_floor(spoken.pcm, 128.0)
    assert once == raise_noise_floor(spoken.pcm, 128.0) and once != spoken.pcm
    before = np.frombuffer(spoken.pcm, "<i2").astype(float)
    after = np.frombuffer(once, "<i2").astype(float)
    assert (after - before).std() == pytest.approx(52.0, rel=0.1)  # espeak-ng's floor is ~0
    assert raise_noise_floor(spoken.pcm, 0.0) == spoken.pcm
    # a recording already as noisy as the floor (a microphone's) is not changed
    noisy = np.clip(before + np.random.default_rng(0).normal(0, 80, before.size), -32768, 32767)
    noisy_pcm = np.round(noisy).astype("<i2").tobytes()
    assert raise_noise_floor(noisy_pcm, 128.0) == noisy_pcm


def test_build_a_small_test_set(tmp_path):
    texts = ["Pick up the book.", "Walk to the desk.", "Put the mug on the shelf.", "..."]
    frame = pd.DataFrame({"id": ["a", "b", "c", "d", "e"],
                          "text": texts + ["Pick up the book."]})
    frame.to_parquet(tmp_path / "test.parquet")
    made = build_audio_testset(tmp_path / "test.parquet", tmp_path / "set", commands=3,
                               variants=2, voices=("en-us", "en-us+f2"), rates=(150,))
    assert [r.variant for r in made] == ["clean"] * 3 + list(VARIANTS)[:2]
    assert read_manifest(tmp_path / "set") == made
    book = next(r for r in made if r.text == "Pick up the book.")
    assert book.row_ids == ("a", "e") and book.reference == "pick up the book"
    for recording in made:
        audio = read_wav(tmp_path / "set" / recording.file)
        assert audio.seconds == pytest.approx(recording.seconds, abs=0.001)
    digest = {r.id: hashlib.sha256((tmp_path / "set" / r.file).read_bytes()).hexdigest()
              for r in made}
    build_audio_testset(tmp_path / "test.parquet", tmp_path / "again", commands=3,
                        variants=2, voices=("en-us", "en-us+f2"), rates=(150,))
    assert digest == {r.id: hashlib.sha256((tmp_path / "again" / r.file).read_bytes())
                      .hexdigest() for r in read_manifest(tmp_path / "again")}
    with pytest.raises(DataError, match="3 distinct commands, 4 were asked for"):
        build_audio_testset(tmp_path / "test.parquet", tmp_path / "x", commands=4)
