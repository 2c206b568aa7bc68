"""Everyday commands in real rooms of the test split: what the entities and the grounding get
right for what people say.

    python benchmarks/eval_everyday_rooms.py --data data/full [--model src/mmintent/bundled/diet-m]
        [--seed 0] [--rooms-per-command 4] [--out everyday-rooms.json] [--misses 20]

Prints the share of answers whose target, receptacle and origin types are right, that act,
and whose plan ends by putting the target where the command says (or picking it up), over all
answers, those that send the target to the person who speaks, and those while holding; then
the first misses. See mmintent.evaluation.everyday_rooms.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mmintent.evaluation.everyday_rooms import (
    FIGURES, ROOMS_PER_COMMAND, evaluate_everyday_rooms, read_commands,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("data/full"),
                        help="a prepared dataset folder (its rooms.parquet)")
    parser.add_argument("--model", type=Path, default=None,
                        help="model folder (default: the bundled DIET-M)")
    parser.add_argument("--commands", type=Path, default=None,
                        help="a commands file of the same format (default: the packaged set)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rooms-per-command", type=int, default=ROOMS_PER_COMMAND)
    parser.add_argument("--out", type=Path, default=None, help="write every figure and miss")
    parser.add_argument("--misses", type=int, default=20, help="misses to print")
    args = parser.parse_args()
    from mmintent.bundled import BUNDLED_DIR
    from mmintent.models.classifier import IntentClassifier

    classifier = IntentClassifier.load(args.model or BUNDLED_DIR)
    report = evaluate_everyday_rooms(classifier, args.data / "rooms.parquet",
                                     read_commands(args.commands), args.seed,
                                     args.rooms_per_command)
    print(f"{report['placed_commands']} of {report['commands']} commands placed, up to "
          f"{report['rooms_per_command']} test rooms each (seed {report['seed']})")
    print(f"{'answers':24} {'n':>5} " + " ".join(f"{f:>10}" for f in FIGURES))
    for name in ("all", "to_the_person", "holding"):
        row = report[name]
        print(f"{name:24} {row['answers']:5d} " + " ".join(
            f"{row[f]:10.4f}" if row[f] is not None else f"{'-':>10}" for f in FIGURES))
    if report["unplaced"]:
        print("no test room holds the types of:", "; ".join(report["unplaced"]))
    for miss in report["misses"][:args.misses]:
        print(json.dumps(miss))
    if args.out is not None:
        args.out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
