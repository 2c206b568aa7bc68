"""From a recording to the answer's speech part: the transcript and how it was heard.

``hear`` (recording -> transcript, refusing a recording with no words in it) and
``spoken_answer`` (the JSON of ``POST /parse/audio``: ``transcript``, ``speech`` and the
fields of ``/parse``) are shared by ``mmintent listen`` (``mmintent.serving.listen``) and the
HTTP service, so the two answer alike; the text part is ``mmintent.serving.predict``'s,
unchanged. This package sits below ``serving`` and imports only ``core``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mmintent.core.errors import DataError
from mmintent.speech.audio import Audio
from mmintent.speech.recognizer import Recognizer, Transcript

DEFAULT_LM_FOLDER = "speech-lm"  # a model folder's own language model, when it has one


def default_language_model(model_dir: str | Path, spec: str | Path | None) -> str | Path:
    """The language model to use: ``spec`` when given, else the model folder's
    ``speech-lm/`` (written there by ``mmintent build-lm --out MODEL_DIR/speech-lm``), else
    the domain language model bundled with the package (built from the ALFRED train split),
    else pocketsphinx's general model (a package built without the bundled one)."""
    if spec is not None:
        return spec
    own = Path(model_dir) / DEFAULT_LM_FOLDER
    if own.is_dir():
        return own
    from mmintent.bundled import SPEECH_LM_DIR

    return SPEECH_LM_DIR if SPEECH_LM_DIR.is_dir() else "general"


def hear(recognizer: Recognizer, audio: Audio, source: str) -> Transcript:
    """The transcript of a recording; a recording with no recognisable word is refused."""
    transcript = recognizer.transcribe(audio)
    if not transcript.text:
        raise DataError(f"{source}: no words recognised in {audio.seconds:.1f} s of audio "
                        f"(silence, noise, or speech too quiet)")
    return transcript


def spoken_answer(transcript: Transcript, answer: dict[str, Any],
                  recognizer: Recognizer) -> dict[str, Any]:
    """``/parse/audio``'s JSON: the transcript, how it was heard, and ``/parse``'s answer for
    the transcript (whose ``text`` is the transcript)."""
    return {
        "transcript": transcript.text,
        "speech": {"audio_seconds": round(transcript.audio_seconds, 3),
                   "decode_seconds": round(transcript.decode_seconds, 3),
                   "real_time_factor": round(transcript.real_time_factor, 3),
                   "language_model": recognizer.name},
        **answer,
    }
