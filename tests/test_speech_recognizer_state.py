"""The recogniser holds no state from one recording to the next: a recording's transcript is
the same whatever was decoded before it (a noisy request never changes the next one's)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from speech_model import needs_speech

BUNDLED_LM = Path(__file__).resolve().parent.parent / "src" / "mmintent" / "bundled" / "speech-lm"


@needs_speech
def test_a_transcript_does_not_depend_on_the_recordings_before_it():
    from mmintent.speech.audio import parse_wav, wav_bytes
    from mmintent.speech.recognizer import Recognizer, resolve_language_model
    from mmintent.speech.synthesis import Voice, from_samples, samples, sox, speak

    clean = speak("Pick up the spray bottle on the cabinet. Turn around, bring the bottle to "
                  "the toilet.", Voice("en-us+f1", 155))
    narrow = parse_wav(sox(wav_bytes(clean.pcm), ["sinc", "300-3400"]))  # a phone's band
    values = samples(clean)
    rms = np.sqrt((values ** 2).mean())
    noise = np.random.default_rng(0).normal(0.0, rms / np.sqrt(10.0), values.size)  # 10 dB
    noisy = from_samples(values + noise)
    language_model = resolve_language_model(BUNDLED_LM)
    fresh = Recognizer(language_model)
    expected = [fresh.transcribe(narrow).text, fresh.transcribe(clean).text]
    used = Recognizer(language_model)
    for _ in range(3):
        used.transcribe(noisy)
    assert [used.transcribe(narrow).text, used.transcribe(clean).text] == expected
