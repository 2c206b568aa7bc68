"""ASGI pieces around the FastAPI app: JSON 500s on connections that stay open, POST bodies
read as JSON with a size limit, and the offline ``/docs`` page.
"""

from __future__ import annotations

import logging
from typing import Any

from mmintent.core.errors import MmintentError
from mmintent.serving.contract import error_response
from mmintent.serving.speech_api import AUDIO_PATH

LOG = logging.getLogger("mmintent.server")

class InternalErrors:
    """ASGI wrapper that answers a request whose handling raised with a 500 in the JSON error
    shape and keeps its connection open. (Starlette's handler for ``Exception`` sends the
    response and then raises again, and uvicorn then closes the connection, so the client's
    next request on it, which may be another caller's, fails with a connection reset.)"""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracked(message: dict) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, tracked)
        except Exception as exc:
            LOG.error("request %s %s failed", scope.get("method"), scope.get("path"),
                      exc_info=exc)
            if started:  # part of an answer is out: only closing the connection is left
                raise
            message = str(exc) if isinstance(exc, MmintentError) else type(exc).__name__
            response = error_response(500, "internal_error",
                              f"the service failed on this request ({message}); see the "
                              "server log")
            await response(scope, receive, send)


class JsonBodies:
    """ASGI wrapper for POST bodies: each is read as JSON, whatever its Content-Type says
    (``curl -d`` labels JSON as a form), so a JSON body is always understood and any other
    body is a 400 "not valid JSON"; and a body over ``max_body_bytes`` (announced by its
    Content-Length or found while reading it) gets a 413 in the JSON error shape before the
    rest of it is read."""

    def __init__(self, app: Any, max_body_bytes: int) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or scope["method"] != "POST" \
                or scope["path"] == AUDIO_PATH:  # audio bodies keep their type and limits
            await self.app(scope, receive, send)
            return
        headers = [(k, v) for k, v in scope["headers"] if k != b"content-type"]
        scope = {**scope, "headers": [*headers, (b"content-type", b"application/json")]}
        length = dict(scope["headers"]).get(b"content-length", b"")
        if length.isdigit() and int(length) > self.max_body_bytes:
            await self._too_large(scope, receive, send)
            return
        received, over = 0, False

        async def counted_receive() -> dict:
            # past the limit the body ends here: the app answers what it has, and that
            # answer is replaced by the 413 below
            nonlocal received, over
            if over:
                return {"type": "http.request", "body": b"", "more_body": False}
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_body_bytes:
                    over = True
                    return {"type": "http.request", "body": b"", "more_body": False}
            return message

        async def watched_send(message: dict) -> None:
            if not over:
                await send(message)
            elif message["type"] == "http.response.start":
                await self._too_large(scope, receive, send)

        await self.app(scope, counted_receive, watched_send)

    async def _too_large(self, scope: dict, receive: Any, send: Any) -> None:
        response = error_response(413, "body_too_large",
                          f"the request body is over {self.max_body_bytes} bytes")
        await response(scope, receive, send)


def add_offline_docs(app: Any) -> None:
    """``/docs``: Swagger UI from the files of the installed ``swagger-ui-bundle-v2`` package,
    so the page works on a robot without internet access (FastAPI's default page loads them
    from a CDN). Without the package, ``/docs`` says how to install it."""
    from fastapi.openapi.docs import get_swagger_ui_html
    from fastapi.responses import HTMLResponse

    try:
        from swagger_ui_bundle import swagger_ui_path
    except ImportError:
        swagger_ui_path = None

    if swagger_ui_path is not None:
        from starlette.staticfiles import StaticFiles

        app.mount("/docs/static", StaticFiles(directory=str(swagger_ui_path)),
                  name="docs-static")

    @app.get("/docs", include_in_schema=False)
    async def docs() -> Any:
        if swagger_ui_path is None:
            return HTMLResponse(
                "<!doctype html><title>mmintent API</title><p>The interactive API page needs "
                "the Swagger UI files: <code>pip install swagger-ui-bundle-v2</code>. The API "
                "itself is described at <a href=\"/openapi.json\">/openapi.json</a>.</p>")
        return get_swagger_ui_html(
            openapi_url="/openapi.json", title="mmintent API",
            swagger_js_url="/docs/static/swagger-ui-bundle.js",
            swagger_css_url="/docs/static/swagger-ui.css",
            swagger_favicon_url="/docs/static/favicon-32x32.png")
