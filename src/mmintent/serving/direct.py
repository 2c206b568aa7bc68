"""The direct route of ``POST /parse`` and ``POST /parse/batch``: a well-formed body is read,
validated and answered without FastAPI's routing, dependency solving and request objects.

FastAPI's route for a JSON body (Starlette's request, the dependency solver, the
exception-handler and exit-stack layers) costs more than validating a room of 50 objects
does, a fifth to a third of the event loop's CPU a request; the loop shares the interpreter's
lock with the model's thread, so under load its time is the model's lost (measured with
benchmarks/bench_serve.py: docs/service.md, "Where a request's CPU goes"). This wrapper does
exactly what the routes do for a body that is valid, with the same request models and the
same decoding: ``json.loads`` of the body, then the pydantic model's ``model_validate`` (what
FastAPI runs on a JSON body), the same call into the batcher, the same ``JSONResponse``.

Anything else goes to the FastAPI app unchanged, its body replayed message by message: a
body that is not JSON or not an object, that fails validation, another path or method. So
every 400, 413 and 422 is the app's own, with its messages and field names, and the
OpenAPI document is still generated from the routes. The exceptions that the app's
handlers turn into answers after validation (``DataError`` -> 422, ``Overloaded`` -> 503)
are answered here by the same functions; any other exception goes up to ``InternalErrors``
(``mmintent.serving.asgi``) as the route's would.
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable
from typing import Any

from pydantic import BaseModel

# an answer for a validated request, or the error answer of one of the app's own handlers
Answer = Callable[[Any], Awaitable[Any]]


class DirectRoutes:
    """ASGI wrapper answering valid POST bodies of ``routes`` (path -> (request model, async
    answer of the validated request returning a Response)) directly; see the module.
    ``answered`` and ``passed`` count the requests of those routes answered here and handed
    to the app."""

    def __init__(self, app: Any, routes: dict[str, tuple[type[BaseModel], Answer]]) -> None:
        self.app = app
        self.routes = routes
        self.answered = 0
        self.passed = 0

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        route = self.routes.get(scope["path"]) if scope["type"] == "http" \
            and scope["method"] == "POST" else None
        if route is None:
            await self.app(scope, receive, send)
            return
        messages: list[dict] = []
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request" or not message.get("more_body", False):
                break
        request = _validated(route[0], messages)
        if request is None:  # the app answers it, with its own error
            self.passed += 1
            await self.app(scope, _replay(messages, receive), send)
            return
        self.answered += 1
        response = await route[1](request)
        await response(scope, receive, send)


def _validated(model: type[BaseModel], messages: list[dict]) -> BaseModel | None:
    """The body of ``messages`` validated as ``model``, or None where the app must answer (a
    disconnect, an empty body, not JSON, not valid)."""
    if any(message["type"] != "http.request" for message in messages):
        return None
    body = b"".join(message.get("body", b"") for message in messages)
    if not body:
        return None
    try:
        data = json.loads(body)  # as Starlette's Request.json(), which FastAPI calls
        if not isinstance(data, dict):
            return None
        return model.model_validate(data)
    except Exception:  # noqa: BLE001 - not JSON (or nested too deeply), not valid: the app's
        return None


def _replay(messages: list[dict], receive: Any) -> Callable[[], Awaitable[dict]]:
    """A receive that gives ``messages`` again, in order, then waits on ``receive``."""
    pending = list(messages)

    async def replayed() -> dict:
        if pending:
            return pending.pop(0)
        return await receive()

    return replayed
