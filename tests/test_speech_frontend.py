"""The recogniser's front end: a quiet speaker brought up, a steady noise taken out, and the
usual recording left exactly as it was."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from mmintent.speech.frontend import estimated_snr_db, normalise_level, reduce_noise
from mmintent.speech.recognizer import DecoderSettings, front_end

RATE = 16000


def tone_bursts(seconds=4.0, level=3000.0):
    """Half a second of a 300 Hz tone every second, digital silence between."""
    t = np.arange(int(RATE * seconds)) / RATE
    return t, np.where((t % 1.0) < 0.5, level * np.sin(2 * np.pi * 300 * t), 0.0)


def test_noise_reduction_takes_out_a_steady_noise_and_keeps_the_speech():
    t, clean = tone_bursts()
    noisy = clean + np.random.default_rng(0).normal(0, 300, t.size)
    assert 10 < estimated_snr_db(noisy) < 25 and estimated_snr_db(clean) == float("inf")
    out = reduce_noise(noisy, 2.0, max_snr_db=30.0)
    assert out.shape == noisy.shape
    gaps, tones = (t % 1.0) > 0.6, (t % 1.0) < 0.4
    assert np.sqrt((out[gaps] ** 2).mean()) < 0.6 * np.sqrt((noisy[gaps] ** 2).mean())
    assert np.sqrt(((out - clean)[tones] ** 2).mean()) < np.sqrt(((noisy - clean)[tones] ** 2)
                                                                   .mean())
    assert np.array_equal(out, reduce_noise(noisy, 2.0, max_snr_db=30.0))  # deterministic
    # above the SNR limit, and with strength 0, the samples come back as they were
    assert reduce_noise(noisy, 2.0, max_snr_db=5.0) is noisy
    assert reduce_noise(clean, 2.0, max_snr_db=30.0) is clean
    assert reduce_noise(noisy, 0.0, max_snr_db=30.0) is noisy


def test_level_brings_a_quiet_recording_up_never_down_and_never_clips():
    t, clean = tone_bursts(level=300.0)
    louder = normalise_level(clean, -20.0)
    tone_rms = np.sqrt((louder[(t % 1.0) < 0.5] ** 2).mean())
    assert abs(tone_rms - 32768 * 10 ** (-20 / 20)) < 0.05 * tone_rms  # the loud frames at -20
    _, loud = tone_bursts(level=20000.0)
    assert normalise_level(loud, -20.0) is loud
    spiky = clean.copy()
    spiky[100] = 30000.0  # one click: the gain stops where it would clip
    assert np.abs(normalise_level(spiky, -10.0)).max() <= 32767.0


def test_the_front_end_leaves_a_usual_recording_alone():
    # speech at a working level between digital silences: nothing to bring up or take out
    _, loud = tone_bursts(level=8000.0)
    pcm = np.round(loud).astype("<i2").tobytes()
    assert front_end(pcm, DecoderSettings()) is pcm
    # a quiet one is brought up; with both settings off nothing is touched
    _, quiet = tone_bursts(level=300.0)
    pcm = np.round(quiet).astype("<i2").tobytes()
    raised = front_end(pcm, DecoderSettings())
    assert raised != pcm and len(raised) == len(pcm)
    assert front_end(pcm, replace(DecoderSettings(), level_dbfs=0.0, denoise=0.0)) is pcm
