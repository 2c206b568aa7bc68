"""The direct route of /parse and /parse/batch (``mmintent.serving.direct``), over real HTTP:
two in-process servers of one trained model, one answering valid bodies directly and one
sending every request through FastAPI's routes, give byte for byte the same answers and the
same errors, and the direct one really answers the valid bodies itself."""

import json
from pathlib import Path

import httpx
import pytest
from service_model import (
    ANGLED,
    FACING,
    FAR,
    ThreadServer,
    same_answer,
    service_model_dir,
)
from test_server import BAD_REQUESTS

from mmintent.core.errors import DataError
from mmintent.models.classifier import IntentClassifier
from mmintent.serving.direct import DirectRoutes
from mmintent.serving.server import create_app

ROOM = json.loads((Path(__file__).resolve().parents[1] / "docs" / "examples"
                   / "room.json").read_text())
KEYS = "Pick up the keys that are behind the white vase, on the black end table."


class PoisonText:
    """The real model, refusing the text "poison" with a DataError after validation (as
    the model refuses what validation cannot see)."""

    def __init__(self, model):
        self.model = model

    def __getattr__(self, name):
        return getattr(self.model, name)

    def predict_batch(self, texts, features, **options):
        if "poison" in texts:
            raise DataError("text: the model cannot read 'poison'")
        return self.model.predict_batch(texts, features, **options)


@pytest.fixture(scope="module")
def servers(tmp_path_factory):
    """(direct URL, routes URL, the direct app's DirectRoutes)."""
    model_dir = service_model_dir(tmp_path_factory)
    model = PoisonText(IntentClassifier.load(model_dir))
    direct_app = create_app(model_dir, classifier=model, max_objects=60)
    routes_app = create_app(model_dir, classifier=model, max_objects=60, direct=False)
    with ThreadServer(direct_app) as direct, ThreadServer(routes_app) as routes:
        layer = direct_app.middleware_stack
        while not isinstance(layer, DirectRoutes):
            layer = layer.app
        assert not _has_direct(routes_app)
        yield direct, routes, layer


def _has_direct(app) -> bool:
    layer = app.middleware_stack
    while layer is not None:
        if isinstance(layer, DirectRoutes):
            return True
        layer = getattr(layer, "app", None)
    return False


def both(servers, path: str, content: bytes, headers=None) -> tuple[httpx.Response, ...]:
    headers = headers or {"content-type": "application/json"}
    return tuple(httpx.post(base + path, content=content, headers=headers, timeout=60)
                 for base in servers[:2])


def same(direct: httpx.Response, routes: httpx.Response) -> None:
    assert direct.status_code == routes.status_code, (direct.text, routes.text)
    assert direct.content == routes.content
    for header in ("content-type", "content-length", "retry-after"):
        assert direct.headers.get(header) == routes.headers.get(header)


VALID = [
    {"text": "pick up the book", "scene": FACING},
    {"text": "put the book on the shelf", "scene": ANGLED, "thresholds": {"ask": 0.2}},
    {"text": "walk to the shelf", "features": [0.3, 2.0, 2.0, 100.0]},
    {"text": KEYS, "scene": ROOM},
    {"text": "put the keys on the sofa", "scene": {**ROOM, "holding": "KeyChain_2"}},
    {"text": "pick up the apple", "scene": ROOM},  # ask: no Apple in the room
]


def test_valid_bodies_are_answered_directly_with_the_routes_answers(servers):
    before = servers[2].answered
    for body in VALID:
        direct, routes = both(servers, "/parse", json.dumps(body).encode())
        assert direct.status_code == 200
        same(direct, routes)
    batch = json.dumps({"items": VALID}).encode()
    direct, routes = both(servers, "/parse/batch", batch)
    assert direct.status_code == 200 and len(direct.json()["results"]) == len(VALID)
    same(direct, routes)
    # a batch answers as its items alone (to float32 rounding: test_server.py)
    assert all(same_answer(result, httpx.post(servers[0] + "/parse", json=body).json())
               for result, body in zip(direct.json()["results"], VALID))
    assert servers[2].answered - before == len(VALID) + 1 + len(VALID)


def test_a_body_in_several_chunks_is_answered_directly(servers):
    body = json.dumps({"text": KEYS, "scene": ROOM}).encode()
    before = servers[2].answered

    def chunks():
        for start in range(0, len(body), 700):
            yield body[start:start + 700]

    direct = httpx.post(servers[0] + "/parse", content=chunks(),
                        headers={"content-type": "application/json"})
    routes = httpx.post(servers[1] + "/parse", content=body,
                        headers={"content-type": "application/json"})
    same(direct, routes)
    assert direct.status_code == 200 and servers[2].answered == before + 1


def raw(body) -> bytes:
    return body if isinstance(body, bytes) else json.dumps(body).encode()


BAD_BODIES = [raw(case[1]) for case in BAD_REQUESTS] + [
    b'{"text": "pick up', b"pick up the book", b"", b"\xff\xfe{}", b"null", b'"text"',
    b"[" * 50_000 + b"]" * 50_000,
    b'{"text": "x", "features": [' + b"9" * 5000 + b', 1, 1, 1]}',
    raw({"text": "x", "scene": {**ROOM, "holding": "KeyChain_9"}}),
    raw({"text": "x", "scene": {**ROOM, "objects": ROOM["objects"] + ROOM["objects"][:1]}}),
    raw({"text": "x", "scene": {**ROOM, "objects": ROOM["objects"] * 2}}),  # over 60
    raw({"text": "x", "scene": {**ROOM, "target": FAR["target"]}}),
]


@pytest.mark.parametrize("index", range(len(BAD_BODIES)))
def test_bad_bodies_get_the_routes_errors(servers, index):
    body = BAD_BODIES[index]
    passed = servers[2].passed
    direct, routes = both(servers, "/parse", body)
    assert direct.status_code in (400, 422)
    same(direct, routes)
    items = b'{"items": [{"text": "pick up the book", "features": [1, 2, 3, 4]}, ' + \
        (body or b"{}") + b"]}"
    same(*both(servers, "/parse/batch", items))
    assert servers[2].passed == passed + 2  # both handed to the routes


def test_errors_of_the_model_after_validation_are_the_routes(servers):
    poison = {"text": "poison", "scene": FACING}
    direct, routes = both(servers, "/parse", raw(poison))
    assert direct.status_code == 422 and "cannot read 'poison'" in direct.json()["message"]
    same(direct, routes)
    same(*both(servers, "/parse/batch", raw({"items": [VALID[0], poison]})))


def test_other_methods_paths_and_big_bodies_go_to_the_app(servers):
    direct, routes = (httpx.get(base + "/parse") for base in servers[:2])
    assert direct.status_code == 405
    same(direct, routes)
    same(*(httpx.post(base + "/parse/", json=VALID[0]) for base in servers[:2]))
    # over the body limit (about 1.6 MB here), announced or found while reading
    big = b'{"text": "pick up the book", "scene": ' + json.dumps(FACING).encode() + \
        b", " + b" " * 2_000_000 + b"}"
    direct, routes = both(servers, "/parse", big)
    assert direct.status_code == 413
    same(direct, routes)

    def chunks():
        for start in range(0, len(big), 65_536):
            yield big[start:start + 65_536]

    direct, routes = (httpx.post(base + "/parse", content=chunks(), timeout=60)
                      for base in servers[:2])
    assert direct.status_code == 413
    same(direct, routes)
