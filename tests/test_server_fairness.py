"""Fair scheduling in the HTTP service, over real HTTP: a single command is answered while
large batches are in flight, batches over the cap of batch items in flight get a 503 in the
JSON error shape with Retry-After, and answers stay those of each request alone however the
batches are cut into model calls (``mmintent.serving.microbatching``)."""

import random
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from service_model import (
    ANGLED,
    FACING,
    FAR,
    ThreadServer,
    running_server,
    same_answer,
    scene,
    service_model_dir,
)

from mmintent.serving.server import CALL_CHARS, ITEM_CHARS, create_app

WORDS = ("pick", "up", "the", "book", "put", "it", "on", "shelf", "walk", "to", "mug", "turn",
         "left", "right", "grab", "table", "counter", "carry", "across", "room", "red")


def long_text(rng: random.Random, number: int, length: int = 1000) -> str:
    """A command of ``length`` characters that no other call returns (new words in it)."""
    words = [f"item{number}"]
    while sum(len(w) + 1 for w in words) < length:
        words.append(rng.choice(WORDS) if rng.random() < 0.6 else
                     "".join(rng.choice("abcdefghijklmnopqrstuvwxyz") for _ in range(7)))
    return " ".join(words)[:length]


def until(condition, timeout: float = 60.0, what: str = "the condition") -> None:
    """Poll ``condition`` (no assertion about how long it takes: the timeout only ends a
    test that would otherwise hang)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return service_model_dir(tmp_path_factory)


@pytest.fixture(scope="module")
def server(model_dir, tmp_path_factory):
    log = tmp_path_factory.mktemp("fair-server") / "server.log"
    with running_server(model_dir, log) as base:
        yield base


def flood_batches(seed: int, count: int) -> list[list[dict]]:
    rng = random.Random(seed)
    return [[{"text": long_text(rng, 64 * b + i), "features": [0.3, 2.0, 2.0, 20.0]}
             for i in range(64)] for b in range(count)]


def test_a_single_command_is_answered_while_large_batches_are_in_flight(server):
    """``mmintent serve`` with batches of 64 long commands in flight from several clients: a
    single command sent after them is answered while they still run."""
    batches = flood_batches(0, 4)
    single = {"text": "pick up the book", "scene": ANGLED}
    with httpx.Client(base_url=server, timeout=120) as http:
        alone = http.post("/parse", json=single).json()
        calls_before = http.get("/health").json()["model_calls"]

        def send(items):
            with httpx.Client(base_url=server, timeout=300) as own:
                return own.post("/parse/batch", json={"items": items})

        with ThreadPoolExecutor(max_workers=len(batches)) as pool:
            flood = [pool.submit(send, items) for items in batches]
            until(lambda: http.get("/health").json()["batch_items_in_flight"] >= 128,
                  what="two batches to be admitted")
            answer = http.post("/parse", json=single)
            in_flight = http.get("/health").json()["batch_items_in_flight"]
            results = [f.result() for f in flood]
        calls = http.get("/health").json()["model_calls"] - calls_before
    assert answer.status_code == 200 and same_answer(answer.json(), alone)
    assert in_flight > 0  # answered while batch work was still in flight
    assert all(r.status_code == 200 for r in results)
    assert [len(r.json()["results"]) for r in results] == [64] * 4
    # each batch ran in chunks of at most CALL_CHARS of work, not in one call
    per_call = max(1, CALL_CHARS // (1000 + ITEM_CHARS))
    assert calls >= 256 // per_call + 1


def test_batch_answers_are_those_of_each_item_alone(server):
    """Batches cut into chunks, concurrent with other batches and single commands, answer
    every item as it is answered alone."""
    rng = random.Random(1)
    scenes = [FACING, ANGLED, FAR, scene(holding=True, receptacle=(0.2, -0.3)),
              scene(holding=True, receptacle=(3.0, 3.0))]
    texts = ["pick up the book", "put the book on the shelf", "walk to the desk",
             "Turn right and walk up to the couch. Pick up the red pillow off the couch. " * 4,
             "Pick up the book from the desk and carry it to the shelf on the left. " * 12]
    items = [{"text": t, "scene": s} for t in texts for s in scenes]
    items += [{"text": long_text(rng, n, 600), "features": [0.3, 2.0, 2.0, 100.0]}
              for n in range(10)]
    items.append({"text": "pick up the book", "scene": FAR, "thresholds": {"ask": 0.99}})
    with httpx.Client(base_url=server, timeout=120) as http:
        alone = [http.post("/parse", json=item).json() for item in items]

        def batch(seed):
            order = random.Random(seed).sample(range(len(items)), len(items))
            response = http.post("/parse/batch", json={"items": [items[i] for i in order]})
            return order, response

        def single(i):
            return i, http.post("/parse", json=items[i])

        with ThreadPoolExecutor(max_workers=8) as pool:
            batches = [pool.submit(batch, seed) for seed in range(4)]
            singles = [pool.submit(single, i) for i in range(len(items))]
            batches, singles = [f.result() for f in batches], [f.result() for f in singles]
    for order, response in batches:
        assert response.status_code == 200
        for i, answer in zip(order, response.json()["results"]):
            assert same_answer(answer, alone[i]), items[i]["text"][:40]
    for i, response in singles:
        assert response.status_code == 200 and same_answer(response.json(), alone[i])


class GatedModel:
    """The real model, whose calls wait until the test opens the gate: the test decides what
    is in flight when (no timing involved)."""

    def __init__(self, model) -> None:
        self.model = model
        self.gate = threading.Event()
        self.waiting = 0  # calls that reached the gate

    def __getattr__(self, name):  # everything else is the real model's
        return getattr(self.model, name)

    def predict_batch(self, *args, **options):
        self.waiting += 1
        if not self.gate.wait(timeout=120):
            raise RuntimeError("the test never opened the gate")
        return self.model.predict_batch(*args, **options)


def test_a_single_command_goes_before_the_batches_queued_ahead_of_it(model_dir):
    """The order made certain: the model is held while three batches are admitted and a
    single command arrives after them; once released, the single command is answered while
    nearly all of the batches' work is still to do."""
    from mmintent.models.classifier import IntentClassifier

    model = GatedModel(IntentClassifier.load(model_dir))
    app = create_app(model_dir, classifier=model)
    batches = flood_batches(1, 3)
    single = {"text": "pick up the book", "scene": FAR}
    with ThreadServer(app) as base, httpx.Client(base_url=base, timeout=120) as http, \
            ThreadPoolExecutor(max_workers=4) as pool:
        flood = [pool.submit(http.post, "/parse/batch", json={"items": items})
                 for items in batches]
        until(lambda: http.get("/health").json()["batch_items_in_flight"] == 192,
              what="the three batches to be admitted")
        until(lambda: model.waiting > 0, what="the first chunk to wait in the model")
        answer = pool.submit(http.post, "/parse", json=single)
        until(lambda: app.state.batcher.interactive_waiting == 1,
              what="the single command to be queued")
        model.gate.set()
        answer = answer.result()
        in_flight = http.get("/health").json()["batch_items_in_flight"]
        results = [f.result() for f in flood]
        alone = http.post("/parse", json=single).json()
    assert answer.status_code == 200 and same_answer(answer.json(), alone)
    assert in_flight >= 192 - 64  # no more than one batch's worth answered meanwhile
    assert all(r.status_code == 200 for r in results)


