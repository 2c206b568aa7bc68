"""What each piece of DIET-M's robust default buys, cheaply: DIET-M trained on a subset with
each recipe for a few epochs, each scored by ``mmintent robustness`` on the subset's test rows.

    python benchmarks/bench_robustness_recipes.py --data data/full --out /tmp/recipes
        [--train-fraction 0.25] [--valid-fraction 0.2] [--test-fraction 0.25] [--epochs 8]
        [--recipes paper,...] [--everyday-set dev|test] [--also-everyday-test] [--reuse]

Recipes: ``paper`` (the paper's preset: punctuation tokens, no augmentation), ``bare``
(punctuation dropped only), ``spoken-bare`` (punctuation dropped, spoken re-wordings and
recogniser errors, no short forms), ``no-punctuation`` (that preset: + short spoken forms),
``default`` (DIET-M's defaults: punctuation tokens kept, half of the texts replaced by spoken
variants), ``default-70`` (70 % of the texts), ``default+scene`` (+ perceived-scene jitter).
Prints one line per recipe: accuracy on the subset's valid rows, on its test rows typed, in
recogniser form and with 10 % word errors, on the everyday set (``--everyday-set``: the
development set by default, the one augmentation is tuned against) as written and with 10 %
word errors, with ``--also-everyday-test`` on the everyday test set as written, and at
0.05 m position noise (with the label rule's own accuracy there). ``--reuse`` scores a
recipe's model folder left by an earlier run instead of training it again.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from mmintent.evaluation.evaluate import evaluate
from mmintent.evaluation.robustness import Perturbation, robustness
from mmintent.reproduction.reproduce import subsample_annotations
from mmintent.training.training import train

RECIPES: dict[str, tuple[str | None, dict]] = {
    "paper": ("paper", {}),
    "bare": ("paper", {"features": {"punctuation": False}}),  # punctuation dropped only
    "spoken-bare": ("no-punctuation", {"training": {"augment_short": 0.0}}),
    "no-punctuation": ("no-punctuation", {}),
    "default": (None, {}),
    "default-70": (None, {"training": {"augment_text_share": 0.7}}),
    "default+scene": (None, {"training": {"augment_scene_share": 0.3,
                                          "augment_position_m": 0.03,
                                          "augment_heading_deg": 3.0}}),
}
CHOSEN = (Perturbation("typed", 0.0), Perturbation("recogniser form", 0.0),
          Perturbation("recogniser errors", 0.1), Perturbation("position noise", 0.05))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="prepared dataset folder")
    parser.add_argument("--out", type=Path, required=True, help="scratch folder")
    parser.add_argument("--train-fraction", type=float, default=0.25)
    parser.add_argument("--valid-fraction", type=float, default=0.2)
    parser.add_argument("--test-fraction", type=float, default=0.25)
    parser.add_argument("--epochs", type=int, default=8)
    parser.add_argument("--recipes", default=",".join(RECIPES))
    parser.add_argument("--everyday-set", default="dev",
                        help="everyday set scored: dev (default), test or a commands file")
    parser.add_argument("--also-everyday-test", action="store_true",
                        help="score the everyday test set as well (once, for the final figure)")
    parser.add_argument("--reuse", action="store_true",
                        help="score a recipe's existing model folder instead of training it")
    args = parser.parse_args()
    unknown = [name for name in args.recipes.split(",") if name not in RECIPES]
    if unknown:
        parser.error(f"unknown recipe {unknown[0]!r}: expected some of {', '.join(RECIPES)}")

    subset = args.out / "data"
    subset.mkdir(parents=True, exist_ok=True)
    for split, fraction in (("train", args.train_fraction), ("valid", args.valid_fraction),
                            ("test", args.test_fraction)):
        frame = pd.read_parquet(args.data / f"{split}.parquet")
        subsample_annotations(frame, fraction, 0).to_parquet(subset / f"{split}.parquet",
                                                             index=False)
    lines = [f"{'recipe':16}{'valid':>8}{'typed':>8}{'recog.':>8}{'10% err':>8}"
             f"{'ev. ' + args.everyday_set[:5]:>11}{'10% err':>8}"
             + (f"{'ev. test':>9}" if args.also_everyday_test else "")
             + f"{'0.05 m':>8}{'rule':>7}{'train s':>9}"]
    for name in args.recipes.split(","):
        preset, overrides = RECIPES[name]
        model_dir = args.out / name
        seconds = float("nan")
        if not (args.reuse and (model_dir / "config.json").is_file()):
            seconds = train("diet-m", subset, model_dir, seed=0, epochs=args.epochs,
                            progress=False, overrides=overrides, preset=preset).train_seconds
        valid = evaluate(model_dir, subset / "valid.parquet").metrics["accuracy"]
        report = robustness([model_dir], subset / "test.parquet", perturbations=CHOSEN,
                            everyday_set=args.everyday_set)
        scores = list(report.scores)
        if args.also_everyday_test:
            scores += robustness([model_dir], subset / "test.parquet", perturbations=(),
                                 everyday_set="test").scores
        by = {(s.data, s.perturbation): s.accuracy for s in scores}
        rule = {(s.data, s.perturbation): s.rule_accuracy for s in scores}
        test, everyday = "test.parquet", next(s.data for s in report.scores
                                              if s.data != "test.parquet")
        lines.append(
            f"{name:16}{valid:>8.4f}{by[(test, 'typed')]:>8.4f}"
            f"{by[(test, 'recogniser form')]:>8.4f}{by[(test, 'recogniser errors 10 %')]:>8.4f}"
            f"{by[(everyday, 'typed')]:>11.4f}{by[(everyday, 'recogniser errors 10 %')]:>8.4f}"
            + (f"{by[('everyday', 'typed')]:>9.4f}" if args.also_everyday_test else "")
            + f"{by[(test, 'position noise 0.05 m')]:>8.4f}"
            f"{rule[(test, 'position noise 0.05 m')]:>7.4f}{seconds:>9.0f}")
        print(lines[-1], flush=True)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
