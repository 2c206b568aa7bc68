"""From a recording to the plan: the transcript, then the same answer as for text.

``hear`` (recording -> transcript, refusing a recording with no words in it) and
``spoken_answer`` (the JSON of ``POST /parse/audio``: ``transcript``, ``speech`` and the
fields of ``/parse``) are shared by ``mmintent listen`` and the HTTP service, so the two
answer alike; the text part is ``mmintent.serving.predict``'s, unchanged.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mmintent.core.errors import DataError, MmintentError
from mmintent.speech.audio import Audio
from mmintent.speech.recognizer import Recognizer, Transcript, resolve_language_model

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


def listen_command(
    model_dir: str | Path,
    wav: str | Path | None,
    mic: bool,
    seconds: float,
    scene_file: str | Path | None,
    features: str | None,
    language_model: str | Path | None = None,
    as_json: bool = False,
    max_seconds: float | None = None,
) -> int:
    """``mmintent listen``: print the transcript of the recording (``wav``, or ``seconds``
    from the microphone) and the intent and plan for it. Bad input raises a MmintentError
    naming what is wrong (the CLI prints it and exits 2); returns 0."""
    from mmintent.models.classifier import IntentClassifier
    from mmintent.serving.predict import interpret
    from mmintent.serving.scene import load_scene, parse_features_text
    from mmintent.speech.audio import DEFAULT_MAX_SECONDS, read_wav

    if (wav is None) == (not mic):
        raise MmintentError("give exactly one of --wav FILE or --mic")
    if (scene_file is None) == (features is None):
        raise DataError("give exactly one of --scene FILE or --features a,b,c,d")
    scene = load_scene(scene_file) if scene_file is not None else None
    values = parse_features_text(features) if features is not None else None
    limit = DEFAULT_MAX_SECONDS if max_seconds is None else max_seconds
    if wav is not None:
        audio, source = read_wav(wav, max_seconds=limit), f"audio file {wav}"
    else:
        from mmintent.speech.capture import record

        audio, source = record(seconds), "the microphone recording"
    classifier = IntentClassifier.load(model_dir)
    recognizer = Recognizer(resolve_language_model(default_language_model(model_dir,
                                                                          language_model)))
    transcript = hear(recognizer, audio, source)
    answer = interpret(classifier, transcript.text, scene=scene, features=values)
    if as_json:
        print(json.dumps(spoken_answer(transcript, answer.to_dict(), recognizer), indent=2))
    else:
        print(f"transcript: {transcript.text}")
        print(answer.render())
        print(f"speech:     {transcript.audio_seconds:.1f} s of audio decoded in "
              f"{transcript.decode_seconds:.2f} s (real-time factor "
              f"{transcript.real_time_factor:.2f}), {recognizer.name} language model")
        print(f"model:      {classifier.name} ({model_dir})")
    return 0
