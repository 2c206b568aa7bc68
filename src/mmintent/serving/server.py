"""The HTTP service: a trained model behind FastAPI, loaded once at start-up.

Endpoints (OpenAPI at ``/docs``):
- ``POST /parse``: ``{"text", "scene"}`` or ``{"text", "features"}`` -> the intent, its
  ranking (Rasa ``/model/parse`` shape) and the plan (``mmintent.serving.predict.Interpretation``);
- ``POST /parse/batch``: ``{"items": [...]}`` -> ``{"results": [...]}``, in order;
- ``POST /parse/audio``: a spoken command (WAV) and its scene -> the transcript and the
  ``/parse`` answer for it (``mmintent.serving.speech_api``);
- ``GET /health``, ``GET /version``.

Concurrent requests share model calls (``mmintent.serving.microbatching``); the model runs in one worker
thread with one torch thread (``serve``), so the event loop keeps reading requests meanwhile.
Single commands are scheduled before batches, which run in bounded chunks taking turns, so a
command never waits behind a bulk job; batch items in flight are capped (503 with Retry-After
over the cap; docs/service.md).

Bad input never reaches the model and never gets a guess: 422 with a message naming the
field (missing, wrong type, NaN or infinite, empty text, text or batch over its limit,
features of the wrong length), 400 for a body that is not JSON, 413 for an oversized body,
503 for a batch over the cap of batch items in flight. No exception leaves a traceback in a response. The request and response models are in
``mmintent.serving.contract``, the ASGI wrappers and the offline ``/docs`` in
``mmintent.serving.asgi``; valid ``/parse`` and ``/parse/batch`` bodies are answered by
``mmintent.serving.direct`` without FastAPI's routing (the same answers; every error is
still the routes').

No ``from __future__ import annotations`` here: FastAPI reads the endpoint annotations, and
the request models are built per app (their limits are settings).
"""

import gc
import logging
import os
import time
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from mmintent import __version__
from mmintent.core.errors import DataError, MmintentError
from mmintent.core.inputs import MAX_TEXT_CHARS
from mmintent.models.classifier import IntentClassifier
from mmintent.serving.asgi import InternalErrors, JsonBodies, add_offline_docs
from mmintent.serving.contract import (BatchResponse, ErrorResponse, HealthResponse,
                                       ParseResponse, VersionResponse, error_response,
                                       request_models)
from mmintent.serving.direct import DirectRoutes
from mmintent.serving.microbatching import MicroBatcher, Overloaded
from mmintent.serving.predict import interpret_batch
from mmintent.serving.messages import describe_errors, summarize_errors
from mmintent.serving.scene import DEFAULT_MAX_OBJECTS
from mmintent.serving.speech_api import load_recognizer

LOG = logging.getLogger("mmintent.server")

DEFAULT_MAX_TEXT_CHARS = MAX_TEXT_CHARS
DEFAULT_MAX_BATCH = 64
DEFAULT_TORCH_THREADS = 1
# The work of one model call at most, in characters: its item count times its longest text
# plus ITEM_CHARS (the fixed work of an item, spaCy's and the plan's, is worth ~40 characters
# of text). A call holds one 1,000-character command (DIET-M on one core: ~25 ms for a new
# one) or 21 short ones (~20 ms), so a single command never waits for the model much longer
# than that (mmintent.serving.microbatching). Two long commands a call (2,500) cost a single
# command's median 30-45 ms under a flood of long batches instead of 20 ms, for no throughput
# gain measured (benchmarks/bench_memory.py, docs/service.md).
CALL_CHARS = 1_200
ITEM_CHARS = 40
DEFAULT_MAX_BATCH_ITEMS_IN_FLIGHT = 512  # batch items admitted and not yet answered
DEFAULT_MAX_AUDIO_SECONDS = 60.0
DEFAULT_MAX_AUDIO_BYTES = 4 * 1024 * 1024


def _config_summary(config: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in config.items() if isinstance(v, (str, int, float, bool)) or v is None}


