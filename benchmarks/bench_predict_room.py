"""Latency of one in-process prediction in a real ALFRED room, one thread: the whole answer
(entities, grounding, scene features, the model, the plan on the room's ids) and the
grounding alone, p50 / p90 / p99 over test rows placed in their rooms; then the same rows
without their rooms (``predict`` with each row's scene features), the classifier's caches
emptied first, so that both runs meet each text new as often.

    python benchmarks/bench_predict_room.py --model MODEL_DIR --data data/full [--n 2000]

The scenes are validated before timing (a service validates a request before it answers it).
Wall time and the calling thread's CPU time are both printed: on a busy machine the CPU time
is the work itself, the wall time adds the waits for a core.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from mmintent.data.rooms import read_rooms, room_scene
from mmintent.models.classifier import IntentClassifier
from mmintent.serving.grounding import find_entities, ground, grounded_features
from mmintent.serving.predict import interpret
from mmintent.serving.scene import parse_scene


def _percentiles(seconds: list[float]) -> str:
    ms = np.array(seconds) * 1000
    return (f"p50 {np.percentile(ms, 50):.2f} ms, p90 {np.percentile(ms, 90):.2f} ms, "
            f"p99 {np.percentile(ms, 99):.2f} ms")


def _cpu(seconds: list[float]) -> str:
    ms = np.array(seconds) * 1000
    return f"CPU p50 {np.percentile(ms, 50):.2f} ms, p90 {np.percentile(ms, 90):.2f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True, help="model folder")
    parser.add_argument("--data", type=Path, required=True, help="a prepared dataset folder")
    parser.add_argument("--n", type=int, default=2000, help="number of predictions")
    args = parser.parse_args()

    torch.set_num_threads(1)
    rows = pd.read_parquet(args.data / "test.parquet")
    rows = rows.sample(n=min(args.n + 20, len(rows)), random_state=0)
    rooms = read_rooms(args.data / "rooms.parquet")
    items = [(row.text, parse_scene(room_scene(
        rooms[row.trial_id], (row.agent_x, row.agent_z), row.agent_heading, bool(row.holding),
        (row.target_x, row.target_z)))) for row in rows.itertuples(index=False)]
    scene_features = list(rows["features"])
    sizes = [len(scene.objects) for _, scene in items]
    classifier = IntentClassifier.load(args.model)
    for text, scene in items[:20]:  # warm-up, not timed
        interpret(classifier, text, scene=scene)
    whole, whole_cpu, grounding, grounding_cpu = [], [], [], []
    for text, scene in items[20:]:
        start, cpu = time.perf_counter(), time.thread_time()
        entities = find_entities(text, scene)
        grounded_features(scene, ground(text, scene, entities))
        grounding.append(time.perf_counter() - start)
        grounding_cpu.append(time.thread_time() - cpu)
        start, cpu = time.perf_counter(), time.thread_time()
        interpret(classifier, text, scene=scene)
        whole.append(time.perf_counter() - start)
        whole_cpu.append(time.thread_time() - cpu)
    classifier.clear_caches()
    plain, plain_cpu = [], []
    for (text, _), features in zip(items[20:], scene_features[20:]):
        start, cpu = time.perf_counter(), time.thread_time()
        classifier.predict(text, features)
        plain.append(time.perf_counter() - start)
        plain_cpu.append(time.thread_time() - cpu)
    print(f"rooms of {min(sizes)} to {max(sizes)} objects (median {int(np.median(sizes))}), "
          f"model {classifier.name}, one thread, {len(whole)} test rows "
          f"({len({text for text, _ in items[20:]})} texts)")
    print(f"interpret() in a room: {_percentiles(whole)}; {_cpu(whole_cpu)}")
    print(f"of which entities + grounding + features: {_percentiles(grounding)}; "
          f"{_cpu(grounding_cpu)}")
    print(f"predict() on the same rows without the room: {_percentiles(plain)}; "
          f"{_cpu(plain_cpu)}")
    print(f"load average {' '.join(f'{v:.1f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
