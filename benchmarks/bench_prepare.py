"""Time ``mmintent prepare`` on the real ALFRED annotations: seconds per build and rows/s.

    python benchmarks/bench_prepare.py [--alfred DIR] [--repeat N] [--augment PERCENT]

DIR defaults to $MMINTENT_ALFRED, else ../shared/alfred/json_2.1.0 beside the repository.
Each build writes into a fresh temporary folder that is removed afterwards.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from mmintent.data.dataset import prepare

DEFAULT_ALFRED = Path(__file__).resolve().parents[1].parent / "shared" / "alfred" / "json_2.1.0"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alfred", type=Path,
                        default=Path(os.environ.get("MMINTENT_ALFRED", DEFAULT_ALFRED)))
    parser.add_argument("--repeat", type=int, default=3, help="builds to time (default 3)")
    parser.add_argument("--augment", type=float, default=100.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if not args.alfred.is_dir():
        print(f"ALFRED folder {args.alfred} not found (set MMINTENT_ALFRED)", file=sys.stderr)
        return 2
    print(f"prepare --alfred {args.alfred} --seed {args.seed} --augment {args.augment:g}, "
          f"{os.cpu_count()} CPUs")
    seconds = []
    for run in range(1, args.repeat + 1):
        with tempfile.TemporaryDirectory(prefix="bench_prepare_") as out:
            started = time.perf_counter()
            card = prepare(args.alfred, Path(out), seed=args.seed, augment_pct=args.augment,
                           progress=False)
            elapsed = time.perf_counter() - started
        seconds.append(elapsed)
        print(f"run {run}: {elapsed:6.2f} s  {card.written_instances:,} rows  "
              f"{card.written_instances / elapsed:,.0f} rows/s  "
              f"({card.trajectories_found:,} trajectory files, "
              f"{card.annotations_used:,} annotations)")
    median = statistics.median(seconds)
    print(f"median: {median:.2f} s, {card.written_instances / median:,.0f} rows/s "
          f"(limit 60 s: {'ok' if median < 60 else 'TOO SLOW'})")
    for stats in card.splits:
        print(f"  {stats.name}: {stats.instances:,} rows, {len(stats.scenes)} scenes, "
              f"max deviation from Table 5 {stats.max_deviation_pp():.2f} pp")
    return 0


if __name__ == "__main__":
    sys.exit(main())
