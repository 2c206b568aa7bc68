"""``POST /parse/audio``: a spoken command and its scene in, the transcript and ``/parse``'s
answer for it out.

Two ways to send it:
- the WAV itself as the body (any Content-Type but multipart), with the scene's 4 features
  as the query parameter ``features=a,b,c,d`` or the scene as ``scene=<JSON>``;
- ``multipart/form-data`` with a file part ``audio`` and a text part ``scene`` (JSON) or
  ``features`` ("a,b,c,d" or a JSON list).

Where another reading of the recording (``Transcript.alternatives``) would not do what the
transcript's answer does, the answer is ``ask`` ("I am not sure I heard you ..."): see
``mmintent.speech.listen.hearing_doubt``.

Errors, in the service's error shape: 413 for a body over the byte limit, 415 for a body that
is not a 16 kHz mono 16-bit PCM WAV (the message says what it is instead and how to convert
it), 422 for an empty or too long recording, one with no recognisable word, or a missing or
bad scene, 503 when the service runs without speech recognition. Decoding runs in a worker
thread, so the event loop keeps answering other requests meanwhile.
"""

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field, ValidationError

from mmintent.core.errors import DataError, MmintentError
from mmintent.serving.messages import describe_errors, summarize_errors
from mmintent.serving.scene import Scene, parse_features
from mmintent.speech.audio import AudioError, parse_wav

AUDIO_PATH = "/parse/audio"


class Reading(BaseModel):
    transcript: str = Field(description="another reading of the recording, lower case")
    decision: str = Field(description="the decision its answer would take")
    intent: str = Field(description="the intent its answer would take")


class SpeechInfo(BaseModel):
    audio_seconds: float = Field(description="length of the recording")
    decode_seconds: float = Field(description="CPU time of the recogniser")
    real_time_factor: float = Field(description="decode_seconds / audio_seconds")
    language_model: str = Field(description="'domain' (built by build-lm) or 'general'")
    alternatives: list[Reading] = Field(
        description="the recogniser's other readings of the recording (one per frequency "
                    "warp that heard otherwise), each answered in the same scene; where one "
                    "would not do what the transcript's answer does, the decision is ask")


@dataclass(frozen=True)
class _Item:
    """What the micro-batcher's answer function reads of a request."""

    text: str
    scene: Scene | None
    features: tuple[float, ...] | None
    thresholds: None = None  # the model's own act / ask / refuse thresholds


class _Refused(Exception):
    def __init__(self, status: int, error: str, message: str, details: list | None = None):
        super().__init__(message)
        self.status, self.error, self.message, self.details = status, error, message, details


def _context(scene_text: str | None, features_text: str | None, where: str):
    """(scene, features) from the request's text fields; exactly one must be given."""
    if (scene_text is None) == (features_text is None):
        raise _Refused(422, "invalid_request",
                       f"give the scene (JSON) or the 4 scene features in the {where}, "
                       f"{'not both' if scene_text is not None else 'neither was given'}")
    if scene_text is not None:
        try:
            return Scene.model_validate_json(scene_text), None
        except ValidationError as fault:
            problems = fault.errors()
            if any(p.get("type") == "json_invalid" for p in problems):
                raise _Refused(422, "invalid_request",
                               f"scene: not valid JSON ({problems[0].get('msg')})") from None
            details = describe_errors(problems, skip_prefix=0, root="scene")
            raise _Refused(422, "invalid_request", summarize_errors(details), details) from None
    text = features_text.strip()
    try:
        values = json.loads(text) if text.startswith("[") else [
            float(part) for part in text.split(",")]
        return None, parse_features(values)
    except (ValueError, DataError) as fault:
        raise _Refused(422, "invalid_request",
                       f"features: expected 4 finite numbers 'a,b,c,d', got {text!r} "
                       f"({fault})") from None