def create_app(
    model_dir: str | Path | None = None,
    max_text_chars: int = DEFAULT_MAX_TEXT_CHARS,
    max_batch: int = DEFAULT_MAX_BATCH,
    classifier: Any = None,
    max_objects: int = DEFAULT_MAX_OBJECTS,
    recognizer: Any = None,
    speech_note: str = "this service runs without speech recognition",
    max_audio_seconds: float = DEFAULT_MAX_AUDIO_SECONDS,
    max_audio_bytes: int = DEFAULT_MAX_AUDIO_BYTES,
    max_batch_items_in_flight: int = DEFAULT_MAX_BATCH_ITEMS_IN_FLIGHT,
    direct: bool = True,
):
    """The FastAPI app serving the model in ``model_dir`` (None: the bundled model), loaded
    in the lifespan handler
    (``classifier`` skips the load when the caller has already loaded it). A model that
    cannot be loaded makes start-up fail with its ModelError. ``recognizer``
    (``mmintent.speech.recognizer.Recognizer``) answers ``/parse/audio``; without it that
    endpoint answers 503 with ``speech_note``. ``/parse/batch`` answers 503 with a Retry-After
    header when its items would take the batch items in flight over
    ``max_batch_items_in_flight``. With ``direct`` (the default), valid ``/parse`` and
    ``/parse/batch`` bodies are answered without FastAPI's routing
    (``mmintent.serving.direct``: the same answers, and every error still the routes');
    without it, every request goes through the routes."""
    from fastapi import FastAPI, Request
    from fastapi.exceptions import RequestValidationError
    from fastapi.responses import JSONResponse
    from starlette.exceptions import HTTPException

    check_limits(max_text_chars, max_batch, max_objects, max_batch_items_in_flight)
    model_dir = bundled_or(model_dir)
    ParseRequest, BatchRequest = request_models(max_text_chars, max_batch, max_objects)
    # room for every item at its longest text (JSON escapes take up to 6 bytes a character)
    # and its largest room (an object takes up to ~250 bytes)
    max_body_bytes = 16_384 + max_batch * (6 * max_text_chars + 4096 + 256 * max_objects)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        model = classifier
        if model is None:
            model = IntentClassifier.load(model_dir)
            model.load_batch_path()  # requests are answered in batches: torch, spaCy load now

        def answer(items: list[Any]) -> list[dict[str, Any]]:
            answers = interpret_batch(
                model, [item.text for item in items], [item.scene for item in items],
                [item.features for item in items],
                [(None, None) if item.thresholds is None
                 else (item.thresholds.ask, item.thresholds.refuse) for item in items])
            return [a.to_dict() for a in answers]

        app.state.classifier = model
        app.state.recognizer = recognizer
        app.state.speech_note = speech_note
        # each call's work is bounded (and with it the working memory): see CALL_CHARS
        app.state.batcher = MicroBatcher(
            answer, max_items=max(max_batch, DEFAULT_MAX_BATCH),
            size=lambda item: len(item.text) + ITEM_CHARS, max_call_size=CALL_CHARS,
            max_bulk_items=max_batch_items_in_flight)
        app.state.started = time.monotonic()
        await app.state.batcher.start()
        # The start-up heap (torch, FastAPI, the model) lives as long as the service; frozen,
        # the collector stops walking it, which otherwise pauses every request for ~80 ms at
        # each full collection.
        gc.collect()
        gc.freeze()
        LOG.info("loaded %s model from %s", model.name, model_dir)
        try:
            yield
        finally:
            await app.state.batcher.stop()
            gc.unfreeze()

    app = FastAPI(
        title="mmintent",
        version=__version__,
        description="A spoken command plus the scene in, the intent and the plan out.",
        lifespan=lifespan,
        docs_url=None,  # served below from the installed Swagger UI files, not from a CDN
        redoc_url=None,
    )
    # the answers of a validated /parse and /parse/batch body, for the routes below and the
    # direct route alike
    async def answer_one(body: Any) -> Any:
        answers = await app.state.batcher.submit([body])
        return JSONResponse(answers[0])

    async def answer_batch(body: Any) -> Any:
        answers = await app.state.batcher.submit(list(body.items), bulk=True)
        return JSONResponse({"results": answers})

    if direct:  # innermost: its own errors still become InternalErrors' 500
        app.add_middleware(DirectRoutes, routes={
            "/parse": (ParseRequest, with_error_answers(answer_one)),
            "/parse/batch": (BatchRequest, with_error_answers(answer_batch))})
    app.add_middleware(InternalErrors)
    app.add_middleware(JsonBodies, max_body_bytes=max_body_bytes)
    add_offline_docs(app)

    errors = {422: {"model": ErrorResponse}, 400: {"model": ErrorResponse},
              413: {"model": ErrorResponse}}

    @app.post("/parse", response_model=ParseResponse, responses=errors)
    async def parse(body: ParseRequest) -> Any:
        """Predict the intent of one command in its scene and plan it."""
        return await answer_one(body)

    overloaded = {503: {"model": ErrorResponse, "description": (
        f"over {max_batch_items_in_flight} batch items in flight: retry after the seconds of "
        "the Retry-After header"), "headers": {"Retry-After": {
            "description": "seconds to wait before retrying", "schema": {"type": "integer"}}}}}

    @app.post("/parse/batch", response_model=BatchResponse,
              responses={**errors, **overloaded})
    async def parse_batch(body: BatchRequest) -> Any:
        """Predict and plan up to ``max_batch`` commands. They run in bounded chunks that
        take turns with single commands and other batches, so a batch never holds up a
        single command."""
        return await answer_batch(body)

    from mmintent.serving.speech_api import audio_router

    app.include_router(audio_router(max_audio_seconds, max_audio_bytes, errors))

    @app.head("/health", include_in_schema=False)
    @app.get("/health", response_model=HealthResponse)
    async def health(request: Request) -> Any:
        """Liveness: the model is loaded and the service answers."""
        state = request.app.state
        return {"status": "ok", "model": state.classifier.name, "pid": os.getpid(),
                "uptime_s": round(time.monotonic() - state.started, 3),
                "answered": state.batcher.items, "model_calls": state.batcher.calls,
                "batch_items_in_flight": state.batcher.bulk_items_in_flight}

    @app.get("/version", response_model=VersionResponse)
    async def version(request: Request) -> Any:
        """The package version and the served model."""
        model = request.app.state.classifier
        return {
            "package": "mmintent",
            "version": __version__,
            "model": {"name": model.name, "uses_scene": bool(model.uses_scene),
                      "directory": model_dir.name, "config": _config_summary(model.config),
                      "answer_path": model.answer.runtime if model.answer is not None
                      else "torch"},
            "speech": (request.app.state.recognizer.describe()
                       if request.app.state.recognizer is not None else None),
        }

    @app.exception_handler(RequestValidationError)
    async def invalid_request(request: Request, exc: RequestValidationError):
        problems = exc.errors()
        for problem in problems:
            if problem.get("type") == "json_invalid":
                reason = (problem.get("ctx") or {}).get("error", "JSON decode error")
                loc = problem.get("loc", ())
                where = f" (character {loc[1]})" if len(loc) > 1 else ""
                return error_response(400, "invalid_json",
                              f"the request body is not valid JSON: {reason}{where}")
            if tuple(problem.get("loc", ())) == ("body",) and problem.get("type") == "missing":
                return error_response(400, "invalid_json",
                              "the request body is empty: expected a JSON object")
        details = describe_errors(problems, skip_prefix=1, root="body")
        return error_response(422, "invalid_request", summarize_errors(details), details)

    @app.exception_handler(HTTPException)
    async def http_error(request: Request, exc: HTTPException):
        from fastapi.responses import JSONResponse

        if exc.status_code == 413:
            return error_response(413, "body_too_large",
                          f"the request body is over {max_body_bytes} bytes")
        if exc.status_code == 400:  # FastAPI could not parse the body
            return error_response(400, "invalid_json",
                          "the request body could not be read as JSON (nested too deeply, a "
                          "number too long, or not JSON)")
        return JSONResponse(status_code=exc.status_code, headers=exc.headers,
                            content={"error": "http_error", "message": str(exc.detail),
                                     "details": []})

    @app.exception_handler(DataError)
    async def data_error(request: Request, exc: DataError):
        return data_error_response(exc)

    @app.exception_handler(Overloaded)
    async def overloaded_error(request: Request, exc: Overloaded):
        return overloaded_response(exc)

    return app


