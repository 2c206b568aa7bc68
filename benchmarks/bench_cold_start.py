"""Cold start: from a new process to the first answer, by stage.

    python benchmarks/bench_cold_start.py [--model MODEL_DIR] [--runs 5]

Two measurements, each in fresh processes (``--runs`` of each, median and min printed):
- ``mmintent predict "pick up the book" --scene docs/examples/scene.json`` as a process, from
  the spawn to its exit (``python -m mmintent``, so the code of this checkout's ``src/`` runs);
- a process that calls ``IntentClassifier.load()`` and then ``predict`` once, with its stages:
  the interpreter's start (spawn to the first line of the script), the imports
  (``mmintent.models.classifier``, which brings torch), ``load`` (the folder, and spaCy's
  import and pipeline for the dense features), the first answer, and the total to the first
  answer. Each stage in wall time and in CPU time of the process (on a busy machine the wall
  time includes waiting for a core; the CPU time much less so), and which path answered
  (``mmintent.models.answer``: NumPy, no torch or spaCy imported; or torch).
Also ``mmintent --version`` as a process (no model, no torch). The processes are timed in
wall time and in their CPU time (user + system). Without ``--model``, the bundled model;
``--torch`` sets MMINTENT_ANSWER_PATH=torch (the path before the NumPy one). The machine's load average is printed beside the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parent.parent
SCENE = REPOSITORY / "docs" / "examples" / "scene.json"
COMMAND = "pick up the book"

# The child of the API measurement: timestamps (wall, CPU) after each stage, as JSON.
CHILD = r"""
import json, sys, time
marks = [("start", time.time(), time.process_time())]
from mmintent.models.classifier import IntentClassifier
marks.append(("imports", time.time(), time.process_time()))
model = IntentClassifier.load(sys.argv[1] if len(sys.argv) > 1 else None)
marks.append(("load", time.time(), time.process_time()))
prediction = model.predict(sys.argv[2] if len(sys.argv) > 2 else "pick up the book",
                           [0.316, 2.5, 2.766, 108.435])
marks.append(("first answer", time.time(), time.process_time()))
print(json.dumps({"marks": marks, "intent": prediction.intent,
                  "path": "numpy" if model.answer is not None else "torch",
                  "imported": [m for m in ("torch", "spacy") if m in sys.modules]}))
"""


ENVIRONMENT: dict[str, str] = {}  # set by --torch


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPOSITORY / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env.update(ENVIRONMENT)
    return env


def _process_seconds(command: list[str]) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of one run of ``command``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.time()
    done = subprocess.run(command, capture_output=True, text=True, env=_environment(),
                          timeout=600)
    seconds = time.time() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return seconds, cpu


LAST: dict[str, object] = {}  # the path and the imports of the last API process


def _api_stages(model: str | None) -> dict[str, tuple[float, float]]:
    """Stage -> (wall seconds, CPU seconds) of one fresh process."""
    command = [sys.executable, "-c", CHILD] + ([model, COMMAND] if model else [])
    spawned = time.time()
    done = subprocess.run(command, capture_output=True, text=True, env=_environment(),
                          timeout=600)
    if done.returncode != 0:
        raise SystemExit(f"the load + predict process failed:\n{done.stderr}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    marks = result["marks"]
    LAST.update(path=result["path"], imported=result["imported"])
    stages = {"interpreter start": (marks[0][1] - spawned, marks[0][2])}
    for (_, wall0, cpu0), (name, wall1, cpu1) in zip(marks, marks[1:]):
        stages[name] = (wall1 - wall0, cpu1 - cpu0)
    stages["to the first answer"] = (marks[-1][1] - spawned, marks[-1][2])
    return stages


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=str, default=None,
                        help="model folder (default: the bundled model)")
    parser.add_argument("--runs", type=int, default=5, help="fresh processes per measurement")
    parser.add_argument("--torch", action="store_true",
                        help="answer with the torch model and spaCy (MMINTENT_ANSWER_PATH=torch)")
    args = parser.parse_args()
    if args.torch:
        ENVIRONMENT["MMINTENT_ANSWER_PATH"] = "torch"

    print(f"machine: {os.cpu_count()} cores, load average "
          f"{' '.join(f'{v:.1f}' for v in os.getloadavg())} (1, 5, 15 min)")
    print(f"model: {args.model or 'bundled'}; {args.runs} fresh processes per measurement; "
          "seconds, median (min)")
    _api_stages(args.model)  # one unmeasured run: the files in the page cache, as on a robot

    runs = [_api_stages(args.model) for _ in range(args.runs)]
    print("\nIntentClassifier.load() + first predict, by stage:      wall            CPU")
    print(f"  (answered on the {LAST['path']} path; torch or spaCy imported: "
          f"{', '.join(LAST['imported']) or 'neither'})")
    for stage in runs[0]:
        wall = [run[stage][0] for run in runs]
        cpu = [run[stage][1] for run in runs]
        print(f"  {stage:<22s} {statistics.median(wall):7.3f} ({min(wall):.3f})"
              f"   {statistics.median(cpu):7.3f} ({min(cpu):.3f})")

    model_args = ["--model", args.model] if args.model else []
    predict = [sys.executable, "-m", "mmintent", "predict", *model_args, COMMAND,
               "--scene", str(SCENE)]
    version = [sys.executable, "-m", "mmintent", "--version"]
    for name, command in (("mmintent predict (process, spawn to exit)", predict),
                          ("mmintent --version (process)", version)):
        timed = [_process_seconds(command) for _ in range(args.runs)]
        wall, cpu = [w for w, _ in timed], [c for _, c in timed]
        print(f"\n{name}: wall {statistics.median(wall):.3f} s ({min(wall):.3f}), CPU "
              f"{statistics.median(cpu):.3f} s ({min(cpu):.3f})")
    print(f"load average after: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
