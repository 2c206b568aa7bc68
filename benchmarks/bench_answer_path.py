"""The answer path against the torch path, row by row, and against another model folder.

    python benchmarks/bench_answer_path.py --model MODEL_DIR --data DATA_DIR [--n N]
        [--against OTHER_MODEL_DIR]

For every row of DATA_DIR/test.parquet and DATA_DIR/out_of_scope_test.parquet (the first N of
each with ``--n``), ``IntentClassifier.predict`` on the answer path (NumPy, no torch or spaCy:
``mmintent.models.answer``) and on the torch path (the torch model and spaCy's tok2vec):
rows with the same intent, decision and ranking, the largest difference of a confidence and of
the out-of-scope score, and the per-call time of each path. With ``--against``, the decisions
of another folder of the same model (e.g. before its detector was stored in float16) on the
same rows, on the answer path: how many rows change, and from which decision to which.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from mmintent.data.out_of_scope import load_out_of_scope, split_file
from mmintent.models.classifier import IntentClassifier


def _rows(data: Path, n: int | None) -> list[tuple[str, str, np.ndarray]]:
    frame = pd.read_parquet(data / "test.parquet", columns=["text", "features"])
    rows = [("test", t, f) for t, f in zip(frame["text"], np.stack(frame["features"]))][:n]
    oos = load_out_of_scope(data / split_file("test"))
    return rows + [("out of scope", t, f) for t, f in zip(oos.texts, oos.features)][:n]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True, help="model folder")
    parser.add_argument("--data", type=Path, required=True,
                        help="dataset folder with test.parquet and out_of_scope_test.parquet")
    parser.add_argument("--n", type=int, default=None, help="rows of each file (all)")
    parser.add_argument("--against", type=Path, default=None, help="another model folder")
    args = parser.parse_args()

    rows = _rows(args.data, args.n)
    fast, slow = IntentClassifier.load(args.model), IntentClassifier.load(args.model)
    if fast.answer is None:
        raise SystemExit(f"{args.model}: this model has no answer path")
    slow.answer = None
    other = IntentClassifier.load(args.against) if args.against else None
    same = Counter()
    worst_confidence = worst_oos = 0.0
    times = {"answer path": [], "torch path": []}
    changes: Counter = Counter()
    for kind, text, features in rows:
        started = time.perf_counter()
        answer = fast.predict(text, features)
        times["answer path"].append(time.perf_counter() - started)
        started = time.perf_counter()
        reference = slow.predict(text, features)
        times["torch path"].append(time.perf_counter() - started)
        same[kind, "intent"] += answer.intent == reference.intent
        same[kind, "decision"] += answer.decision == reference.decision
        same[kind, "ranking"] += [n for n, _ in answer.ranking] == [n for n, _ in reference.ranking]
        same[kind, "rows"] += 1
        worst_confidence = max(worst_confidence, max(
            abs(a - b) for (_, a), (_, b) in zip(answer.ranking, reference.ranking)))
        if answer.out_of_scope_score is not None:
            worst_oos = max(worst_oos, abs(answer.out_of_scope_score
                                           - reference.out_of_scope_score))
        if other is not None:
            before = other.predict(text, features)
            if (before.decision, before.intent) != (answer.decision, answer.intent):
                changes[kind, before.decision, answer.decision] += 1
    print(f"model {args.model}: {len(rows)} rows of {args.data}")
    for kind in ("test", "out of scope"):
        n = same[kind, "rows"]
        print(f"  {kind:<13s} {n:6d} rows: same intent {same[kind, 'intent']}, same decision "
              f"{same[kind, 'decision']}, same ranking {same[kind, 'ranking']}")
    print(f"  largest confidence difference {worst_confidence:.2e}, largest out-of-scope "
          f"score difference {worst_oos:.2e}")
    for name, values in times.items():
        ms = np.array(values) * 1000
        print(f"  {name}: p50 {np.percentile(ms, 50):.2f} ms, p99 {np.percentile(ms, 99):.2f} ms")
    if other is not None:
        total = sum(changes.values())
        print(f"against {args.against}: {total} of {len(rows)} rows change decision or intent")
        for (kind, before, after), count in sorted(changes.items()):
            print(f"  {kind}: {before} -> {after}: {count}")


if __name__ == "__main__":
    main()
