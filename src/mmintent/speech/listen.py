"""From a recording to the answer's speech part: the transcript and how it was heard.

``hear`` (recording -> transcript, refusing a recording with no words in it) and
``spoken_answer`` (the JSON of ``POST /parse/audio``: ``transcript``, ``speech`` and the
fields of ``/parse``, asked again by ``hearing_doubt`` where another reading of the recording
would do otherwise) are shared by ``mmintent listen`` (``mmintent.serving.listen``) and the
HTTP service, so the two answer alike; the text part is ``mmintent.serving.predict``'s,
unchanged. This package sits below ``serving`` and imports only ``core`` (and the decision
names of ``scope.decisions``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mmintent.core.errors import DataError
from mmintent.scope.decisions import ACT, ASK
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


def _what_it_does(answer: dict[str, Any]) -> tuple:
    """What acting on an answer would do: its decision, intent and steps (on the room's
    objects, in a room)."""
    return answer["decision"], answer["intent"]["name"], answer["actions"]


def hearing_doubt(answer: dict[str, Any],
                  alternatives: Sequence[tuple[str, dict[str, Any]]]) -> str:
    """Why an answer the model would act on must be asked again ('' when it need not): the
    first other reading of the same recording (``Transcript.alternatives``, with its own
    answer in the same scene) whose answer would not do the same (another decision, intent,
    or object of the room). Each answer is a ``/parse`` answer (``Interpretation.to_dict``).

    A recognition error that changes what the robot would do is the costly one; the warps'
    readings disagree on it far more often than on a command heard right
    (``docs/speech.md``, "Asking again")."""
    if answer["decision"] != ACT:
        return ""
    for text, other in alternatives:
        if _what_it_does(other) != _what_it_does(answer):
            return (f'I am not sure I heard you: it also sounded like "{text}"; please say '
                    f'it again')
    return ""


def asked_again(answer: dict[str, Any], reason: str) -> dict[str, Any]:
    """The answer as an ``ask`` for ``reason`` (from ``hearing_doubt``), without its steps."""
    return {**answer, "decision": ASK, "reason": reason, "actions": [], "plan": "",
            "grounded": False}


def spoken_answer(transcript: Transcript, answer: dict[str, Any], recognizer: Recognizer,
                  alternatives: Sequence[dict[str, Any]] = ()) -> dict[str, Any]:
    """``/parse/audio``'s JSON: the transcript, how it was heard, and ``/parse``'s answer for
    the transcript (whose ``text`` is the transcript), asked again where another reading of
    the recording (``alternatives``: the answers for ``transcript.alternatives``, in order)
    would not do the same."""
    readings = list(zip(transcript.alternatives, alternatives))
    doubt = hearing_doubt(answer, readings)
    return {
        "transcript": transcript.text,
        "speech": {"audio_seconds": round(transcript.audio_seconds, 3),
                   "decode_seconds": round(transcript.decode_seconds, 3),
                   "real_time_factor": round(transcript.real_time_factor, 3),
                   "language_model": recognizer.name,
                   "alternatives": [{"transcript": text, "decision": other["decision"],
                                     "intent": other["intent"]["name"]}
                                    for text, other in readings]},
        **(asked_again(answer, doubt) if doubt else answer),
    }
