"""Decisions over real HTTP: ``mmintent serve`` on a calibrated model with an out-of-scope
detector answers refuse, stop, act and ask, and validates per-request thresholds."""

import httpx
import pytest
from service_model import FACING, calibrated_model_dir, running_server

IN_SCOPE = "pick up the book."
OUT_OF_SCOPE = "slice the apple with the knife."


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    model = calibrated_model_dir(tmp_path_factory)
    log = tmp_path_factory.mktemp("decisions") / "server.log"
    with running_server(model, log) as base, httpx.Client(base_url=base, timeout=30.0) as http:
        yield http


def _parse(client, text, **extra):
    response = client.post("/parse", json={"text": text, "scene": FACING, **extra})
    assert response.status_code == 200, response.text
    return response.json()


def test_out_of_scope_is_refused(client):
    answer = _parse(client, OUT_OF_SCOPE)
    assert answer["decision"] == "refuse"
    assert answer["intent"]["name"] == "out_of_scope"
    assert answer["actions"] == [] and answer["plan"] == ""
    assert answer["out_of_scope_score"] >= answer["intent"]["confidence"] - 1e-9
    assert "out of scope" in answer["reason"]
    assert len(answer["intent_ranking"]) > 0


@pytest.mark.parametrize("text", ["stop", "STOP!", "pick up the book, no wait", "hold on"])
def test_stop(client, text):
    answer = _parse(client, text)
    assert answer["decision"] == "stop" and answer["intent"]["name"] == "stop"
    assert answer["actions"] == []


def test_confident_in_scope_command_acts(client):
    answer = _parse(client, IN_SCOPE)
    assert answer["decision"] == "act" and answer["reason"] == ""
    assert answer["intent"]["name"] == "PickUpObject"
    assert answer["plan"] == "PickUpObject(Book)"


def test_per_request_thresholds(client):
    asked = _parse(client, IN_SCOPE, thresholds={"ask": 1.0})
    assert asked["decision"] == "ask" and asked["intent"]["name"] == "nlu_fallback"
    assert asked["intent_ranking"][0]["name"] == "PickUpObject"
    assert "not sure" in asked["reason"] and asked["actions"] == []
    allowed = _parse(client, OUT_OF_SCOPE, thresholds={"refuse": 1.0})
    assert allowed["decision"] in ("act", "ask")
    # the folder's thresholds again for the next request
    assert _parse(client, OUT_OF_SCOPE)["decision"] == "refuse"


def test_batch_mixes_decisions_and_thresholds(client):
    items = [{"text": OUT_OF_SCOPE, "scene": FACING}, {"text": "wait", "scene": FACING},
             {"text": IN_SCOPE, "scene": FACING},
             {"text": IN_SCOPE, "scene": FACING, "thresholds": {"ask": 1.0}}]
    response = client.post("/parse/batch", json={"items": items})
    assert response.status_code == 200, response.text
    decisions = [r["decision"] for r in response.json()["results"]]
    assert decisions == ["refuse", "stop", "act", "ask"]


@pytest.mark.parametrize("thresholds, field", [
    ({"ask": 1.5}, "thresholds.ask"), ({"refuse": -0.1}, "thresholds.refuse"),
    ({"ask": "high"}, "thresholds.ask"), ({"refuse": True}, "thresholds.refuse"),
    ({"other": 0.5}, "thresholds.other"),
])
def test_thresholds_outside_0_1_are_422(client, thresholds, field):
    response = client.post("/parse", json={"text": IN_SCOPE, "scene": FACING,
                                           "thresholds": thresholds})
    assert response.status_code == 422
    body = response.json()
    assert body["error"] == "invalid_request"
    assert any(detail["field"] == field for detail in body["details"]), body
    batch = client.post("/parse/batch", json={"items": [
        {"text": IN_SCOPE, "scene": FACING},
        {"text": IN_SCOPE, "scene": FACING, "thresholds": thresholds}]})
    assert batch.status_code == 422
    assert any(d["field"] == f"items[1].{field}" for d in batch.json()["details"])


def test_openapi_documents_the_decision(client):
    schema = client.get("/openapi.json").json()["components"]["schemas"]
    assert schema["ParseResponse"]["properties"]["decision"]["enum"] == [
        "act", "ask", "refuse", "stop"]
    assert "thresholds" in schema["ParseRequest"]["properties"]


# ---- rooms: a decision other than act is answered whatever the room holds ------------------
def _room():
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "examples" / "room.json"
    return json.loads(path.read_text())


@pytest.mark.parametrize("text, decision", [("stop", "stop"), ("pick up the keys, no wait", "stop"),
                                            (OUT_OF_SCOPE, "refuse")])
def test_a_room_command_that_is_not_acted_on_gets_its_decision(client, text, decision):
    response = client.post("/parse", json={"text": text, "scene": _room()})
    assert response.status_code == 200, response.text
    answer = response.json()
    assert answer["decision"] == decision
    assert answer["actions"] == [] and answer["plan"] == ""
    batch = client.post("/parse/batch", json={"items": [
        {"text": text, "scene": _room()}, {"text": IN_SCOPE, "scene": FACING}]})
    assert batch.status_code == 200, batch.text
    first, second = batch.json()["results"]
    assert first["decision"] == decision and second["decision"] == "act"