async def _read_body(request: Any, max_bytes: int) -> bytes:
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > max_bytes:
            raise _Refused(413, "body_too_large", f"the request body is over {max_bytes} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


def audio_router(max_audio_seconds: float, max_audio_bytes: int, responses: dict):
    """The router of ``POST /parse/audio`` with these limits. It reads the app's state:
    ``recognizer`` (None without speech), ``batcher`` (the text path)."""
    from fastapi import APIRouter, Request
    from fastapi.responses import JSONResponse
    from starlette.concurrency import run_in_threadpool

    from mmintent.serving.contract import ParseResponse, error_response
    from mmintent.speech.listen import hear, spoken_answer

    class ParseAudioResponse(ParseResponse):
        """The answer for a spoken command: its transcript and /parse's fields for it."""

        transcript: str = Field(description="what the recogniser heard, lower case")
        speech: SpeechInfo

    router = APIRouter()
    body_limit = max_audio_bytes + 64 * 1024  # room for a multipart envelope and the scene

    @router.post(AUDIO_PATH, response_model=ParseAudioResponse, responses={
        **responses, 415: responses[422], 503: responses[422]},
        openapi_extra={"requestBody": {"required": True, "content": {
            "audio/wav": {"schema": {"type": "string", "format": "binary"}},
            "multipart/form-data": {"schema": {"type": "object", "required": ["audio"],
                                               "properties": {
                "audio": {"type": "string", "format": "binary"},
                "scene": {"type": "string", "description": "the scene as JSON"},
                "features": {"type": "string", "description": "a,b,c,d"}}}}}}})
    async def parse_audio(request: Request) -> Any:
        """Recognise a spoken command (16 kHz mono 16-bit WAV) offline, then predict its
        intent in the scene and plan it."""
        recognizer = request.app.state.recognizer
        try:
            if recognizer is None:
                raise _Refused(503, "speech_unavailable", request.app.state.speech_note)
            kind = request.headers.get("content-type", "")
            if kind.lower().startswith("multipart/"):
                wav, scene, features = await _multipart(request, body_limit)
            else:
                wav = await _read_body(request, body_limit)
                scene, features = _context(request.query_params.get("scene"),
                                           request.query_params.get("features"),
                                           "query parameters 'scene' or 'features'")
            try:
                audio = parse_wav(wav, "audio", max_seconds=max_audio_seconds,
                                  max_bytes=max_audio_bytes)
            except AudioError as fault:
                status = {"too_large": 413, "format": 415}.get(fault.kind, 422)
                code = {413: "body_too_large", 415: "unsupported_audio"}.get(status,
                                                                             "invalid_audio")
                raise _Refused(status, code, str(fault)) from None
            try:
                transcript = await run_in_threadpool(hear, recognizer, audio, "audio")
            except DataError as fault:
                raise _Refused(422, "no_speech", str(fault)) from None
        except _Refused as refused:
            return error_response(refused.status, refused.error, refused.message, refused.details or ())
        # the transcript and every other reading of the recording, answered in one call
        answers = await request.app.state.batcher.submit(
            [_Item(text, scene, features)
             for text in (transcript.text, *transcript.alternatives)])
        return JSONResponse(spoken_answer(transcript, answers[0], recognizer, answers[1:]))

    return router


async def _multipart(request: Any, body_limit: int):
    """(wav bytes, scene, features) of a multipart/form-data request."""
    from starlette.datastructures import UploadFile

    if int(request.headers.get("content-length") or 0) > body_limit:
        raise _Refused(413, "body_too_large", f"the request body is over {body_limit} bytes")
    try:
        form = await request.form(max_files=1, max_fields=4, max_part_size=body_limit)
    except AssertionError:  # python-multipart is missing: starlette asserts on it
        raise _Refused(415, "unsupported_audio", "multipart bodies need the python-multipart "
                       "package (mmintent[speech]); send the WAV as the body instead") from None
    except Exception as fault:  # starlette's MultiPartException and parser errors
        raise _Refused(400, "invalid_multipart", f"the multipart body cannot be read "
                       f"({fault})") from None
    audio = form.get("audio")
    if not isinstance(audio, UploadFile):
        raise _Refused(422, "invalid_request", "audio: missing; expected a file part named "
                       "'audio' holding the WAV")
    wav = await audio.read()

    def text(name: str) -> str | None:
        value = form.get(name)
        if value is not None and not isinstance(value, str):
            raise _Refused(422, "invalid_request", f"{name}: expected a text part, got a file")
        return value

    scene, features = _context(text("scene"), text("features"),
                               "multipart parts 'scene' or 'features'")
    return wav, scene, features


def load_recognizer(model_dir: str | Path, language_model: str | Path | None):
    """(recognizer or None, why there is none) for ``mmintent serve``: speech is on with
    ``--lm``'s language model, else the model folder's ``speech-lm/``, else the domain
    language model bundled with the package; off with ``--lm none``."""
    from mmintent.speech.listen import DEFAULT_LM_FOLDER, default_language_model

    if language_model is not None and str(language_model) == "none":
        return None, "this service was started with --lm none: no speech recognition"
    chosen = default_language_model(model_dir, language_model)
    if language_model is None and str(chosen) == "general":
        own = Path(model_dir) / DEFAULT_LM_FOLDER
        return None, (f"this service has no language model for speech: build one with "
                      f"`mmintent build-lm --data DATA_DIR --out {own}`, or start it with "
                      f"--lm general")
    try:
        import pocketsphinx  # noqa: F401
    except ImportError:
        if language_model is not None:
            raise MmintentError("--lm needs pocketsphinx: install mmintent[speech]") from None
        logging.getLogger("mmintent.server").warning(
            "pocketsphinx is not installed: /parse/audio is unavailable")
        return None, "speech recognition is not installed (pip install 'mmintent[speech]')"
    from mmintent.speech.recognizer import Recognizer, resolve_language_model

    return Recognizer(resolve_language_model(chosen)), ""
