"""How long ``mmintent reproduce`` (the full sweep) takes on this machine, estimated from one
measured epoch per model family.

    python benchmarks/bench_reproduce.py --data data/full --out /tmp/bench-reproduce
        [--seeds 3] [--jobs 2]

Trains MLP-M and DIET-M for one epoch each on ``--data`` (a prepare output at 100 %
augmentation), times the epoch and the evaluation of the test split, and extrapolates every
run of the sweep: the model's default maximum epochs (an upper bound: early stopping may end
sooner) times the epoch time scaled by the run's train rows (lower augmentation ratios have
fewer: the multi-intent rows of the non-augmented annotations go). MLP uses MLP-M's epoch time
and DIET uses DIET-M's (they differ only in the head).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd

from mmintent.evaluation.evaluate import evaluate
from mmintent.reproduction.reproduce import ReproduceSettings, plan_runs
from mmintent.training.training import train, train_defaults


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="folder with train/valid/test")
    parser.add_argument("--out", type=Path, required=True, help="scratch folder for the models")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time to estimate for")
    args = parser.parse_args()

    train_frame = pd.read_parquet(args.data / "train.parquet", columns=["multi_intent"])
    rows_full, multi_rows = len(train_frame), int(train_frame["multi_intent"].sum())
    measured = {}
    for model in ("mlp-m", "diet-m"):
        result = train(model, args.data, args.out / model, seed=0, epochs=1, progress=False)
        started = time.perf_counter()
        evaluate(args.out / model, args.data / "test.parquet")
        measured[model] = (result.train_seconds, time.perf_counter() - started)
        print(f"{model}: one epoch on {rows_full} train rows (with validation) "
              f"{result.train_seconds:.1f} s; test evaluation {measured[model][1]:.1f} s")
    family = {"mlp": "mlp-m", "mlp-m": "mlp-m", "diet": "diet-m", "diet-m": "diet-m"}

    total, per_setting = 0.0, {}
    for spec in plan_runs(ReproduceSettings(seeds=args.seeds)):
        if spec.model == "majority":
            continue
        rows = rows_full - multi_rows * (1 - spec.augment_pct / 100)
        epoch_s, eval_s = measured[family[spec.model]]
        seconds = train_defaults(spec.model).epochs * epoch_s * rows / rows_full + eval_s
        per_setting[(spec.model, spec.augment_pct)] = seconds
        total += seconds
    print("\nupper bound per run (all default epochs):")
    for (model, pct), seconds in per_setting.items():
        print(f"  {model:7} {pct:5g} %: {train_defaults(model).epochs:3d} epochs, "
              f"{seconds / 60:6.1f} min")
    print(f"\nfull sweep, {args.seeds} seed(s), {len(per_setting) * args.seeds} learned runs: "
          f"at most {total / 3600:.1f} h on this machine (early stopping shortens it)")
    print(f"with --jobs {args.jobs}: about {total / 3600 / args.jobs:.1f} h if {args.jobs} runs of "
          f"one thread each keep the measured speed (they share memory bandwidth, so a little "
          f"more)")


if __name__ == "__main__":
    main()
