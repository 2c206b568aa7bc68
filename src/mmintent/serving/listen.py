"""``mmintent listen``: a recording (a WAV file or the microphone) heard offline and answered
in its scene like text, by the same ``interpret`` as ``predict`` and the service."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from mmintent.core.errors import DataError, MmintentError
from mmintent.scope.decisions import ASK
from mmintent.speech.listen import default_language_model, hear, hearing_doubt
from mmintent.speech.recognizer import Recognizer, Transcript, resolve_language_model

if TYPE_CHECKING:
    from mmintent.models.classifier import IntentClassifier
    from mmintent.serving.predict import Interpretation
    from mmintent.serving.scene import Scene


@dataclass(frozen=True)
class Heard:
    """A recording heard and answered."""

    transcript: Transcript
    answer: Interpretation  # the text path's answer for the transcript (asked again where
    # another reading of the recording would do otherwise: ``hearing_doubt``)
    recognizer: Recognizer
    classifier: IntentClassifier
    alternatives: tuple[Interpretation, ...] = ()  # the answers for transcript.alternatives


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
    others = tuple(interpret(classifier, text, scene=scene, features=features)
                   for text in transcript.alternatives)
    doubt = hearing_doubt(answer.to_dict(), list(zip(transcript.alternatives,
                                                     (other.to_dict() for other in others))))
    if doubt:  # another reading would do otherwise: ask, as /parse/audio does
        answer = replace(answer, grounding_decision=ASK, grounding_reason=doubt,
                         plan=replace(answer.plan, actions=(), grounded=False))
    return Heard(transcript, answer, recognizer, classifier, others)
