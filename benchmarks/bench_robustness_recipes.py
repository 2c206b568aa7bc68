"""What each piece of DIET-M's robust default buys, cheaply: DIET-M trained on a subset with
each recipe for a few epochs, each scored by ``mmintent robustness`` on the subset's test rows.

    python benchmarks/bench_robustness_recipes.py --data data/full --out /tmp/recipes
        [--train-fraction 0.25] [--valid-fraction 0.2] [--test-fraction 0.25] [--epochs 8]
        [--recipes paper,...]

Recipes: ``paper`` (the paper's preset: punctuation tokens, no augmentation), ``bare``
(punctuation dropped only), ``spoken-bare`` (punctuation dropped, spoken re-wordings and
recogniser errors, no short forms), ``no-punctuation`` (that preset: + short spoken forms),
``default`` (DIET-M's defaults: punctuation tokens kept, half of the texts replaced by spoken
variants), ``default-70`` (70 % of the texts), ``default+scene`` (+ perceived-scene jitter).
Prints one line per recipe: typed, recogniser form, 10 % word errors, everyday set,
0.05 m position noise (with the label rule's own accuracy there).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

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
    args = parser.parse_args()

    subset = args.out / "data"
    subset.mkdir(parents=True, exist_ok=True)
    for split, fraction in (("train", args.train_fraction), ("valid", args.valid_fraction),
                            ("test", args.test_fraction)):
        frame = pd.read_parquet(args.data / f"{split}.parquet")
        subsample_annotations(frame, fraction, 0).to_parquet(subset / f"{split}.parquet",
                                                             index=False)
    lines = [f"{'recipe':16}{'typed':>8}{'recog.':>8}{'10% err':>8}{'everyday':>9}"
             f"{'0.05 m':>8}{'rule':>7}{'train s':>9}"]
    for name in args.recipes.split(","):
        preset, overrides = RECIPES[name]
        result = train("diet-m", subset, args.out / name, seed=0, epochs=args.epochs,
                       progress=False, overrides=overrides, preset=preset)
        report = robustness([args.out / name], subset / "test.parquet", perturbations=CHOSEN)
        by = {(s.data, s.perturbation): s for s in report.scores}
        test, noisy = "test.parquet", by[("test.parquet", "position noise 0.05 m")]
        lines.append(
            f"{name:16}{by[(test, 'typed')].accuracy:>8.4f}"
            f"{by[(test, 'recogniser form')].accuracy:>8.4f}"
            f"{by[(test, 'recogniser errors 10 %')].accuracy:>8.4f}"
            f"{by[('everyday', 'typed')].accuracy:>9.4f}{noisy.accuracy:>8.4f}"
            f"{noisy.rule_accuracy:>7.4f}{result.train_seconds:>9.0f}")
        print(lines[-1], flush=True)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
