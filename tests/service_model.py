"""A real trained model for the service tests, and the scenes they use.

``service_model_dir`` trains a small MLP-M once per test session (a few seconds) on the
synthetic dataset of ``mmintent.data.sources.synthetic``, whose labels come from the
dataset's geometry and label rule, so the predictions of the service tests are real
predictions that depend on the scene. Imported by test_predict.py and test_server.py (pytest puts tests/ on sys.path).
"""

from __future__ import annotations

import contextlib
import copy
import shutil
from pathlib import Path

import pytest

from mmintent.data.sources.synthetic import write_synthetic_dataset, write_synthetic_out_of_scope
from mmintent.training.training import train

_TRAINED: dict[str, Path] = {}

# MLP-M with Adam: on 40 synthetic annotations it learns the reach / field-of-action rules in
# 15 epochs (plain SGD needs several times longer).
TRAIN_OVERRIDES = {"training": {"optimizer": "adam", "learning_rate": 0.01, "patience": 100}}


def service_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The folder of the session's trained MLP-M (trained on first use)."""
    if "mlp-m" not in _TRAINED:
        root = tmp_path_factory.mktemp("service_model")
        data = write_synthetic_dataset(root / "data", annotations=(40, 10, 1), seed=0)
        result = train("mlp-m", data, root / "model", seed=0, epochs=15, progress=False,
                       overrides=copy.deepcopy(TRAIN_OVERRIDES))
        _TRAINED["mlp-m"] = result.model_dir
    return _TRAINED["mlp-m"]


def calibrated_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the session's MLP-M with a calibration and an out-of-scope detector
    (``mmintent calibrate`` on the synthetic data and its synthetic out-of-scope rows)."""
    from mmintent.evaluation.calibrate import calibrate

    if "calibrated" not in _TRAINED:
        source = service_model_dir(tmp_path_factory)
        data = write_synthetic_out_of_scope(source.parent / "data", seed=0)
        folder = tmp_path_factory.mktemp("calibrated_model") / "model"
        shutil.copytree(source, folder)
        calibrate(folder, data, progress=False)
        _TRAINED["calibrated"] = folder
    return _TRAINED["calibrated"]


def service_data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The synthetic data of the session's models, with its out-of-scope files."""
    calibrated_model_dir(tmp_path_factory)
    return service_model_dir(tmp_path_factory).parent / "data"


def scene(target=(0.1, 0.3), holding=False, receptacle=(-1.5, 2.0), heading=0.0) -> dict:
    """A scene as JSON data: the agent at the origin facing +z (heading 0)."""
    return {
        "agent": {"x": 0.0, "z": 0.0, "heading_deg": heading},
        "holding": holding,
        "target": {"type": "Book", "x": target[0], "z": target[1]},
        "receptacle": {"type": "Shelf", "x": receptacle[0], "z": receptacle[1]},
    }


# "pick up the book" in three scenes (the scenes of docs/scene-format.md)
FACING = scene(target=(0.1, 0.3))  # 0.32 m, 18 degrees right: PickUpObject
ANGLED = scene(target=(0.3, -0.1))  # 0.32 m, 108 degrees right: RotateAgent first
FAR = scene(target=(2.5, 3.0))  # 3.9 m: GoToLocation first
THREE_SCENES = (
    (FACING, "PickUpObject", "PickUpObject(Book)"),
    (ANGLED, "RotateAgent+PickUpObject", "RotateAgent(toward=Book, degrees=108), PickUpObject(Book)"),
    (FAR, "GoToLocation+PickUpObject", "GoToLocation(Book), PickUpObject(Book)"),
)



def same_answer(answer: dict, alone: dict, tolerance: float = 1e-4) -> bool:
    """Whether ``answer`` is ``alone``, the answer to the same request sent by itself: the same
    text, intent, plan and features, confidences equal to float32 rounding (a batched matrix
    product may differ from a single one in the last bit, so intents whose confidences tie
    to that precision may trade places in the ranking)."""
    def rest(result: dict) -> dict:
        return {k: v for k, v in result.items() if k not in ("intent", "intent_ranking")}

    ranked, ranked_alone = answer["intent_ranking"], alone["intent_ranking"]
    return (rest(answer) == rest(alone)
            and answer["intent"]["name"] == alone["intent"]["name"]
            and abs(answer["intent"]["confidence"] - alone["intent"]["confidence"]) < tolerance
            and len(ranked) == len(ranked_alone)
            and all(abs(a["confidence"] - b["confidence"]) < tolerance
                    for a, b in zip(ranked, ranked_alone))
            and all(a["name"] == b["name"] or abs(a["confidence"] - b["confidence"]) < tolerance
                    for a, b in zip(ranked, ranked_alone)))


def free_port(host: str = "127.0.0.1") -> int:
    """A free TCP port on ``host``."""
    import socket

    with socket.socket() as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


def start_server(model_dir: Path, log: Path, host: str = "127.0.0.1", extra: tuple = ()):
    """``mmintent serve`` of ``model_dir`` in a subprocess, healthy; returns (process, base
    URL). The caller terminates the process."""
    import subprocess
    import sys
    import time

    import httpx

    port = free_port(host)
    sink = log.open("w")
    process = subprocess.Popen(
        [sys.executable, "-m", "mmintent", "serve", "--model", str(model_dir), "--host", host,
         "--port", str(port), *extra], stdout=sink, stderr=subprocess.STDOUT)
    base = f"http://{host}:{port}"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"server exited with {process.returncode}: {log.read_text()}")
        try:
            if httpx.get(f"{base}/health", timeout=1.0).status_code == 200:
                return process, base
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    process.terminate()
    raise RuntimeError("server did not become healthy")


@contextlib.contextmanager
def running_server(model_dir: Path, log: Path, extra: tuple = ()):
    """``start_server`` as a context: yields the base URL, stops the server on exit, and
    checks that its log holds no traceback."""
    process, base = start_server(model_dir, log, extra=extra)
    try:
        yield base
    finally:
        process.terminate()
        process.wait(timeout=30)
    text = log.read_text()
    assert "Traceback" not in text, text


class ThreadServer:
    """uvicorn serving ``app`` in a thread of the test process, on a free loopback port (for
    apps built in the test, e.g. around a wrapped model); ``with`` yields the base URL."""

    def __init__(self, app, host: str = "127.0.0.1") -> None:
        import threading

        import uvicorn

        self.host, self.port = host, free_port(host)
        # a long keep-alive: a loaded test machine must not close a pooled connection between
        # two requests of one test (the client would see "disconnected without a response")
        self.server = uvicorn.Server(uvicorn.Config(app, host=host, port=self.port,
                                                    log_level="critical",
                                                    timeout_keep_alive=120))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> str:
        import time

        import httpx

        self.thread.start()
        base = f"http://{self.host}:{self.port}"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{base}/health", timeout=1.0).status_code == 200:
                    return base
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
        self.__exit__()
        raise RuntimeError("in-process server did not become healthy")

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)
