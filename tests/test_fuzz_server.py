"""Fuzzing the real service: ``mmintent serve`` in a subprocess with a real trained model.

- schemathesis generates requests from the service's own ``/openapi.json``, valid and
  invalid ones, for every operation: no answer is a 500, every answer is either valid by the
  schema or the JSON error shape;
- hypothesis checks that an item never changes another's answer: a ``/parse/batch`` answers
  each item as it would be answered alone, and so do concurrent ``/parse`` requests that the
  service groups into shared model calls, whatever bad requests are among them.

The default run has a small budget (about 20 s); ``-m slow`` runs a larger one.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from service_model import running_server, same_answer, service_model_dir

ERROR_KEYS = {"error", "message", "details"}
SUPPRESSED = [HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
              HealthCheck.filter_too_much, HealthCheck.data_too_large]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    model_dir = service_model_dir(tmp_path_factory)
    log = tmp_path_factory.mktemp("fuzz_server") / "server.log"
    with running_server(model_dir, log) as url:
        yield url


@pytest.fixture(scope="module")
def api_schema(base):
    return schemathesis.openapi.from_url(f"{base}/openapi.json")


@pytest.fixture(scope="module")
def http(base):
    limits = httpx.Limits(max_connections=32, max_keepalive_connections=32)
    with httpx.Client(base_url=base, timeout=60.0, limits=limits) as client:
        yield client


def check_answer(response) -> None:
    """No 500; an error is the JSON error shape; a success is checked against the schema by
    schemathesis's own checks."""
    # the one 5xx the service gives on purpose: speech without a language model (503)
    unavailable = response.status_code == 503 and "speech_unavailable" in response.text
    assert response.status_code < 500 or unavailable, response.text
    if response.status_code >= 400:
        body = response.json()
        assert set(body) == ERROR_KEYS, body
        assert isinstance(body["message"], str) and body["message"]


def run_cases(api_schema, data, mode) -> None:
    case = data.draw(api_schema.as_strategy(generation_mode=mode), label="case")
    response = case.call()
    check_answer(response)
    if response.status_code < 400:
        case.validate_response(response)


MODES = [schemathesis.GenerationMode.POSITIVE, schemathesis.GenerationMode.NEGATIVE]


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
@given(data=st.data())
@settings(max_examples=60, deadline=None, suppress_health_check=SUPPRESSED)
def test_schema_generated_requests_never_get_a_500(api_schema, mode, data):
    run_cases(api_schema, data, mode)


@pytest.mark.slow
@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
@given(data=st.data())
@settings(max_examples=1500, deadline=None, suppress_health_check=SUPPRESSED)
def test_schema_generated_requests_never_get_a_500_long(api_schema, mode, data):
    run_cases(api_schema, data, mode)


# ---- neighbours ------------------------------------------------------------------------------

WORDS = st.sampled_from(["pick", "up", "the", "book", "put", "it", "on", "shelf", "walk",
                         "to", "mug", "turn", "left", "grab", "table", "x", "7", "ok"])
TEXTS = st.lists(WORDS, min_size=1, max_size=12).map(" ".join)
POSITION = st.floats(-20, 20, allow_nan=False)
SCENES = st.fixed_dictionaries({
    "agent": st.fixed_dictionaries({"x": POSITION, "z": POSITION,
                                    "heading_deg": st.floats(-720, 720, allow_nan=False)}),
    "holding": st.booleans(),
    "target": st.fixed_dictionaries({"type": st.just("Book"), "x": POSITION, "z": POSITION}),
    "receptacle": st.fixed_dictionaries({"type": st.just("Shelf"), "x": POSITION,
                                         "z": POSITION}),
})
FEATURES = st.tuples(st.floats(0, 30, allow_nan=False), st.floats(0, 30, allow_nan=False),
                     st.floats(0, 30, allow_nan=False), st.floats(0, 180, allow_nan=False)
                     ).map(list)
