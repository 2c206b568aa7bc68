"""``POST /parse/audio`` over real HTTP: ``mmintent serve`` as a subprocess with a real model and
its domain language model, a WAV spoken by espeak-ng in the test run, as a raw body and as
multipart; bad audio gets a 4xx in the service's error shape."""

import json
import struct

import httpx
import pytest
from service_model import ANGLED, FACING, FAR, running_server
from speech_model import needs_speech, speech_model_dir, spoken_wav

from mmintent.models.classifier import IntentClassifier
from mmintent.serving.predict import interpret
from mmintent.serving.scene import parse_scene

pytestmark = needs_speech
MAX_SECONDS = 4  # the server's --max-audio-seconds: small, so "too long" costs little


def wav(rate=16000, channels=1, seconds=1.0, value=b"\x00\x01") -> bytes:
    pcm = value * int(rate * channels * seconds)
    return struct.pack("<4sI4s4sIHHIIHH4sI", b"RIFF", 36 + len(pcm), b"WAVE", b"fmt ", 16, 1,
                       channels, rate, rate * 2 * channels, 2 * channels, 16, b"data",
                       len(pcm)) + pcm


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return speech_model_dir(tmp_path_factory)


@pytest.fixture(scope="module")
def book(tmp_path_factory) -> bytes:
    return spoken_wav("Pick up the book.", tmp_path_factory.mktemp("wav") / "b.wav").read_bytes()


@pytest.fixture(scope="module")
def server(model_dir, tmp_path_factory):
    log = tmp_path_factory.mktemp("speech_server") / "server.log"
    with running_server(model_dir, log, extra=("--max-audio-seconds", str(MAX_SECONDS))) as base:
        yield base
    assert "speech with the domain language model" in log.read_text()


@pytest.fixture(scope="module")
def client(server):
    with httpx.Client(base_url=server, timeout=60.0) as http:
        yield http


def expected(model_dir, scene):
    return interpret(IntentClassifier.load(model_dir), "pick up the book",
                     scene=parse_scene(scene)).to_dict()


def test_raw_wav_body_with_features(client, model_dir, book):
    features = ",".join(f"{v:.6f}" for v in parse_scene(FAR).features())
    response = client.post("/parse/audio", params={"features": features}, content=book,
                           headers={"content-type": "audio/wav"})
    assert response.status_code == 200, response.text
    answer = response.json()
    assert answer["transcript"] == answer["text"] == "pick up the book"
    assert answer["intent"]["name"] == "GoToLocation+PickUpObject"
    want = expected(model_dir, FAR)["intent"]
    assert answer["intent"]["name"] == want["name"]
    assert answer["intent"]["confidence"] == pytest.approx(want["confidence"])
    assert answer["speech"]["language_model"] == "domain"
    assert answer["grounded"] is False  # features only


def test_multipart_with_the_scene(client, model_dir, book):
    response = client.post("/parse/audio", files={"audio": ("b.wav", book, "audio/wav")},
                           data={"scene": json.dumps(ANGLED)})
    assert response.status_code == 200, response.text
    answer = response.json()
    want = expected(model_dir, ANGLED)
    assert answer["intent"]["name"] == want["intent"]["name"]
    assert answer["intent"]["confidence"] == pytest.approx(want["intent"]["confidence"])
    assert answer["plan"] == want["plan"] == \
        "RotateAgent(toward=Book, degrees=108), PickUpObject(Book)"
    # the scene as a query parameter works for a raw body too
    raw = client.post("/parse/audio", params={"scene": json.dumps(FACING)}, content=book)
    assert raw.status_code == 200 and raw.json()["intent"]["name"] == "PickUpObject"


def test_text_endpoints_still_read_json(client):
    response = client.post("/parse", content=json.dumps(
        {"text": "pick up the book", "scene": FACING}),
        headers={"content-type": "application/x-www-form-urlencoded"})
    assert response.status_code == 200
    version = client.get("/version").json()
    assert version["speech"]["engine"] == "pocketsphinx"
    assert version["speech"]["language_model"] == "domain"
    assert "/parse/audio" in client.get("/openapi.json").json()["paths"]


def assert_error(response, status, error, *fragments):
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error", "message", "details"} and body["error"] == error
    for fragment in fragments:
        assert fragment in body["message"], body["message"]
    return body


FEATURES = {"features": "0.3,2.0,2.0,10"}


@pytest.mark.parametrize(("body", "status", "error", "fragment"), [
    (b"", 422, "invalid_audio", "empty (0 bytes)"),
    (b'{"text": "pick up the book"}', 415, "unsupported_audio", "looks like JSON"),
    (b"this is not audio", 415, "unsupported_audio", "not a WAV file"),
    (wav(rate=44100), 415, "unsupported_audio", "sampled at 44100 Hz, expected 16000 Hz"),
    (wav(channels=2), 415, "unsupported_audio", "2 channels (stereo), expected mono"),
    (wav(seconds=MAX_SECONDS + 1), 422, "invalid_audio", f"at most {MAX_SECONDS} s"),
    (wav(seconds=MAX_SECONDS * 3), 413, "body_too_large", "bytes"),
    (wav(seconds=1.0, value=b"\x00\x00"), 422, "no_speech", "no words recognised"),
])
def test_bad_audio(client, body, status, error, fragment):
    assert_error(client.post("/parse/audio", params=FEATURES, content=body), status, error,
                 fragment)


def test_bad_context(client, book):
    assert_error(client.post("/parse/audio", content=book), 422, "invalid_request",
                 "neither was given")
    assert_error(client.post("/parse/audio", params={**FEATURES, "scene": "{}"}, content=book),
                 422, "invalid_request", "not both")
    assert_error(client.post("/parse/audio", params={"features": "1,2"}, content=book),
                 422, "invalid_request", "features")
    bad_scene = {**FACING, "agent": {"x": "left", "z": 0.0, "heading_deg": 0.0}}
    body = assert_error(client.post("/parse/audio", params={"scene": json.dumps(bad_scene)},
                                    content=book), 422, "invalid_request", "agent.x")
    assert body["details"]
    assert_error(client.post("/parse/audio", files={"sound": ("b.wav", book, "audio/wav")},
                             data=FEATURES), 422, "invalid_request", "audio: missing")


def test_without_a_language_model_the_endpoint_says_why(tmp_path_factory):
    """A model folder without speech-lm/: the service starts for text, /parse/audio is 503."""
    from service_model import service_model_dir

    from mmintent.serving.server import create_app
    from service_model import ThreadServer

    app = create_app(service_model_dir(tmp_path_factory),
                     speech_note="no language model for speech (build-lm)")
    with ThreadServer(app) as base:
        response = httpx.post(f"{base}/parse/audio", params=FEATURES, content=wav())
        assert_error(response, 503, "speech_unavailable", "build-lm")
        assert httpx.get(f"{base}/version").json()["speech"] is None
