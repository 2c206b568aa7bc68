"""Out-of-scope detector settings compared: each fitted on a trained model folder as
``mmintent calibrate`` fits it, with the refuse and ask thresholds chosen on valid by the
default budgets, measured on valid and test.

    python benchmarks/bench_detector_settings.py --model MODEL_DIR --data DIR \\
        --setting 'before={"bigrams_of_copies": true}' --setting 'now={}' [--out DIR]

Each ``--setting NAME=JSON`` is a ``DetectorConfig`` change from the defaults (``{}``: the
defaults). The settings must share the training texts' settings (``spoken_copies``,
``object_substitution``, ``seed``): the texts, their copies and the classifier's dense means
are built once. The model folder is only read (its calibration, if any, is set aside: the
temperature and the top-confidence map are fitted on valid again, as ``calibrate`` does).
Prints per setting: the bigrams and table rows, the detector's file sizes (as saved, the
table in float16), the thresholds, and on valid and test the out-of-scope AUROC, FPR at 95 %
TPR, out-of-scope rows refused (overall and per source) and in-scope rows losing ``act``.
Each fit takes the detector's 10 epochs (10-20 minutes on a busy 2-core machine). An ensemble
(``members`` > 1) is measured also by its first 1, 2, ... members (each trained beside the
others, so not quite the ensemble of that many; the thresholds chosen again for each).
``--fitted NAME=FOLDER`` measures the detector already in FOLDER (a calibrated model folder,
e.g. the bundled one, or an OUT/NAME of before) the same way, without fitting it again.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from mmintent.core.intents import INTENTS
from mmintent.data.out_of_scope import load_out_of_scope, split_file
from mmintent.evaluation.calibrate import (
    CalibrationTargets, _dense_means, choose_thresholds, detector_inputs, split_scenes,
)
from mmintent.evaluation.evaluate import load_evaluation_data
from mmintent.evaluation.scope import score_rows, scope_metrics
from mmintent.models.classifier import IntentClassifier
from mmintent.scope.calibration import fit_temperature, fit_top_map, softmax
from mmintent.scope.decisions import Calibration
from mmintent.scope.detector import DetectorConfig, OutOfScopeDetector, config_from
from mmintent.scope.detector_training import fit_detector

SHARED = ("spoken_copies", "object_substitution", "seed")  # settings of the training texts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True, help="trained model folder (read)")
    parser.add_argument("--data", type=Path, required=True, help="prepared data folder")
    parser.add_argument("--setting", action="append", default=[], metavar="NAME=JSON",
                        help="a DetectorConfig change from the defaults, e.g. 'x={\"epochs\": 5}'")
    parser.add_argument("--out", type=Path, default=None,
                        help="keep each detector's files in OUT/NAME (default: a temporary folder)")
    parser.add_argument("--fitted", action="append", default=[], metavar="NAME=FOLDER",
                        help="measure the detector already in FOLDER, without fitting it")
    args = parser.parse_args()
    if not args.setting and not args.fitted:
        parser.error("give at least one --setting or --fitted")
    fitted = {}  # name -> (folder, its detector)
    for item in args.fitted:
        name, _, folder = item.partition("=")
        fitted[name] = (folder, OutOfScopeDetector.load(Path(folder)))
        if fitted[name][1] is None:
            parser.error(f"{folder}: holds no out-of-scope detector")
    settings = {}
    for item in args.setting:
        name, _, text = item.partition("=")
        settings[name] = config_from(json.loads(text))
    first = next(iter(settings.values()), None)
    if first and any(getattr(c, k) != getattr(first, k) for c in settings.values() for k in SHARED):
        parser.error(f"the settings must agree on {', '.join(SHARED)}")

    torch.set_num_threads(1)
    started = time.perf_counter()
    classifier = IntentClassifier.load(args.model)
    classifier.calibration, classifier.detector = Calibration(), None
    splits = {s: load_evaluation_data(args.data / f"{s}.parquet") for s in ("valid", "test")}
    oos = {s: load_out_of_scope(args.data / split_file(s)) for s in ("train", "valid", "test")}
    inputs = first and detector_inputs(classifier, args.data, splits["valid"], oos["train"],
                                       oos["valid"], first)
    rows, dense = {}, {}
    for split, data in splits.items():
        labels = np.array([INTENTS.index(i) for i in data.intents], dtype=np.int64)
        rows[split] = score_rows(classifier, data.texts, data.features, labels)
        rows[f"oos_{split}"] = score_rows(classifier, oos[split].texts, oos[split].features)
    for key, scored in rows.items():
        unique = list(dict.fromkeys(scored.texts))
        where = {text: i for i, text in enumerate(unique)}
        dense[key] = (unique, _dense_means(classifier, unique),
                      np.array([where[t] for t in scored.texts]))
    valid = rows["valid"]
    temperature = fit_temperature(valid.scores, valid.labels)
    scaled = softmax(valid.scores, temperature)
    calibration = Calibration(temperature, top_map=fit_top_map(
        scaled.max(axis=1), scaled.argmax(axis=1) == valid.labels))
    if inputs:
        print(f"{len(inputs['texts']):,} training texts ({int(inputs['copies'].sum()):,} "
              f"copies); inputs built in {time.perf_counter() - started:.0f} s", flush=True)
    # the valid rows' environments, over whose resamples calibrate chooses the thresholds
    scenes = split_scenes(args.data / "valid.parquet", len(splits["valid"].texts))
    for name, (folder, detector) in fitted.items():
        print(f"\n{name}: the detector of {folder}, "
              f"{detector.config.members} member(s) of {detector.config.hidden}")
        members(detector, rows, dense, calibration, oos, scenes)

    with tempfile.TemporaryDirectory() as scratch:
        for name, config in settings.items():
            folder = (args.out or Path(scratch)) / name
            folder.mkdir(parents=True, exist_ok=True)
            report(name, config, inputs, rows, dense, calibration, oos, scenes, folder)


def report(name: str, config: DetectorConfig, inputs: dict, rows: dict, dense: dict,
           calibration: Calibration, oos: dict, scenes: np.ndarray | None, folder: Path
           ) -> None:
    started = time.perf_counter()
    detector, _ = fit_detector(**inputs, config=config)
    detector.save(folder)
    detector = OutOfScopeDetector.load(folder)  # as stored
    changed = {k: v for k, v in vars(config).items() if getattr(DetectorConfig(), k) != v}
    sizes = ", ".join(f"{p.name} {p.stat().st_size / 1e6:.2f} MB"
                      for p in sorted(folder.iterdir()))
    print(f"\n{name} {json.dumps(changed)}: {len(detector.bigrams_):,} bigrams, table "
          f"{detector.num_features:,} x {config.hidden} x {config.members} member(s); {sizes} "
          f"(fitted in {time.perf_counter() - started:.0f} s)")
    members(detector, rows, dense, calibration, oos, scenes)


def members(detector: OutOfScopeDetector, rows: dict, dense: dict, calibration: Calibration,
            oos: dict, scenes: np.ndarray | None) -> None:
    """The detector measured; an ensemble's first 1, 2, ... members too (each trained beside
    all the others)."""
    config = detector.config
    for count in range(1, config.members + 1):
        part = OutOfScopeDetector(replace(config, members=count), detector.featurizer,
                                  detector.bigrams_, detector.dense_dim,
                                  detector.members[:count])
        measure(f"{count} of {config.members}" if config.members > 1 else "", part, rows,
                dense, calibration, oos, scenes)


def measure(label: str, detector: OutOfScopeDetector, rows: dict, dense: dict,
            calibration: Calibration, oos: dict, scenes: np.ndarray | None) -> None:
    for key, scored in rows.items():
        unique, means, index = dense[key]
        scored.out_of_scope = detector.score(unique, means)[index]
    thresholds = choose_thresholds(rows["valid"], calibration, CalibrationTargets(), scenes)
    print(f" {label + ': ' if label else ''}thresholds refuse {thresholds.refuse:.4f}, "
          f"ask {thresholds.ask:.4f}")
    for split in ("valid", "test"):
        m = scope_metrics(rows[split], rows[f"oos_{split}"], calibration, thresholds,
                          oos[split].sources, oos[split].categories, oos[split].counted())
        per_source = " / ".join(f"{e['refused']:.1%}" for e in m["out_of_scope_by_source"].values())
        print(f"  {split:>5}: AUROC {m['auroc']:.4f}, FPR at 95 % TPR {m['fpr_at_95_tpr']:.4f}, "
              f"out-of-scope refused {m['out_of_scope_refused']:.2%} ({per_source}: "
              f"{' / '.join(m['out_of_scope_by_source'])}), in-scope losing act "
              f"{m['in_scope_lost_act']:.2%}", flush=True)


if __name__ == "__main__":
    main()
