"""``mmintent serve --workers N``: several worker processes behind one port
(``mmintent.serving.workers``), tested on the real server in a subprocess: the workers share
the port and answer alike, a killed worker is replaced while the port keeps answering, a
stop stops them all, a killed parent takes them with it, and workers that die at start stop
the service instead of looping."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import httpx
import pytest
from service_model import FACING, service_model_dir, start_server

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the workers are forked; the tests read /proc")


def workers_of(pid: int) -> set[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return {int(child) for child in path.read_text().split()} if path.exists() else set()


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    status = Path(f"/proc/{pid}/stat")
    return status.exists() and status.read_text().rsplit(")", 1)[1].split()[0] != "Z"


def until(condition, timeout: float = 30.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def fresh_get(base: str, path: str) -> dict:
    """A request on a new connection (the kernel picks a worker per connection)."""
    with httpx.Client(base_url=base, timeout=30.0) as http:
        response = http.get(path)
    assert response.status_code == 200, response.text
    return response.json()


def fresh_parse(base: str, body: dict) -> dict:
    with httpx.Client(base_url=base, timeout=30.0) as http:
        response = http.post("/parse", json=body)
    assert response.status_code == 200, response.text
    return response.json()


@pytest.fixture()
def two_workers(tmp_path_factory, tmp_path):
    model_dir = service_model_dir(tmp_path_factory)
    log = tmp_path / "server.log"
    process, base = start_server(model_dir, log, extra=("--workers", "2"))
    try:
        until(lambda: len(workers_of(process.pid)) == 2, what="two workers")
        yield process, base, log
    finally:
        if process.poll() is None:
            process.terminate()
            process.wait(timeout=60)


def test_the_workers_share_the_port_and_answer_alike(two_workers):
    process, base, log = two_workers
    workers = workers_of(process.pid)
    seen: set[int] = set()
    for _ in range(200):  # each new connection goes to one worker's socket, by its hash
        seen.add(fresh_get(base, "/health")["pid"])
        if seen == workers:
            break
    assert seen == workers, (seen, workers)
    body = {"text": "pick up the book", "scene": FACING}
    answers = [fresh_parse(base, body) for _ in range(12)]
    assert all(answer == answers[0] for answer in answers)
    assert answers[0]["intent"]["name"] == "PickUpObject"
    assert "2 worker processes" in log.read_text()


def test_a_killed_worker_is_replaced_and_the_port_keeps_answering(two_workers):
    process, base, log = two_workers
    victim, survivor = sorted(workers_of(process.pid))
    os.kill(victim, signal.SIGKILL)
    body = {"text": "pick up the book", "scene": FACING}
    # at once: a connection that lands on the dead worker's socket waits in the kernel's queue
    # for its replacement, one on the other worker is answered by it
    for _ in range(10):
        assert fresh_parse(base, body)["intent"]["name"] == "PickUpObject"
    until(lambda: len(workers_of(process.pid)) == 2 and victim not in workers_of(process.pid),
          what="a new worker")
    assert survivor in workers_of(process.pid)
    assert f"worker {victim} exited (killed by SIGKILL)" in log.read_text()
    assert process.poll() is None


def test_terminating_the_service_stops_every_worker(two_workers):
    process, base, log = two_workers
    workers = workers_of(process.pid)
    process.send_signal(signal.SIGTERM)
    assert process.wait(timeout=60) == 0
    until(lambda: not any(alive(pid) for pid in workers), what="the workers to stop")
    text = log.read_text()
    assert "stopping 2 workers (SIGTERM)" in text
    assert "Traceback" not in text, text


def test_a_killed_parent_takes_its_workers_with_it(two_workers):
    process, base, _ = two_workers
    workers = workers_of(process.pid)
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    until(lambda: not any(alive(pid) for pid in workers), what="the orphaned workers to stop")
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"{base}/health", timeout=5.0)


def test_workers_that_die_at_start_stop_the_service(tmp_path):
    """An app whose start-up fails in every worker: three quick exits, then exit code 1."""
    script = textwrap.dedent("""
        import json, sys
        from mmintent.serving.workers import Supervisor, listening_sockets

        async def app(scope, receive, send):
            if scope["type"] == "lifespan":
                await receive()
                await send({"type": "lifespan.startup.failed", "message": "broken on purpose"})

        socks = listening_sockets("127.0.0.1", 0, 2)
        messages = []
        code = Supervisor(app, socks, say=messages.append).run()
        print(json.dumps({"code": code, "messages": messages}))
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["code"] == 1
    assert any("3 workers in a row exited within" in m for m in result["messages"]), result


@pytest.mark.parametrize("workers, words", [
    ("0", "--workers must be a positive integer, got 0"),
    ("-2", "--workers must be a positive integer, got -2"),
    ("65", "--workers must be at most 64"),
])
def test_workers_must_be_a_sensible_count(tmp_path_factory, workers, words):
    model_dir = service_model_dir(tmp_path_factory)
    done = subprocess.run([sys.executable, "-m", "mmintent", "serve", "--model", str(model_dir),
                           "--workers", workers], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert words in done.stderr
    assert "Traceback" not in done.stderr
