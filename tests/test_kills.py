"""Kill tests: ``train`` and ``reproduce`` killed (SIGKILL) at random points, including while a
model folder is being saved, never leave a folder that loads as complete but is not, always
resume or report cleanly, and never lose a file of the user's.

The commands run as real subprocesses of the real code; a small wrapper only slows
``safetensors`` saving down (and says when it starts), so that a kill can land inside it.
The reproduce test (about 2 minutes) is marked slow.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from mmintent.models.classifier import IntentClassifier
from mmintent.training.training import train

FIXTURE = Path(__file__).parent / "fixtures" / "alfred"
SRC = Path(__file__).parent.parent / "src"

SLOW_SAVES = """
import os, sys, time
import safetensors.torch as st
original = st.save_file
def slow_save(*args, **kwargs):
    print("SAVING", file=sys.stderr, flush=True)
    time.sleep(float(os.environ["SAVE_PAUSE"]))
    original(*args, **kwargs)
    time.sleep(float(os.environ["SAVE_PAUSE"]))
st.save_file = slow_save
"""
TRAIN = SLOW_SAVES + "from mmintent.cli import main\nsys.exit(main(sys.argv[1:]))\n"
SWEEP = SLOW_SAVES + """
from pathlib import Path
from mmintent.reproduction import reproduce as rp
tiny = {"model": {"transformer_layers": 1, "transformer_size": 32, "num_heads": 2,
                  "dense_dimension": 32}}
settings = rp.ReproduceSettings(seeds=1, quick=True, epochs=1,
                                overrides={"diet": tiny, "diet-m": tiny})
rp.run_sweep(Path(sys.argv[1]), Path(sys.argv[2]), settings, progress=False)
"""
TIMING = ("train_seconds", "seconds_to_best", "predict_seconds")


def start(script: str, *args: str, pause: float = 0.3) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(SRC), "SAVE_PAUSE": str(pause)}
    return subprocess.Popen([sys.executable, "-c", script, *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def kill_when(process: subprocess.Popen, seconds: float, after_saving: bool = False) -> bool:
    """SIGKILL ``process`` ``seconds`` after start (or after it says it is saving); whether
    it was still running then."""
    if after_saving:
        for line in process.stderr:
            if "SAVING" in line:
                break
    time.sleep(seconds)
    alive = process.poll() is None
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    return alive


def loads_whole(folder: Path) -> str:
    """The name of the model in ``folder``, which must load (every file of one save)."""
    return IntentClassifier.load(folder).name


def test_train_killed_while_saving_keeps_the_old_model_whole(tiny_data_dir, tmp_path):
    out = tmp_path / "model"
    train("mlp-m", tiny_data_dir, out, epochs=1, progress=False)
    old_weights = (out / "model.safetensors").read_bytes()
    rng = random.Random(12)
    for attempt in range(2):
        process = start(TRAIN, "train", "--model", "mlp", "--data", str(tiny_data_dir),
                        "--out", str(out), "--epochs", "1", "--quiet", "--force", pause=0.4)
        assert kill_when(process, rng.uniform(0.0, 0.7), after_saving=True)
        assert loads_whole(out) == "mlp-m", attempt  # the old model, not a mixture
        assert (out / "model.safetensors").read_bytes() == old_weights
    # a partial folder never passes for the model, and a new train replaces it cleanly
    leftovers = [p for p in tmp_path.iterdir() if p.name != "model"]
    assert all(p.name.startswith(".model.partial-") for p in leftovers), leftovers
    done = subprocess.run([sys.executable, "-m", "mmintent", "train", "--model", "mlp",
                           "--data", str(tiny_data_dir), "--out", str(out), "--epochs", "1",
                           "--quiet"], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(SRC)})
    assert done.returncode == 2 and "--force" in done.stderr  # it reports, never overwrites


def test_train_killed_at_random_points_leaves_a_whole_model_or_none(tiny_data_dir, tmp_path):
    rng = random.Random(7)
    for attempt in range(4):
        out = tmp_path / f"model{attempt}"
        process = start(TRAIN, "train", "--model", "mlp-m", "--data", str(tiny_data_dir),
                        "--out", str(out), "--epochs", "2", "--quiet", pause=0.2)
        kill_when(process, rng.uniform(1.0, 12.0))
        if out.exists():
            assert loads_whole(out) == "mlp-m"


@pytest.fixture(scope="module")
def reference_sweep(tmp_path_factory) -> pd.DataFrame:
    out = tmp_path_factory.mktemp("reference_sweep")
    done = subprocess.run([sys.executable, "-c", SWEEP, str(FIXTURE), str(out)],
                          env={**os.environ, "PYTHONPATH": str(SRC), "SAVE_PAUSE": "0"},
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return pd.read_csv(out / "results.csv").drop(columns=list(TIMING))


def _check_killed_sweep(out: Path) -> None:
    """Whatever a killed sweep left: each model folder loads whole, each record parses."""
    for model in (out / "runs").glob("*/model"):
        loads_whole(model)
    for record in [*out.glob("runs/*/*.json"), *out.glob("runs/*/eval/metrics.json"),
                   *out.glob("data/*/reproduce_data.json"), *out.glob("results.json")]:
        json.loads(record.read_text())


@pytest.mark.slow
def test_reproduce_killed_at_random_points_resumes_to_the_same_results(reference_sweep,
                                                                       tmp_path):
    out = tmp_path / "sweep"
    rng = random.Random(3)
    mine = []
    for delay in (rng.uniform(4.0, 10.0), rng.uniform(10.0, 25.0)):
        process = start(SWEEP, str(FIXTURE), str(out), pause=0.2)
        kill_when(process, delay)
        _check_killed_sweep(out)
        for folder in [out / "data" / "aug100", *sorted((out / "runs").glob("*"))[:1]]:
            if folder.is_dir():
                note = folder / "my_notes.txt"
                note.write_text("the user's")
                mine.append(note)
    finished = sorted((out / "runs").glob("*/eval/metrics.json"))
    if finished:  # a record truncated by a kill in an older version: the run is redone
        finished[0].write_text(finished[0].read_text()[:40])
    # resumed from another spelling of the same folder
    done = subprocess.run([sys.executable, "-c", SWEEP, str(FIXTURE),
                           os.path.relpath(out, tmp_path)], cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(SRC), "SAVE_PAUSE": "0"},
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    results = pd.read_csv(out / "results.csv").drop(columns=list(TIMING))
    pd.testing.assert_frame_equal(results, reference_sweep)
    for note in mine:
        assert note.read_text() == "the user's", note
