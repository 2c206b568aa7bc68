"""What an out-of-scope detector's width and members cost to train: CPU seconds of one epoch.

    python benchmarks/bench_detector_cost.py --data DIR [--texts 20000] \\
        [--shape 1x64 --shape 1x32 --shape 4x32]

Each ``--shape MEMBERSxHIDDEN`` fits a detector of that many members and units for one epoch
(one torch thread) on the first of DIR's unique in-scope and out-of-scope train texts (two in
three in scope), with random 96-d dense means in place of the classifier's (their cost, not
their values, is what is measured) and 3,000 of the texts as valid; prints the process's CPU
time, which the other work on a shared machine does not inflate as it does wall time. Setting
up (the vocabulary, the texts' encoding) is in each figure, as it is in every fit.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from mmintent.scope.detector import DetectorConfig
from mmintent.scope.detector_training import fit_detector


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="prepared data folder")
    parser.add_argument("--texts", type=int, default=20000, help="training texts")
    parser.add_argument("--shape", action="append", default=None, metavar="MEMBERSxHIDDEN")
    args = parser.parse_args()
    shapes = []
    for shape in args.shape or ["1x64", "1x32", "4x32"]:
        members, _, hidden = shape.partition("x")
        if not (members.isdigit() and hidden.isdigit()):
            parser.error(f"--shape must be MEMBERSxHIDDEN, e.g. 4x32, got {shape!r}")
        shapes.append((int(members), int(hidden)))

    torch.set_num_threads(1)
    in_scope = list(dict.fromkeys(pd.read_parquet(args.data / "train.parquet")["text"]))
    out = list(dict.fromkeys(pd.read_parquet(args.data / "out_of_scope_train.parquet")["text"]))
    count_in = min(len(in_scope), args.texts * 2 // 3)
    texts = in_scope[:count_in] + out[:args.texts - count_in]
    labels = np.r_[np.zeros(count_in), np.ones(len(texts) - count_in)]
    dense = np.random.default_rng(0).normal(size=(len(texts), 96)).astype(np.float32)
    valid = np.r_[np.arange(2000), np.arange(len(texts) - 1000, len(texts))]
    valid_texts = [texts[i] for i in valid]
    valid_groups = np.where(labels[valid] == 1, 0, -1)
    print(f"{len(texts):,} training texts ({count_in:,} in scope), one epoch each")
    for members, hidden in shapes:
        config = DetectorConfig(members=members, hidden=hidden, epochs=1)
        started = time.process_time()
        fit_detector(texts, labels, np.ones(len(texts)), dense, valid_texts, labels[valid],
                     valid_groups, dense[valid], config)
        print(f"  {members} member(s) x {hidden} units: {time.process_time() - started:.1f} s "
              "CPU", flush=True)


if __name__ == "__main__":
    main()
