"""When not to act, measured: out-of-scope detection, decisions, calibration and the stop rule
of a calibrated model folder on the environment-disjoint test split.

    python benchmarks/bench_scope.py --model MODEL_DIR --data data/full

Prints, for the test split: AUROC and FPR at 95 % TPR of the out-of-scope detector (and of the
classifier's own top confidence, the "before"), out-of-scope recall at the model's refuse
threshold (refused; not acted on), per source, the share of in-scope rows that lose ``act``,
the 16-way accuracy, ECE (15 bins) before and after calibration, and the stop rule's recall on
the held-out variants of ``tests/data/stop_variants.txt`` with its false stops on the in-scope
test rows. Then the in-scope commands refused for their form: the split's unique texts in
recogniser form (lower case, no punctuation) and the everyday set's rows
(``mmintent.data.everyday``), each refused at the model's refuse threshold.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mmintent.models.classifier import IntentClassifier
from mmintent.evaluation.evaluate import load_evaluation_data
from mmintent.data.out_of_scope import load_out_of_scope, split_file
from mmintent.data.everyday import write_everyday
from mmintent.data.perturbations import recogniser_form
from mmintent.evaluation.scope import evaluate_scope, score_rows, summary_lines
from mmintent.scope.stop import default_rule

STOP_VARIANTS = Path(__file__).resolve().parents[1] / "tests" / "data" / "stop_variants.txt"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True, help="calibrated model folder")
    parser.add_argument("--data", type=Path, required=True, help="prepared data folder")
    parser.add_argument("--split", default="test", help="split to measure on (default test)")
    args = parser.parse_args()

    torch.set_num_threads(1)
    started = time.perf_counter()
    in_scope = load_evaluation_data(args.data / f"{args.split}.parquet")
    out_of_scope = load_out_of_scope(args.data / split_file(args.split))
    classifier = IntentClassifier.load(args.model)
    metrics, _, _ = evaluate_scope(classifier, in_scope.texts, in_scope.features,
                                   in_scope.intents, out_of_scope)
    print(f"model {classifier.name} ({args.model}) on the {args.split} split: "
          f"{metrics['in_scope_rows']:,} in-scope and {metrics['out_of_scope_rows']:,} "
          f"out-of-scope rows")
    for line in summary_lines(metrics):
        print(line)
    print(f"16-way accuracy (whatever the decision): {metrics['accuracy']:.4f}")
    for category, entry in metrics["out_of_scope_by_category"].items():
        print(f"  {category:>34}: {entry['rows']:>6,} rows, refused {entry['refused']:.2%}, "
              f"not acted on {entry['not_acted']:.2%}")
    lines = [line for line in STOP_VARIANTS.read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    stopped = np.array([default_rule().is_stop(line) for line in lines])
    print(f"stop rule: recall {stopped.mean():.4f} on {len(lines)} held-out variants; "
          f"{metrics['false_stops']} false stops on {metrics['in_scope_rows']:,} in-scope rows")
    refused_for_form(classifier, in_scope)
    print(f"({time.perf_counter() - started:.0f} s)")


def refused_for_form(classifier: IntentClassifier, in_scope) -> None:
    """The shares of in-scope commands refused when spoken (recogniser form) and of the
    everyday set's rows, at the model's refuse threshold."""
    refuse = classifier.calibration.thresholds.refuse
    if classifier.detector is None or refuse is None:
        return
    first = {}
    for i, text in enumerate(in_scope.texts):
        first.setdefault(recogniser_form(text), i)
    with tempfile.TemporaryDirectory() as scratch:
        everyday = load_evaluation_data(write_everyday(Path(scratch) / "everyday.parquet"))
    for name, texts, features in (
            ("in recogniser form", list(first), in_scope.features[list(first.values())]),
            ("of the everyday set", everyday.texts, everyday.features)):
        scores = score_rows(classifier, texts, features).out_of_scope
        print(f"in-scope commands {name}: {len(texts):,} texts, refused "
              f"{(scores >= refuse).mean():.2%}")


if __name__ == "__main__":
    main()
