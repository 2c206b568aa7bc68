"""Latency of one in-process prediction, one thread: p50 / p90 / p99 over many commands.

    python benchmarks/bench_predict.py --model MODEL_DIR --data data/full/test.parquet
        [--n 2000]

Each call is ``IntentClassifier.predict(text, features)`` on a row of the file, texts in file
order (so most texts are new to the featurisation cache, as for live commands); also the
throughput of ``predict_batch`` on the whole file. A calibrated folder (``mmintent
calibrate``) is timed with its decisions (the stop rule, the out-of-scope detector, the
thresholds), and again without its detector, to show what the decisions cost. A model with
an answer path (``mmintent.models.answer``: DIET and DIET-M in NumPy) is timed on it and again
on the torch path it replaces.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from mmintent.models.classifier import IntentClassifier


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True, help="model folder")
    parser.add_argument("--data", type=Path, required=True, help="Parquet file of rows")
    parser.add_argument("--n", type=int, default=2000, help="number of single predictions")
    args = parser.parse_args()

    torch.set_num_threads(1)
    frame = pd.read_parquet(args.data, columns=["text", "features"])
    texts = list(frame["text"])
    features = np.stack(frame["features"].to_numpy())
    started = time.perf_counter()
    classifier = IntentClassifier.load(args.model)
    print(f"model {classifier.name} loaded in {time.perf_counter() - started:.2f} s")
    detector = classifier.detector
    print(f"calibrated: {classifier.calibration.details is not None}, out-of-scope detector: "
          f"{detector is not None}")
    answer = classifier.answer
    path = "answer path (NumPy)" if answer is not None else "torch"
    runs = [(f"with its decisions, {path}", detector, answer)]
    if detector is not None:
        runs.append((f"without the detector, {path}", None, answer))
    if answer is not None:
        runs.append(("with its decisions, torch path", detector, None))
    for label, used, answer_path in runs:
        classifier.detector, classifier.answer = used, answer_path
        classifier.clear_caches()
        for i in range(20):  # warm-up, not timed
            classifier.predict(texts[-1 - i], features[-1 - i])
        times, cpu_times = [], []
        for i in range(min(args.n, len(texts) - 20)):
            start, cpu_start = time.perf_counter(), time.thread_time()
            classifier.predict(texts[i], features[i])
            times.append(time.perf_counter() - start)
            cpu_times.append(time.thread_time() - cpu_start)
        ms, cpu_ms = np.array(times) * 1000, np.array(cpu_times) * 1000
        print(f"predict() {label}: {len(ms)} calls, one thread: p50 "
              f"{np.percentile(ms, 50):.2f} ms, p90 {np.percentile(ms, 90):.2f} ms, "
              f"p99 {np.percentile(ms, 99):.2f} ms, max {ms.max():.2f} ms")
        # the thread's CPU time: the work itself, without the waits for a core of a busy machine
        print(f"  CPU time of the calling thread: p50 {np.percentile(cpu_ms, 50):.2f} ms, "
              f"p90 {np.percentile(cpu_ms, 90):.2f} ms (load average "
              f"{' '.join(f'{v:.1f}' for v in os.getloadavg())})")
    classifier.detector, classifier.answer = detector, answer
    classifier.clear_caches()
    start = time.perf_counter()
    classifier.predict_batch(texts, features)
    seconds = time.perf_counter() - start
    print(f"predict_batch(): {len(texts)} rows in {seconds:.2f} s "
          f"({len(texts) / seconds:.0f} rows/s, one thread)")


if __name__ == "__main__":
    main()
