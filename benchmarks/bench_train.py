"""Training time of a model with its default settings (DIET-M unless told otherwise).

    python benchmarks/bench_train.py --data data/full --out /tmp/diet-m [--model diet-m]
        [--seed 0] [--test data/full/test.parquet]

Prints the seconds until the best validation accuracy, the total seconds, the time per epoch,
the time spent reading and featurising the data and, with --test, the test accuracy of the
saved (best) model.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from mmintent.models.classifier import IntentClassifier
from mmintent.training.training import train


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="folder with train/valid.parquet")
    parser.add_argument("--out", type=Path, required=True, help="model folder to write")
    parser.add_argument("--model", default="diet-m")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--test", type=Path, default=None, help="Parquet file to score after")
    args = parser.parse_args()

    started = time.perf_counter()
    result = train(args.model, args.data, args.out, seed=args.seed, progress=False)
    wall = time.perf_counter() - started
    print(result.summary())
    epoch_seconds = np.diff([0.0] + [h["seconds"] for h in result.history])
    print(f"machine: {platform.processor() or platform.machine()}, {torch.get_num_threads()} "
          f"torch threads outside training, training threads "
          f"{IntentClassifier.load(args.out).config['training']['threads']}")
    print(f"seconds to best valid accuracy: {result.seconds_to_best:.1f} "
          f"(epoch {result.best_epoch}, valid accuracy {result.best_valid_accuracy:.4f})")
    print(f"seconds in all: {result.train_seconds:.1f}; per epoch (incl. validation): "
          f"mean {epoch_seconds.mean():.1f}, min {epoch_seconds.min():.1f}, "
          f"max {epoch_seconds.max():.1f}")
    print(f"seconds of the whole train call (reading, featurising, training, saving): {wall:.1f}; "
          f"before the first epoch: {wall - result.train_seconds:.1f} at most")
    if args.test:
        frame = pd.read_parquet(args.test, columns=["text", "features", "intent"])
        classifier = IntentClassifier.load(args.out)
        predictions = classifier.predict_batch(list(frame["text"]),
                                               np.stack(frame["features"].to_numpy()))
        accuracy = np.mean([p.intent == i for p, i in zip(predictions, frame["intent"])])
        print(f"test accuracy ({args.test}): {accuracy:.4f} on {len(frame)} rows")


if __name__ == "__main__":
    main()