def test_batches_over_the_cap_get_503_with_retry_after(model_dir):
    from mmintent.models.classifier import IntentClassifier

    model = GatedModel(IntentClassifier.load(model_dir))
    app = create_app(model_dir, classifier=model, max_batch=8, max_batch_items_in_flight=10)
    first = [{"text": "pick up the book", "scene": s} for s in (FACING, ANGLED, FAR) * 2]
    with ThreadServer(app) as base, httpx.Client(base_url=base, timeout=120) as http:
        with ThreadPoolExecutor(max_workers=2) as pool:
            admitted = pool.submit(http.post, "/parse/batch", json={"items": first})
            until(lambda: http.get("/health").json()["batch_items_in_flight"] == 6,
                  what="the first batch to be admitted")
            refused = http.post("/parse/batch", json={"items": first[:5]})  # 6 + 5 > 10
            fits = pool.submit(http.post, "/parse/batch", json={"items": first[:4]})
            until(lambda: http.get("/health").json()["batch_items_in_flight"] == 10,
                  what="the second batch to be admitted")
            model.gate.set()
            admitted, fits = admitted.result(), fits.result()
        after = http.post("/parse/batch", json={"items": first[:5]})
        alone = [http.post("/parse", json=item).json() for item in first]
        schema = http.get("/openapi.json").json()
    assert refused.status_code == 503
    assert refused.headers["content-type"] == "application/json"
    assert refused.headers["retry-after"].isdigit() and int(refused.headers["retry-after"]) >= 1
    error = refused.json()
    assert set(error) == {"error", "message", "details"} and error["error"] == "overloaded"
    assert "6 batch items in flight, at most 10" in error["message"]
    assert admitted.status_code == 200 and fits.status_code == 200
    assert after.status_code == 200  # the cap frees as batches are answered
    for answers in (admitted, fits, after):  # each a prefix of ``first``
        assert all(same_answer(a, alone[i]) for i, a in enumerate(answers.json()["results"]))
    documented = schema["paths"]["/parse/batch"]["post"]["responses"]["503"]
    assert "Retry-After" in documented["headers"]


def test_single_commands_are_never_refused_for_batch_load(model_dir):
    from mmintent.models.classifier import IntentClassifier

    model = GatedModel(IntentClassifier.load(model_dir))
    app = create_app(model_dir, classifier=model, max_batch=4, max_batch_items_in_flight=4)
    items = [{"text": "pick up the book", "scene": FACING}] * 4
    with ThreadServer(app) as base, httpx.Client(base_url=base, timeout=120) as http, \
            ThreadPoolExecutor(max_workers=8) as pool:
        batch = pool.submit(http.post, "/parse/batch", json={"items": items})
        until(lambda: http.get("/health").json()["batch_items_in_flight"] == 4,
              what="the batch to be admitted")
        singles = [pool.submit(http.post, "/parse", json=items[0]) for _ in range(6)]
        model.gate.set()
        assert batch.result().status_code == 200
        assert all(s.result().status_code == 200 for s in singles)


def test_the_cap_must_hold_a_whole_batch(model_dir):
    from mmintent.core.errors import MmintentError

    with pytest.raises(MmintentError, match=r"max_batch_items_in_flight \(8\) must be at "
                                            r"least max_batch \(64\)"):
        create_app(model_dir, max_batch_items_in_flight=8)
    with pytest.raises(MmintentError, match="max_batch_items_in_flight must be a positive"):
        create_app(model_dir, max_batch_items_in_flight=0)


def test_serve_refuses_a_cap_below_a_batch(model_dir):
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "mmintent", "serve", "--model", str(model_dir),
         "--max-batch", "16", "--max-batch-items-in-flight", "8"],
        capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2
    assert "max_batch_items_in_flight (8) must be at least max_batch (16)" in done.stderr
    assert "Traceback" not in done.stderr
