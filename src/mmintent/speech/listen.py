"""From a recording to the plan: the transcript, then the same answer as for text.

``hear`` (recording -> transcript, refusing a recording with no words in it) and
``spoken_answer`` (the JSON of ``POST /parse/audio``: ``transcript``, ``speech`` and the
fields of ``/parse``) are shared by ``mmintent listen`` and the HTTP service, so the two
answer alike; the text part is ``mmintent.serving.predict``'s, unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mmintent.core.errors import DataError, MmintentError
from mmintent.speech.audio import Audio
from mmintent.speech.recognizer import Recognizer, Transcript, resolve_language_model

if TYPE_CHECKING:
    from mmintent.models.classifier import IntentClassifier
    from mmintent.serving.predict import Interpretation
    from mmintent.serving.scene import Scene

DEFAULT_LM_FOLDER = "speech-lm"  # a model folder's own language model, when it has one


def default_language_model(model_dir: str | Path, spec: str | Path | None) -> str | Path:
    """The language model to use: ``spec`` when given, else the model folder's
    ``speech-lm/`` (written there by ``mmintent build-lm --out MODEL_DIR/speech-lm``), else
    pocketsphinx's general model."""
    if spec is not None:
        return spec
    own = Path(model_dir) / DEFAULT_LM_FOLDER
    return own if own.is_dir() else "general"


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


@dataclass(frozen=True)
class Heard:
    """A recording heard and answered."""

    transcript: Transcript
    answer: Interpretation  # the text path's answer for the transcript
    recognizer: Recognizer
    classifier: IntentClassifier


def listen(
    model_dir: str | Path | None,
    wav: str | Path | None,
    mic: bool,
    seconds: float,
    scene: Scene | None,
    features: Sequence[float] | None,
    language_model: str | Path | None = None,
    max_seconds: float | None = None,
) -> Heard:
    """``mmintent listen``: the recording (``wav``, or ``seconds`` from the microphone)
    heard and answered in its scene by the model of ``model_dir`` (default: the bundled
    one). The recording is read and checked before any model loads; bad input raises a
    MmintentError naming what is wrong."""
    from mmintent.models.classifier import IntentClassifier
    from mmintent.serving.predict import interpret
    from mmintent.speech.audio import DEFAULT_MAX_SECONDS, read_wav

    if (wav is None) == (not mic):
        raise MmintentError("give exactly one of --wav FILE or --mic")
    if (scene is None) == (features is None):
        raise DataError("give exactly one of --scene FILE or --features")
    limit = DEFAULT_MAX_SECONDS if max_seconds is None else max_seconds
    if wav is not None:
        audio, source = read_wav(wav, max_seconds=limit), f"audio file {wav}"
    else:
        from mmintent.speech.capture import record

        audio, source = record(seconds), "the microphone recording"
    if model_dir is None:
        from mmintent.bundled import BUNDLED_DIR

        model_dir = BUNDLED_DIR
    classifier = IntentClassifier.load(model_dir)
    recognizer = Recognizer(resolve_language_model(default_language_model(model_dir,
                                                                          language_model)))
    transcript = hear(recognizer, audio, source)
    answer = interpret(classifier, transcript.text, scene=scene, features=features)
    return Heard(transcript, answer, recognizer, classifier)
