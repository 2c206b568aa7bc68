"""The HTTP service, tested over real HTTP: ``mmintent serve`` as a subprocess (uvicorn on a
free loopback port) with a real trained model, plus in-process uvicorn servers for other
limits and for the internal-error path."""

import json
import math
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from service_model import (ANGLED, FACING, FAR, THREE_SCENES, ThreadServer, running_server,
                           same_answer, scene, service_model_dir)

from mmintent import __version__
from mmintent.core.intents import INTENTS, intent_actions
from mmintent.serving.scene import parse_scene
from mmintent.serving.server import create_app

HOST = "127.0.0.1"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind((HOST, 0))
        return probe.getsockname()[1]


def wait_healthy(base: str, process: subprocess.Popen | None = None, timeout: float = 90.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process is not None and process.poll() is not None:
            raise RuntimeError(f"server exited with {process.returncode}")
        try:
            if httpx.get(f"{base}/health", timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise RuntimeError("server did not become healthy")


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return service_model_dir(tmp_path_factory)


@pytest.fixture(scope="module")
def server(model_dir, tmp_path_factory):
    """``mmintent serve`` in a subprocess; yields its base URL and checks its log at the end."""
    log = tmp_path_factory.mktemp("server") / "server.log"
    with running_server(model_dir, log) as base:
        yield base


@pytest.fixture(scope="module")
def client(server):
    with httpx.Client(base_url=server, timeout=30.0) as http:
        yield http


# ---- the happy path -----------------------------------------------------------------------

def test_health_version_docs(client, model_dir):
    health = client.get("/health").json()
    assert health["status"] == "ok" and health["model"] == "mlp-m"
    version = client.get("/version").json()
    assert version["package"] == "mmintent" and version["version"] == __version__
    assert version["model"]["name"] == "mlp-m" and version["model"]["uses_scene"] is True
    assert version["model"]["directory"] == Path(model_dir).name
    assert version["model"]["config"]["model"] == "mlp-m"
    assert version["model"]["answer_path"] == "torch"  # the MLPs have no NumPy answer path
    assert client.get("/docs").status_code == 200
    paths = client.get("/openapi.json").json()["paths"]
    assert {"/parse", "/parse/batch", "/health", "/version"} <= set(paths)


def test_parse_happy_path(client):
    response = client.post("/parse", json={"text": "pick up the book", "scene": ANGLED})
    assert response.status_code == 200
    answer = response.json()
    assert answer["text"] == "pick up the book"
    assert set(answer["intent"]) == {"name", "confidence"}
    assert answer["intent"]["name"] in INTENTS
    assert 0.0 <= answer["intent"]["confidence"] <= 1.0
    ranking = answer["intent_ranking"]
    assert ranking[0] == answer["intent"] and len(ranking) == 10
    assert all(set(item) == {"name", "confidence"} for item in ranking)
    assert [r["confidence"] for r in ranking] == sorted(
        (r["confidence"] for r in ranking), reverse=True)
    assert [a["action"] for a in answer["actions"]] == list(
        intent_actions(answer["intent"]["name"]))
    assert answer["features"] == pytest.approx(list(parse_scene(ANGLED).features()))


@pytest.mark.parametrize(("scene_data", "intent", "plan"), THREE_SCENES)
def test_same_command_three_scenes(client, scene_data, intent, plan):
    answer = client.post("/parse", json={"text": "pick up the book", "scene": scene_data}).json()
    assert answer["intent"]["name"] == intent
    assert answer["plan"] == plan
    assert ", ".join(a["text"] for a in answer["actions"]) == plan


def test_features_only(client):
    answer = client.post("/parse", json={"text": "pick up the book",
                                         "features": [0.32, 2.5, 2.77, 108.4]}).json()
    assert answer["intent"]["name"] == "RotateAgent+PickUpObject"
    assert answer["grounded"] is False
    assert answer["actions"][0]["args"] == {"toward": "target", "degrees": None,
                                            "bearing_deg": 108}
    assert "unknown" in answer["notes"][0]


def test_batch_matches_single_answers(client):
    items = [{"text": "pick up the book", "scene": s} for s, _, _ in THREE_SCENES]
    items.append({"text": "put the book on the shelf",
                  "scene": scene(holding=True, receptacle=(-1.5, 2.0))})
    response = client.post("/parse/batch", json={"items": items})
    assert response.status_code == 200
    results = response.json()["results"]
    assert len(results) == len(items)
    for item, result in zip(items, results):
        single = client.post("/parse", json=item).json()
        assert result["intent"]["name"] == single["intent"]["name"]
        assert result["plan"] == single["plan"]
        assert math.isclose(result["intent"]["confidence"], single["intent"]["confidence"],
                            abs_tol=1e-5)
    assert results[3]["plan"].endswith("PutObject(Book, Shelf)")


@pytest.mark.parametrize("content_type", ["", "application/x-www-form-urlencoded",
                                          "text/plain", "application/json; charset=utf-8"])
def test_json_is_read_whatever_the_content_type(client, content_type):
    body = json.dumps({"text": "pick up the book", "scene": FACING}).encode()
    response = client.post("/parse", content=body, headers={"content-type": content_type})
    assert response.status_code == 200
    assert response.json()["intent"]["name"] == "PickUpObject"


# ---- bad input ----------------------------------------------------------------------------

def with_agent(**agent):
    return {**ANGLED, "agent": {**ANGLED["agent"], **agent}}


BAD_REQUESTS = [
    # (what, body as JSON data or raw bytes, the field named, words of the message)
    ("missing text", {"scene": ANGLED}, "text", "field required"),
    ("missing scene field", {"text": "x", "scene": {k: v for k, v in ANGLED.items()
                                                    if k != "holding"}},
     "scene.holding", "field required"),
    ("missing agent x", {"text": "x", "scene": {**ANGLED, "agent": {"z": 0, "heading_deg": 0}}},
     "scene.agent.x", "field required"),
    ("neither context", {"text": "pick up the book"}, "body", "neither was given"),
    ("both contexts", {"text": "x", "scene": ANGLED, "features": [1, 2, 3, 4]}, "body",
     "not both"),
    ("text not a string", {"text": 42, "scene": ANGLED}, "text", "expected a string"),
    ("number as string", {"text": "x", "scene": with_agent(x="0.5")}, "scene.agent.x",
     "expected a number"),
    ("holding not bool", {"text": "x", "scene": {**ANGLED, "holding": "no"}}, "scene.holding",
     "true or false"),
    ("type not a name", {"text": "x", "scene": {**ANGLED, "target": {**ANGLED["target"],
                                                                    "type": "a; b"}}},
     "scene.target.type", "ALFRED object type"),
    ("unknown field", {"text": "x", "scene": ANGLED, "mode": "fast"}, "mode", "unknown field"),
    ("scene not an object", {"text": "x", "scene": [1, 2]}, "scene", "JSON object"),
    ("NaN", b'{"text": "x", "features": [1, 2, 3, NaN]}', "features[3]", "finite"),
    ("Infinity in scene", b'{"text": "x", "scene": {"agent": {"x": Infinity, "z": 0, '
     b'"heading_deg": 0}, "holding": false, "target": {"type": "Book", "x": 0, "z": 1}, '
     b'"receptacle": {"type": "Shelf", "x": 1, "z": 1}}}', "scene.agent.x", "finite"),
    ("overflow to infinity", b'{"text": "x", "features": [1e999, 2, 3, 4]}', "features[0]",
     "finite"),
    ("empty text", {"text": "", "features": [1, 2, 3, 4]}, "text", "empty"),
    ("whitespace text", {"text": " \t\n ", "scene": ANGLED}, "text", "whitespace only"),
    ("no words", {"text": "?! \u0000", "scene": ANGLED}, "text", "no words"),
    ("text over the limit", {"text": "a" * 1001, "scene": ANGLED}, "text",
     "1001 characters, at most 1000"),
    ("three features", {"text": "x", "features": [1, 2, 3]}, "features",
     "exactly 4 numbers"),
    ("five features", {"text": "x", "features": [1, 2, 3, 4, 5]}, "features",
     "exactly 4 numbers"),
    ("negative distance", {"text": "x", "features": [-1, 2, 3, 4]}, "features",
     "cannot be negative"),
    ("bearing out of range", {"text": "x", "features": [1, 2, 3, 270]}, "features",
     "[0, 180]"),
    ("body not an object", [1, 2], "body", "JSON object"),
]


@pytest.mark.parametrize(("what", "body", "field", "words"), BAD_REQUESTS,
                         ids=[case[0] for case in BAD_REQUESTS])
def test_bad_request_is_422_naming_the_field(client, what, body, field, words):
    if isinstance(body, bytes):
        response = client.post("/parse", content=body,
                               headers={"content-type": "application/json"})
    else:
        response = client.post("/parse", json=body)
    assert response.status_code == 422, response.text
    error = response.json()
    assert error["error"] == "invalid_request"
    assert f"{field}: " in error["message"]
    assert words in error["message"]
    assert any(d["field"] == field for d in error["details"])


@pytest.mark.parametrize(
    ("items", "field", "words"),
    [
        ([{"text": "x", "features": [1, 2, 3, 4]}] * 65, "items", "at most 64"),
        ([], "items", "at least 1"),
        ([{"text": "x", "features": [1, 2, 3, 4]}, {"text": "", "features": [1, 2, 3, 4]}],
         "items[1].text", "empty"),
        ([{"text": "x", "features": [1, 2, 3, 4]}, {"text": "x", "features": [1, 2]}],
         "items[1].features", "exactly 4"),
    ],
)
def test_bad_batch_is_422(client, items, field, words):
    response = client.post("/parse/batch", json={"items": items})
    assert response.status_code == 422
    assert f"{field}: " in response.json()["message"]
    assert words in response.json()["message"]


@pytest.mark.parametrize(
    ("content", "headers", "words"),
    [
        (b'{"text": "pick up', {"content-type": "application/json"}, "not valid JSON"),
        (b"text=pick+up+the+book", {"content-type": "application/x-www-form-urlencoded"},
         "not valid JSON"),
        (b"pick up the book", {"content-type": "text/plain"}, "not valid JSON"),
        (b"", {"content-type": "application/json"}, "empty"),
        (b"\xff\xfe{}", {"content-type": "application/json"}, "not valid JSON"),
        (b"[" * 50_000 + b"]" * 50_000, {"content-type": "application/json"},
         "could not be read as JSON"),
        (b'{"text": "x", "features": [' + b"9" * 5000 + b', 1, 1, 1]}',
         {"content-type": "application/json"}, "could not be read as JSON"),
    ],
)
def test_body_that_is_not_json_is_400(client, content, headers, words):
    response = client.post("/parse", content=content, headers=headers)
    assert response.status_code == 400, response.text
    assert response.json()["error"] == "invalid_json"
    assert words in response.json()["message"]


def test_unknown_path_and_method(client):
    assert client.get("/nope").status_code == 404
    assert client.get("/parse").status_code == 405


def test_head_health_for_load_balancers(client):
    response = client.head("/health")
    assert response.status_code == 200 and response.content == b""


def test_the_schema_says_scene_or_features_not_both(client):
    import jsonschema

    schema = client.get("/openapi.json").json()["components"]["schemas"]["ParseRequest"]
    rule = {"oneOf": schema["oneOf"]}
    both = {"text": "x", "scene": FACING, "features": [1, 2, 3, 4]}
    for body, valid in ((both, False), ({"text": "x"}, False),
                        ({"text": "x", "scene": FACING}, True),
                        ({"text": "x", "features": [1, 2, 3, 4]}, True)):
        assert jsonschema.Draft202012Validator(rule).is_valid(body) is valid
        assert (client.post("/parse", json=body).status_code == 200) is valid


def test_docs_page_needs_no_network(client):
    """/docs loads Swagger UI from the service itself: every script and style it names is
    served here, none from another host."""
    import re

    page = client.get("/docs").text
    assets = re.findall(r'(?:src|href)="([^"]+)"', page)
    assert assets and all(a.startswith("/") for a in assets), assets
    for asset in assets:
        assert client.get(asset).status_code == 200, asset
    assert "SwaggerUIBundle" in client.get("/docs/static/swagger-ui-bundle.js").text


@pytest.mark.parametrize(("body", "field"), [
    ({"text": "pick up the book", "features": [1e39, 0.5, 0.5, 90]}, "features"),
    ({"text": "pick up the book", "features": [1.0, 1.7e308, 0.5, 90]}, "features"),
    ({"text": "pick up the book", "scene": scene(target=(1e200, 0.0))}, "scene.target.x"),
    ({"text": "pick up the book", "scene": {**scene(), "agent": {
        "x": -1e308, "z": 0.0, "heading_deg": 0.0}}}, "scene.agent.x"),
    ({"text": "pick up the book", "scene": {**scene(), "agent": {
        "x": 0.0, "z": 0.0, "heading_deg": 1e300}}}, "scene.agent.heading_deg"),
])
def test_numbers_past_float32_are_422_never_500_or_nan(client, body, field):
    response = client.post("/parse", json=body)
    assert response.status_code == 422, response.text
    assert response.json()["details"][0]["field"] == field
    batch = client.post("/parse/batch", json={"items": [
        {"text": "pick up the book", "scene": FAR}, body]})
    assert batch.status_code == 422
    assert batch.json()["details"][0]["field"] == "items[1]." + field


def test_a_request_failing_in_the_model_never_fails_its_neighbours(model_dir):
    """One request whose model call raises, among concurrent good ones: only it gets the
    error; every other request gets the answer it gets alone."""
    from service_model import FAR as far_scene

    class OneBadText:
        def __init__(self, model):
            self.model = model

        def __getattr__(self, name):  # everything else is the real model's
            return getattr(self.model, name)

        def predict_batch(self, texts, features, **options):
            if "poison" in texts:
                raise RuntimeError("cannot answer this one")
            return self.model.predict_batch(texts, features, **options)

    from mmintent.models.classifier import IntentClassifier

    model = IntentClassifier.load(model_dir)
    app = create_app(model_dir, classifier=OneBadText(model))
    good = [{"text": t, "scene": s} for t in ("pick up the book", "walk to the shelf")
            for s in (FACING, ANGLED, far_scene)]
    with ThreadServer(app) as base, httpx.Client(base_url=base, timeout=30) as http:
        alone = [http.post("/parse", json=r).json() for r in good]
        jobs = [good[i % len(good)] for i in range(120)]
        jobs[::10] = [{"text": "poison", "scene": FACING}] * len(jobs[::10])
        with ThreadPoolExecutor(max_workers=24) as pool:
            answers = list(pool.map(lambda r: (r, http.post("/parse", json=r)), jobs))
        calls = http.get("/health").json()["model_calls"]
    for request, response in answers:
        if request["text"] == "poison":
            assert response.status_code == 500
        else:
            assert response.status_code == 200
            assert same_answer(response.json(), alone[good.index(request)])
    assert calls < len(good) + len(jobs)  # the requests did share calls


# ---- load ---------------------------------------------------------------------------------

def test_many_parallel_requests_all_answered_correctly(client, server):
    scenes = [FACING, ANGLED, FAR, scene(holding=True, receptacle=(0.2, -0.3)),
              scene(holding=True, receptacle=(3.0, 3.0))]
    texts = ["pick up the book", "grab the mug", "put the book on the shelf",
             "move the book to the shelf", "walk to the desk"]
    requests = [{"text": t, "scene": s} for t in texts for s in scenes]
    expected = {json.dumps(r): client.post("/parse", json=r).json() for r in requests}
    assert all("intent" in answer for answer in expected.values())
    jobs = [requests[i % len(requests)] for i in range(300)]
    answered_before = client.get("/health").json()["answered"]

    limits = httpx.Limits(max_connections=32, max_keepalive_connections=32)
    with httpx.Client(base_url=server, timeout=30.0, limits=limits) as shared:

        def ask(request):
            response = shared.post("/parse", json=request)
            return request, response.status_code, response.json()

        with ThreadPoolExecutor(max_workers=32) as pool:
            answers = list(pool.map(ask, jobs))
    assert len(answers) == 300
    for request, status, answer in answers:
        assert status == 200
        wanted = expected[json.dumps(request)]
        assert answer["intent"]["name"] == wanted["intent"]["name"]
        assert answer["plan"] == wanted["plan"]
        assert answer["text"] == request["text"]
    health = client.get("/health").json()
    assert health["status"] == "ok"
    assert health["answered"] - answered_before == 300
    assert 1 <= health["model_calls"] <= health["answered"]
    # and it still answers bad and good input alike afterwards
    assert client.post("/parse", json={"text": ""}).status_code == 422
    assert client.post("/parse", json={"text": "pick up the book", "scene": FAR}).json()[
        "intent"]["name"] == "GoToLocation+PickUpObject"


# ---- settings, start-up failures, internal errors -------------------------------------------

def test_limits_are_settings(model_dir):
    app = create_app(model_dir, max_text_chars=20, max_batch=2)
    with ThreadServer(app) as base:
        short = httpx.post(f"{base}/parse", json={"text": "pick up the book", "scene": FAR})
        assert short.status_code == 200
        long = httpx.post(f"{base}/parse", json={"text": "pick up the book please now",
                                                 "scene": FAR})
        assert long.status_code == 422
        assert "27 characters, at most 20" in long.json()["message"]
        batch = httpx.post(f"{base}/parse/batch", json={"items": [
            {"text": "x", "features": [1, 2, 3, 4]}] * 3})
        assert batch.status_code == 422 and "at most 2" in batch.json()["message"]
        huge = httpx.post(f"{base}/parse", content=b"[" + b"1," * 200_000 + b"1]",
                          headers={"content-type": "application/json"})
        assert huge.status_code == 413
        assert huge.headers["content-type"] == "application/json"
        assert huge.json()["error"] == "body_too_large"
        # a streamed body without a Content-Length is cut at the limit too
        streamed = httpx.post(f"{base}/parse", content=iter([b"[" + b"1," * 100_000] * 3))
        assert streamed.status_code == 413 and streamed.json()["error"] == "body_too_large"


class FailingClassifier:
    name, config, uses_scene = "failing", {}, True

    def predict_batch(self, texts, features):
        raise RuntimeError("secret internal detail")


def test_internal_error_is_a_json_500_without_traceback(model_dir):
    app = create_app(model_dir, classifier=FailingClassifier())
    with ThreadServer(app) as base:
        response = httpx.post(f"{base}/parse", json={"text": "pick up the book", "scene": FAR})
        assert response.status_code == 500
        error = response.json()
        assert error["error"] == "internal_error"
        assert "Traceback" not in response.text and "secret" not in response.text
        assert httpx.get(f"{base}/health").status_code == 200


def run_serve(model_dir, port=None):
    return subprocess.run(
        [sys.executable, "-m", "mmintent", "serve", "--model", str(model_dir),
         "--host", HOST, "--port", str(port or free_port())],
        capture_output=True, text=True, timeout=120,
    )


def test_serve_refuses_a_missing_model(tmp_path):
    done = run_serve(tmp_path / "no-model")
    assert done.returncode == 2
    assert "no such model folder" in done.stderr
    assert "Traceback" not in done.stderr + done.stdout


def test_serve_refuses_a_damaged_model(model_dir, tmp_path):
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    for path in Path(model_dir).iterdir():
        (damaged / path.name).write_bytes(path.read_bytes())
    (damaged / "model.safetensors").write_bytes(b"not weights")
    done = run_serve(damaged)
    assert done.returncode == 2
    assert "model.safetensors" in done.stderr
    assert "Traceback" not in done.stderr + done.stdout


def test_serve_refuses_a_busy_port(model_dir):
    with socket.socket() as busy:
        busy.bind((HOST, 0))
        busy.listen()
        done = run_serve(model_dir, port=busy.getsockname()[1])
    assert done.returncode == 2
    assert "cannot listen on" in done.stderr


def test_limits_must_be_positive(model_dir):
    from mmintent.core.errors import MmintentError

    with pytest.raises(MmintentError, match="max_text_chars must be a positive integer"):
        create_app(model_dir, max_text_chars=0)
    with pytest.raises(MmintentError, match="max_batch must be a positive integer"):
        create_app(model_dir, max_batch=-1)


# ---- rooms ------------------------------------------------------------------------------

ROOM_FILE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "room.json"
KEYS = "Pick up the keys that are behind the white vase, on the black end table."


def test_parse_a_real_alfred_room(client):
    """docs/examples/room.json is the room of a test-split ALFRED trajectory."""
    room = json.loads(ROOM_FILE.read_text())
    answer = client.post("/parse", json={"text": KEYS, "scene": room}).json()
    assert answer["grounding"]["target"] == {"id": "KeyChain_2", "type": "KeyChain"}
    assert answer["grounding"]["origin"]["type"] in ("SideTable", "Vase")
    # the small test model may add a PutObject: then the plan lacks a receptacle and asks,
    # with no steps (an answer that is not act has none)
    if "PutObject" in answer["intent"]["name"]:
        assert answer["decision"] == "ask" and answer["actions"] == []
        assert "names no receptacle" in answer["reason"]
    else:
        assert answer["decision"] == "act" and answer["grounded"] is True
        assert "PickUpObject(KeyChain_2)" in [a["text"] for a in answer["actions"]]
    assert [e["object_type"] for e in answer["entities"]][0] == "KeyChain"
    assert all(e["extractor"] == "NamesTable" for e in answer["entities"])
    missing = client.post("/parse", json={"text": "pick up the apple", "scene": room}).json()
    assert missing["decision"] == "ask" and "no Apple in the scene" in missing["reason"]


def test_bring_me_goes_to_the_person_the_robot_sees(client):
    room = json.loads(ROOM_FILE.read_text())
    person = {"id": "Person_1", "type": "Person", "x": -1.6, "z": 0.9}
    text = "bring me the remote from the couch"
    items = [{"text": text, "scene": {**room, "objects": room["objects"] + [person]}},
             {"text": text, "scene": room}]
    seen, alone = client.post("/parse/batch", json={"items": items}).json()["results"]
    assert seen["grounding"]["receptacle"] == {"id": "Person_1", "type": "Person"}
    assert seen["grounding"]["origin"]["type"] == "Sofa"
    assert ("receptacle", "me", "Person") in [
        (e["entity"], e["value"], e["object_type"]) for e in seen["entities"]]
    assert alone["grounding"]["receptacle"] is None
    if "PutObject" in alone["intent"]["name"]:
        assert alone["decision"] == "ask" and "no Person in the scene" in alone["reason"]


def test_batch_mixes_rooms_and_two_object_scenes(client):
    room = json.loads(ROOM_FILE.read_text())
    items = [{"text": KEYS, "scene": room}, {"text": "pick up the book", "scene": ANGLED},
             {"text": "put the keys on the sofa", "scene": {**room, "holding": "KeyChain_2"}}]
    results = client.post("/parse/batch", json={"items": items}).json()["results"]
    assert results[0]["grounding"]["target"]["id"] == "KeyChain_2"
    assert results[1]["grounding"] is None and results[1]["decision"] == "act"
    assert results[2]["grounding"]["receptacle"]["type"] == "Sofa"
    assert results[2]["actions"][-1]["text"] == "PutObject(KeyChain_2, Sofa_1)"


@pytest.mark.parametrize(("change", "field", "words"), [
    ({"holding": "KeyChain_9"}, "scene.holding", "'KeyChain_9' is not the id"),
    ({"objects": [{"id": "A", "type": "Pen", "x": 0.0, "z": 0.0},
                  {"id": "A", "type": "Pen", "x": 1.0, "z": 0.0}]},
     "scene.objects[1].id", "duplicate id 'A'"),
    ({"objects": [{"id": "A", "type": "pen!", "x": 0.0, "z": 0.0}]}, "scene.objects[0].type",
     "ALFRED object type"),
    ({"target": {"type": "Book", "x": 0.3, "z": -0.1}}, "scene.target", "not both"),
])
def test_bad_rooms_are_422_naming_the_field(client, change, field, words):
    room = {**json.loads(ROOM_FILE.read_text()), **change}
    response = client.post("/parse", json={"text": "pick up the pen", "scene": room})
    assert response.status_code == 422
    details = response.json()["details"]
    assert any(d["field"] == field and words in d["message"] for d in details), details
    # one bad item of a batch names its index
    batch = client.post("/parse/batch", json={"items": [
        {"text": "pick up the book", "scene": ANGLED}, {"text": "x", "scene": room}]})
    assert batch.status_code == 422
    assert any(d["field"].startswith("items[1].scene") for d in batch.json()["details"])


def test_the_object_limit_of_serve(model_dir):
    app = create_app(model_dir, max_objects=10)
    room = json.loads(ROOM_FILE.read_text())
    with ThreadServer(app) as base:
        response = httpx.post(f"{base}/parse", json={"text": KEYS, "scene": room})
        assert response.status_code == 422
        assert "has 40 objects, at most 10 are accepted" in response.json()["message"]
        small = {**room, "objects": room["objects"][:10]}
        assert httpx.post(f"{base}/parse", json={"text": KEYS, "scene": small}).status_code == 200