GOOD_ITEMS = st.one_of(
    st.fixed_dictionaries({"text": TEXTS, "scene": SCENES}),
    st.fixed_dictionaries({"text": TEXTS, "features": FEATURES}),
)
HUGE = st.sampled_from([1e39, -1e39, 1e200, -1e308, 1.7e308, 3.5e38, 2e6, -5e6])  # bad anywhere
BAD_ITEMS = st.one_of(
    # numbers past float32 or past the accepted ranges, in every numeric field
    st.tuples(GOOD_ITEMS, HUGE, st.integers(0, 6)).map(lambda t: _with_number(*t)),
    st.fixed_dictionaries({"text": st.sampled_from(["", "   ", "?!.", "x" * 1001]),
                           "features": FEATURES}),
    st.fixed_dictionaries({"text": TEXTS, "features": st.just([1.0, 2.0, 3.0])}),
    st.fixed_dictionaries({"text": TEXTS, "features": st.just([-1.0, 2.0, 3.0, 4.0])}),
    st.fixed_dictionaries({"text": TEXTS, "scene": SCENES, "features": FEATURES}),
)


def _with_number(item: dict, value: float, where: int) -> dict:
    item = {**item}
    if "features" in item:
        features = list(item["features"])
        features[where % 4] = value
        item["features"] = features
    else:
        scene = {key: (dict(part) if isinstance(part, dict) else part)
                 for key, part in item["scene"].items()}
        field = [("agent", "x"), ("agent", "z"), ("agent", "heading_deg"), ("target", "x"),
                 ("target", "z"), ("receptacle", "x"), ("receptacle", "z")][where]
        scene[field[0]][field[1]] = value
        item["scene"] = scene
    return item


def alone(http: httpx.Client, item: dict):
    return http.post("/parse", json=item)


@given(items=st.lists(GOOD_ITEMS, min_size=2, max_size=12))
@settings(max_examples=15, deadline=None, suppress_health_check=SUPPRESSED)
def test_a_batch_answers_every_item_as_alone(http, items):
    answers = http.post("/parse/batch", json={"items": items})
    assert answers.status_code == 200, answers.text
    for item, answer in zip(items, answers.json()["results"], strict=True):
        single = alone(http, item)
        assert single.status_code == 200
        assert same_answer(answer, single.json())


@given(good=st.lists(GOOD_ITEMS, min_size=1, max_size=10),
       bad=st.lists(BAD_ITEMS, min_size=1, max_size=6), seed=st.randoms())
@settings(max_examples=15, deadline=None, suppress_health_check=SUPPRESSED)
def test_bad_requests_never_change_their_neighbours_answers(http, good, bad, seed):
    """Good and bad requests sent at once (so that the service groups them into shared
    model calls): every good one gets its answer alone, every bad one a 422 in the JSON
    error shape; a batch holding a bad item is refused as a whole, naming that item."""
    expected = [alone(http, item).json() for item in good]
    mixed = [(True, i) for i in range(len(good))] + [(False, i) for i in range(len(bad))]
    seed.shuffle(mixed)
    with ThreadPoolExecutor(max_workers=16) as pool:
        responses = list(pool.map(
            lambda entry: http.post("/parse", json=(good if entry[0] else bad)[entry[1]]),
            mixed))
    for (is_good, index), response in zip(mixed, responses):
        if is_good:
            assert response.status_code == 200, response.text
            assert same_answer(response.json(), expected[index])
        else:
            assert response.status_code == 422, (bad[index], response.text)
            assert set(response.json()) == ERROR_KEYS
    position = seed.randrange(len(good) + 1)
    batch = [*good[:position], bad[0], *good[position:]]
    refused = http.post("/parse/batch", json={"items": batch})
    assert refused.status_code == 422, refused.text
    fields = [d["field"] for d in refused.json()["details"]]
    assert fields and all(f.startswith(f"items[{position}]") for f in fields), fields


def test_confidences_are_finite_for_extreme_valid_scenes(http):
    """Scenes at the edges of the accepted ranges still give finite confidences."""
    edge = 10_000.0
    for agent, target in (((-edge, -edge), (edge, edge)), ((edge, 0.0), (edge, 0.0)),
                          ((0.0, 0.0), (0.0, 0.0))):
        body = {"text": "pick up the book", "scene": {
            "agent": {"x": agent[0], "z": agent[1], "heading_deg": -1e6},
            "holding": False, "target": {"type": "Book", "x": target[0], "z": target[1]},
            "receptacle": {"type": "Shelf", "x": -edge, "z": edge}}}
        response = http.post("/parse", json=body)
        assert response.status_code == 200, response.text
        assert all(math.isfinite(r["confidence"]) for r in response.json()["intent_ranking"])
    features = http.post("/parse", json={"text": "pick up the book",
                                         "features": [30_000, 30_000, 30_000, 180]})
    assert features.status_code == 200, features.text
