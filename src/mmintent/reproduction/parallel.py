"""Runs of a sweep in parallel worker processes on this machine.

Each worker is a fresh ("spawn") process that trains with one torch thread, so ``jobs``
workers use ``jobs`` cores; a run's settings, and so whether a finished run is reused, do not
depend on how many run at a time.
"""

from __future__ import annotations

import json
import multiprocessing
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from pathlib import Path

from mmintent.reproduction.runs import RunSpec


RunOne = Callable[..., Path]  # run_one(spec, data_dir, runs_dir, progress=...) -> run folder


def _run_in_worker(run_one: RunOne, spec: RunSpec, data_dir: Path, runs_dir: Path,
                   label: str) -> str:
    """One run in a worker process: one torch thread, one log line at its start and end."""
    import torch

    torch.set_num_threads(1)
    started = time.perf_counter()
    print(f"{label} {spec.run_id}: started", file=sys.stderr, flush=True)
    folder = run_one(spec, data_dir, runs_dir, progress=False)
    accuracy = json.loads((folder / "eval" / "metrics.json").read_text())["accuracy"]
    print(f"{label} {spec.run_id}: done in {time.perf_counter() - started:.0f} s, test accuracy "
          f"{accuracy:.4f}", file=sys.stderr, flush=True)
    return spec.run_id


def run_parallel(runs: Sequence[tuple[RunSpec, Path]], runs_dir: Path, jobs: int,
                 run_one: RunOne) -> None:
    """Execute ``runs`` (spec, data folder), in this order, in ``jobs`` worker processes, each
    with ``run_one`` (a module-level function, so that it reaches a spawned worker by name); the
    first failure cancels the runs not started and is raised."""
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
        futures = [pool.submit(_run_in_worker, run_one, spec, data_dir, runs_dir,
                               f"[{number}/{len(runs)}]")
                   for number, (spec, data_dir) in enumerate(runs, start=1)]
        done, pending = wait(futures, return_when=FIRST_EXCEPTION)
        for future in pending:
            future.cancel()
        for future in futures:
            if future in done and future.exception() is not None:
                raise future.exception()  # type: ignore[misc]