def with_error_answers(answer: Any) -> Any:
    """``answer`` (async, of a validated body) with the answers the app's exception handlers
    give after validation: 422 for a ``DataError``, 503 for ``Overloaded``."""
    async def answered(body: Any) -> Any:
        try:
            return await answer(body)
        except DataError as exc:
            return data_error_response(exc)
        except Overloaded as exc:
            return overloaded_response(exc)
    return answered


def data_error_response(exc: DataError) -> Any:
    """The 422 of a request the model refused after validation."""
    return error_response(422, "invalid_request", str(exc))


def overloaded_response(exc: Overloaded) -> Any:
    """The 503 of a batch over the cap of batch items in flight, with its Retry-After."""
    response = error_response(503, "overloaded", str(exc))
    response.headers["Retry-After"] = str(exc.retry_after_s)
    return response


def return_freed_memory() -> None:
    """Have glibc's allocator give large freed blocks back to the system at once. Its default
    threshold for that grows with every large block freed, so the tensors of long commands
    end up in a heap that never shrinks: a flood of 1,000-character commands left a DIET-M
    server ~250 MiB larger without this (benchmarks/bench_memory.py). Nothing on other C
    libraries."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        if libc is not None and hasattr(libc, "mallopt"):
            libc.mallopt(-3, 256 * 1024)  # M_MMAP_THRESHOLD: blocks over 256 kB are mmap'ed
    except OSError:
        pass


def check_limits(max_text_chars: int, max_batch: int,
                 max_objects: int = DEFAULT_MAX_OBJECTS,
                 max_batch_items_in_flight: int = DEFAULT_MAX_BATCH_ITEMS_IN_FLIGHT) -> None:
    """Refuse limits that are not positive integers, and a cap of batch items in flight
    below one batch."""
    for name, value in (("max_text_chars", max_text_chars), ("max_batch", max_batch),
                        ("max_objects", max_objects),
                        ("max_batch_items_in_flight", max_batch_items_in_flight)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise MmintentError(f"{name} must be a positive integer, got {value!r}")
    if max_batch_items_in_flight < max_batch:
        raise MmintentError(f"max_batch_items_in_flight ({max_batch_items_in_flight}) must be "
                            f"at least max_batch ({max_batch}): one whole batch")


def check_listen(host: str, port: int) -> None:
    """Fail fast, with a clear message, when ``host:port`` cannot be listened on: a probe
    socket is bound there and closed again (``mmintent.serving.workers.listening_socket``)."""
    from mmintent.serving.workers import listening_socket

    listening_socket(host, port).close()


def bundled_or(model_dir: str | Path | None) -> Path:
    """``model_dir``, or the folder of the bundled model when it is None."""
    from mmintent.bundled import BUNDLED_DIR

    return BUNDLED_DIR if model_dir is None else Path(model_dir)


def serve(
    model_dir: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8000,
    max_text_chars: int = DEFAULT_MAX_TEXT_CHARS,
    max_batch: int = DEFAULT_MAX_BATCH,
    torch_threads: int = DEFAULT_TORCH_THREADS,
    max_objects: int = DEFAULT_MAX_OBJECTS,
    language_model: str | Path | None = None,
    max_audio_seconds: float = DEFAULT_MAX_AUDIO_SECONDS,
    max_batch_items_in_flight: int = DEFAULT_MAX_BATCH_ITEMS_IN_FLIGHT,
    workers: int = 1,
) -> int:
    """``mmintent serve``: load the model (default: the bundled one; a missing or damaged
    model directory raises
    ModelError before anything listens), then serve it with uvicorn until interrupted.

    ``torch_threads`` is the process's torch intra-op thread count: one request is far too
    small to gain from several threads, and on a busy machine their spinning costs several
    times the work itself (DIET-M: ~4 ms a request with 1 thread, ~19 ms with 2 on 2 busy
    cores). NumPy's BLAS (the answer path's) gets one thread too
    (``mmintent.models.answer.single_blas_thread``).

    ``language_model`` is that of ``/parse/audio``: a folder from ``build-lm``, "general",
    or "none" (no speech); by default the model folder's ``speech-lm/``, and no speech when
    it has none. Without pocketsphinx installed, the service starts without speech unless
    ``language_model`` asked for it.

    ``workers`` above 1 forks that many copies of the loaded service onto one listening
    socket (``mmintent.serving.workers``), for a machine with as many cores to spare; the
    return value is the exit code."""
    import torch
    import uvicorn

    from mmintent.models.answer import single_blas_thread
    from mmintent.serving.workers import Supervisor, check_workers, listening_sockets

    check_limits(max_text_chars, max_batch, max_objects, max_batch_items_in_flight)
    check_workers(workers)
    if torch_threads < 1:
        raise MmintentError(f"torch_threads must be a positive integer, got {torch_threads!r}")
    torch.set_num_threads(torch_threads)
    single_blas_thread()  # the answer path's NumPy: one command is far too small for more
    return_freed_memory()
    model_dir = bundled_or(model_dir)
    if not (isinstance(max_audio_seconds, (int, float)) and 0 < max_audio_seconds <= 600):
        raise MmintentError(f"--max-audio-seconds must be in (0, 600], got {max_audio_seconds!r}")
    classifier = IntentClassifier.load(model_dir)
    classifier.load_batch_path()  # a missing spaCy package stops serve here, not per request
    recognizer, speech_note = load_recognizer(model_dir, language_model)
    socks = []  # with workers, one listening socket each, bound before the fork
    if workers == 1:
        check_listen(host, port)
    else:
        socks = listening_sockets(host, port, workers)
        port = socks[0].getsockname()[1]
    # 16-bit mono at 16 kHz, plus room for the WAV's header and metadata chunks
    max_audio_bytes = int(max_audio_seconds * 32_000) + 64 * 1024
    app = create_app(model_dir, max_text_chars=max_text_chars, max_batch=max_batch,
                     classifier=classifier, max_objects=max_objects,
                     recognizer=recognizer, speech_note=speech_note,
                     max_audio_seconds=float(max_audio_seconds),
                     max_audio_bytes=max_audio_bytes,
                     max_batch_items_in_flight=max_batch_items_in_flight)
    speech = (f"speech with the {recognizer.name} language model" if recognizer is not None
              else "no speech: see /parse/audio")
    processes = f"; {workers} worker processes" if socks else ""
    print(f"mmintent: serving the {classifier.name} model of {model_dir} on "
          f"http://{host}:{port} ({speech}{processes}; API docs at /docs)", flush=True)
    if not socks:
        uvicorn.run(app, host=host, port=port, log_level="info", access_log=False)
        return 0
    try:
        return Supervisor(app, socks).run()
    finally:
        for sock in socks:
            sock.close()

