"""Entities and grounding in real ALFRED rooms, on a prepared dataset's test split.

    python benchmarks/eval_grounding.py --data data/full [--model models/diet-m] [--limit N]

Prints entity P/R/F1 per role (exact spans), grounding accuracy for the target and the
receptacle (type right; object right with one or several objects of its type, the words' cues
against the nearest-object baseline, ask answers apart) and, with a model, the end-to-end plan
accuracy. See mmintent.evaluation.grounding.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import pandas as pd

from mmintent.data.rooms import read_rooms
from mmintent.evaluation.grounding import evaluate_grounding


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/full"))
    parser.add_argument("--split", default="test")
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--limit", type=int, default=None, help="first N rows only")
    args = parser.parse_args()
    rows = pd.read_parquet(args.data / f"{args.split}.parquet")
    if args.limit:
        rows = rows.iloc[:args.limit]
    rooms = read_rooms(args.data / "rooms.parquet")
    classifier = None
    if args.model is not None:
        import torch
        torch.set_num_threads(1)
        from mmintent.models.classifier import IntentClassifier
        classifier = IntentClassifier.load(args.model)
    started = time.perf_counter()
    report = evaluate_grounding(rows, rooms, classifier)
    report["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
