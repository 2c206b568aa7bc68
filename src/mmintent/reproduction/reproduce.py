"""Reproduce the paper's Tables 3 and 4: build the data, train every model over several seeds,
evaluate each on the environment-disjoint test split and write ``report.md``.

The sweep is three steps that could run on different machines:

1. ``plan_runs(settings)`` lists the runs (model, augmentation ratio, seed);
2. ``run_one(spec, data_dir, runs_dir)`` trains and evaluates one run into its own folder,
   or reuses the folder if that run already finished with the same settings, so a killed
   sweep continues where it stopped;
3. ``collect_results(specs, runs_dir)`` gathers the finished runs into one table.

``reproduce`` does all three on this machine after building the datasets with ``prepare``.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mmintent.core.errors import DataError, MmintentError
from mmintent.core.outputs import check_out_dir, remove_owned, write_text_atomic
from mmintent.data.dataset import BUILDER_VERSION, prepare
from mmintent.evaluation.evaluate import evaluate
from mmintent.models.registry import get_model
from mmintent.reproduction.machine import code_version
from mmintent.reproduction.parallel import run_parallel
from mmintent.reproduction.report import write_report
from mmintent.reproduction.runs import (
    ABLATED_MODEL,
    AUGMENT_PCTS,
    FULL_AUGMENT,
    MODELS,
    PAPER_PRESET,
    SPLITS,
    ReproduceSettings,
    RunSpec,
    plan_runs,
    quick_settings,
)
from mmintent.training.training import feature_defaults, train, train_defaults


def data_dir_for(data_root: Path, augment_pct: float) -> Path:
    """Where the dataset of one augmentation ratio lives (train/valid/test.parquet)."""
    return data_root / f"aug{augment_pct:g}"


# ----------------------------------------------------------------------------- data


def _annotation_keys(frame: pd.DataFrame) -> pd.Series:
    return frame["trial_id"].astype(str) + "#" + frame["ann_idx"].astype(str)


def subsample_annotations(frame: pd.DataFrame, fraction: float, seed: int) -> pd.DataFrame:
    """The rows of a seeded ``fraction`` of the annotations (all commands of a kept annotation
    stay together). The choice depends only on the annotation keys present, so the same
    annotations are kept from every augmentation ratio's train split."""
    if fraction >= 1.0:
        return frame
    keys = _annotation_keys(frame)
    unique = np.array(sorted(keys.unique()))
    count = max(1, int(round(fraction * len(unique))))
    chosen = np.random.default_rng(seed).choice(unique, size=count, replace=False)
    return frame[keys.isin(set(chosen))].reset_index(drop=True)


DATA_FILES = (*(f"{split}.parquet" for split in SPLITS), "reproduce_data.json", "prepared")
RUN_FILES = ("settings.json", "model", "train.json", "eval")  # what a run folder holds of ours
OUT_FILES = ("data", "runs", "report.md", "results.csv", "results.json", "augmentation.png",
             "diet-m_confusion.png")  # what --out receives


def read_record(path: Path) -> Any:
    """The content of one of the sweep's own JSON records, or None when it is missing or
    damaged (a kill mid-write in an older version, a truncated copy): such a record counts as
    not written, so its step is done again."""
    from mmintent.core.jsonfiles import read_json

    if not path.is_file():
        return None
    try:
        return read_json(path)
    except DataError:
        return None


def _same_place(saved: Any, wanted: Any) -> bool:
    """Two spellings of a path name the same folder (relative or absolute, through links)."""
    if not isinstance(saved, str) or not isinstance(wanted, str):
        return saved == wanted
    return saved == wanted or Path(saved).resolve() == Path(wanted).resolve()
def data_ratios(settings: ReproduceSettings) -> tuple[float, ...]:
    """The augmentation ratios the sweep needs data at: the full one (Table 3) and those of
    Table 4, in the order of AUGMENT_PCTS."""
    wanted = {FULL_AUGMENT, *settings.augment_pcts}
    return tuple(pct for pct in AUGMENT_PCTS if pct in wanted) + tuple(
        sorted(wanted.difference(AUGMENT_PCTS), reverse=True))


def _data_ready(path: Path, wanted: dict[str, Any]) -> bool:
    saved = read_record(path / "reproduce_data.json")
    if not isinstance(saved, dict) or not all((path / f"{s}.parquet").is_file() for s in SPLITS):
        return False
    return set(saved) == set(wanted) and all(
        _same_place(saved[k], wanted[k]) if k == "alfred_dir" else saved[k] == wanted[k]
        for k in wanted)


def build_datasets(
    alfred_dir: Path, data_root: Path, settings: ReproduceSettings, progress: bool = True
) -> dict[float, Path]:
    """Build (or reuse) the dataset of every augmentation ratio with ``prepare`` and the fixed
    data seed, subsampled when the settings ask for it; check that valid and test are the
    same rows at every ratio. Data is reused only when it was built from the same ALFRED
    folder, seeds, fractions and builder version. Returns ratio -> data folder."""
    folders = {}
    for pct in data_ratios(settings):
        folder = data_dir_for(data_root, pct)
        wanted = {"alfred_dir": str(alfred_dir), "builder_version": BUILDER_VERSION,
                  "data_seed": settings.data_seed, "augment_pct": pct,
                  "train_fraction": settings.train_fraction,
                  "eval_fraction": settings.eval_fraction}
        if not _data_ready(folder, wanted):
            remove_owned(folder, DATA_FILES)  # ours only: a user's file there stays
            folder.mkdir(parents=True, exist_ok=True)
            _log(f"building the dataset at {pct:g} % augmentation into {folder}", progress)
            prepared = folder / "prepared"
            prepare(alfred_dir=Path(alfred_dir), out_dir=prepared, seed=settings.data_seed,
                    augment_pct=pct, progress=progress)
            for split in SPLITS:
                fraction = settings.train_fraction if split == "train" else settings.eval_fraction
                source, target = prepared / f"{split}.parquet", folder / f"{split}.parquet"
                temporary = folder / f".{split}.parquet.tmp"
                if fraction >= 1.0:
                    shutil.copyfile(source, temporary)
                else:
                    sample = subsample_annotations(pd.read_parquet(source), fraction,
                                                   settings.data_seed)
                    sample.to_parquet(temporary, index=False)
                os.replace(temporary, target)
            # written last: the mark that the folder's data is complete
            write_text_atomic(folder / "reproduce_data.json", json.dumps(wanted, indent=2) + "\n")
        folders[pct] = folder
    check_same_evaluation_splits(folders)
    return folders


def check_same_evaluation_splits(folders: dict[float, Path]) -> None:
    """DataError unless valid.parquet and test.parquet hold the same rows at every ratio."""
    for split in ("valid", "test"):
        reference_pct, reference = None, None
        for pct, folder in folders.items():
            frame = pd.read_parquet(folder / f"{split}.parquet")
            if reference is None:
                reference_pct, reference = pct, frame
            elif not frame.equals(reference):
                raise DataError(
                    f"{folder / f'{split}.parquet'}: differs from the {split} split at "
                    f"{reference_pct:g} % augmentation; the augmentation ratio must only "
                    f"change train"
                )


# ----------------------------------------------------------------------------- runs


def _log(message: str, progress: bool) -> None:
    if progress:
        print(message, file=sys.stderr, flush=True)


def code_defaults(model: str, preset: str | None = PAPER_PRESET) -> dict[str, Any]:
    """The feature, model and training settings the code gives ``model`` under ``preset``
    (the paper's; None: the defaults) now, so a finished run is not reused after they have
    changed. Settings added since runs were first recorded are left out while they hold the
    value that gives the behaviour from before them, so those runs still count as made with
    the same settings."""
    from mmintent.models.diet_config import ADDED_MODEL_SETTINGS
    from mmintent.models.features import ADDED_FEATURE_SETTINGS
    from mmintent.training.config import ADDED_TRAIN_SETTINGS
    from mmintent.training.training import resolved_defaults

    spec = get_model(model)
    features, model_updates, training = resolved_defaults(model, preset)
    defaults = {"features": _without(asdict(features), ADDED_FEATURE_SETTINGS),
                "model": _without({**asdict(spec.config_class()), **model_updates},
                                  ADDED_MODEL_SETTINGS),
                "training": _without(asdict(training), ADDED_TRAIN_SETTINGS)}
    return json.loads(json.dumps(defaults, default=str))


def _without(settings: dict[str, Any], added: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in settings.items()
            if not (key in added and value == added[key])}


def _run_settings(spec: RunSpec, data_dir: Path) -> dict[str, Any]:
    return {"spec": spec.to_json(), "data_dir": str(data_dir),
            "code_defaults": code_defaults(spec.model, spec.preset)}


def _same_run(key: str, saved: Any, wanted: Any) -> bool:
    if key == "data_dir" and isinstance(saved, str) and isinstance(wanted, str):
        # the dataset of a ratio is always <out>/data/aug<pct>: another spelling of --out, or
        # a moved --out folder, holds the same runs
        return Path(saved).parts[-2:] == Path(wanted).parts[-2:]
    return saved == wanted


def _check_settings(spec: RunSpec, data_dir: Path, folder: Path) -> bool:
    """Whether the run folder's settings.json is readable (False: a damaged record, the run
    is done again); MmintentError if it holds the run with other settings."""
    saved = read_record(folder / "settings.json")
    if not isinstance(saved, dict):
        return False
    wanted = _run_settings(spec, data_dir)
    differ = sorted(key for key in set(saved) | set(wanted)
                    if not _same_run(key, saved.get(key), wanted.get(key)))
    if differ:
        raise MmintentError(
            f"{folder}: holds run {spec.run_id} made with other settings (differing: "
            f"{', '.join(differ)}; see its settings.json); use another --out folder or delete "
            f"that run"
        )
    return True


def run_state(spec: RunSpec, data_dir: Path, runs_dir: Path) -> str:
    """"new" (nothing usable), "trained" (model and train.json, not evaluated) or "finished"
    (train.json and eval/metrics.json; the model's weights may have been deleted to save
    space, or the run's record copied without them) for ``spec`` in ``runs_dir``;
    MmintentError if the folder holds the run with other settings."""
    folder = runs_dir / spec.run_id
    if not _check_settings(spec, data_dir, folder):
        return "new"
    if not isinstance(read_record(folder / "train.json"), dict):
        return "new"
    if isinstance(read_record(folder / "eval" / "metrics.json"), dict):
        return "finished"
    return "trained" if (folder / "model").is_dir() else "new"  # saved whole, or not at all


def run_one(spec: RunSpec, data_dir: Path, runs_dir: Path, progress: bool = True) -> Path:
    """Train ``spec`` on ``data_dir`` and evaluate it on ``data_dir/test.parquet``, into
    ``runs_dir/<run_id>/`` (settings.json, model/, train.json, eval/); reuse a finished run.
    Returns the run folder."""
    folder = runs_dir / spec.run_id
    state = run_state(spec, data_dir, runs_dir)
    if state == "finished":
        _log(f"{spec.run_id}: finished earlier, reused", progress)
        return folder
    if state == "new":
        remove_owned(folder, RUN_FILES)  # a run killed while training: start it again
        folder.mkdir(parents=True, exist_ok=True)
        write_text_atomic(folder / "settings.json",
                          json.dumps(_run_settings(spec, data_dir), indent=2) + "\n")
        _log(f"{spec.run_id}: training", progress)
        result = train(spec.model, data_dir, folder / "model", seed=spec.seed,
                       epochs=spec.epochs, progress=progress,
                       overrides=dict(spec.overrides) or None, preset=spec.preset,
                       force=True)
        trained = {
            "model": result.model, "seed": result.seed, "epochs_run": result.epochs_run,
            "best_epoch": result.best_epoch, "best_valid_accuracy": result.best_valid_accuracy,
            "train_seconds": result.train_seconds, "seconds_to_best": result.seconds_to_best,
            "history": result.history, "code": code_version(),
        }
        write_text_atomic(folder / "train.json",
                          json.dumps(trained, indent=2, default=float) + "\n")
    else:
        _log(f"{spec.run_id}: trained earlier, evaluating", progress)
    _log(f"{spec.run_id}: evaluating on {data_dir / 'test.parquet'}", progress)
    # the paper's figures only: no calibration or out-of-scope measures
    report = evaluate(folder / "model", data_dir / "test.parquet", folder / "eval", scope=False,
                      force=True)
    _log(f"{spec.run_id}: test accuracy {report.metrics['accuracy']:.4f}", progress)
    return folder


# own_*: the intent the run predicts most often (ties: Table 5 order) with its own precision,
# recall and F1; for Majority that is its constant class, what the paper's Majority row shows.
RESULT_COLUMNS = (
    "run_id", "model", "augment_pct", "seed", "preset", "accuracy", "precision", "recall", "f1",
    "multi_intent_accuracy", "multi_intent_precision", "multi_intent_recall", "multi_intent_f1",
    "own_intent", "own_precision", "own_recall", "own_f1", "n_test_rows",
    "n_errors", "epochs_run", "best_epoch", "best_valid_accuracy", "train_seconds",
    "seconds_to_best", "predict_seconds", "code",
)


def collect_results(specs: Sequence[RunSpec], runs_dir: Path) -> pd.DataFrame:
    """One row per finished run (columns RESULT_COLUMNS); runs not finished are left out."""
    rows = []
    for spec in specs:
        folder = runs_dir / spec.run_id
        m = read_record(folder / "eval" / "metrics.json")
        t = read_record(folder / "train.json")
        if not (isinstance(m, dict) and isinstance(t, dict)):
            continue
        predicted = {intent: s["predicted"] for intent, s in m["per_intent"].items()}
        own_intent = max(predicted, key=lambda intent: predicted[intent])  # first of ties
        own = m["per_intent"][own_intent]
        rows.append({
            "run_id": spec.run_id, "model": spec.model, "augment_pct": spec.augment_pct,
            "seed": spec.seed, "preset": spec.preset or "defaults",
            **{k: m[k] for k in ("accuracy", "precision", "recall", "f1",
                                 "multi_intent_accuracy", "multi_intent_precision",
                                 "multi_intent_recall", "multi_intent_f1")},
            "own_intent": own_intent, "own_precision": own["precision"],
            "own_recall": own["recall"], "own_f1": own["f1"],
            "n_test_rows": m["n_rows"], "n_errors": m["n_errors"],
            **{k: t[k] for k in ("epochs_run", "best_epoch", "best_valid_accuracy",
                                 "train_seconds", "seconds_to_best")},
            "predict_seconds": m["predict_seconds"],
            "code": t.get("code", "not recorded"),  # the version that trained the run
        })
    return pd.DataFrame(rows, columns=list(RESULT_COLUMNS))


def shown_path(path: Path) -> str:
    """``path`` as a report shows it: relative to the folder the command ran in, never an
    absolute path of this machine."""
    return os.path.relpath(path) if Path(path).is_absolute() else str(path)


def command_line(alfred_dir: Path, out_dir: Path, settings: ReproduceSettings,
                 jobs: int = 1, report_only: bool = False) -> str:
    """The command of this invocation (``--jobs`` when more than the default 1), with paths
    relative to where it ran."""
    quick = " --quick" if settings.quick else ""
    parallel = f" --jobs {jobs}" if jobs > 1 else ""
    only = " --report-only" if report_only else ""
    joint = " --joint" if settings.joint else ""
    return (f"mmintent reproduce --alfred {shown_path(alfred_dir)} --out {shown_path(out_dir)} "
            f"--seeds {settings.seeds}{quick}{joint}{parallel}{only}")


def execution_order(specs: Sequence[RunSpec]) -> list[RunSpec]:
    """The order parallel workers take the runs in: the quick models first, then DIET-M on the
    full data (Table 3's main number) seed by seed, then DIET, then the other ratios; so a
    sweep stopped early has its most important rows and the long runs are not left last."""
    def rank(spec: RunSpec) -> tuple[int, int, float]:
        if spec.model not in ("diet", "diet-m"):
            group = 0
        elif spec.model == ABLATED_MODEL and spec.augment_pct == FULL_AUGMENT:
            group = 1
        else:
            group = 2 if spec.model == "diet" else 3
        if not spec.paper:
            group = 4  # beside the tables
        return group, spec.seed, -spec.augment_pct
    return sorted(specs, key=rank)


def run_sweep(
    alfred_dir: Path, out_dir: Path, settings: ReproduceSettings, progress: bool = True,
    jobs: int = 1, report_only: bool = False, force: bool = False,
) -> Path:
    """Build the data, execute every planned run (reusing finished ones) in ``jobs`` processes,
    write results.csv, results.json and report.md into ``out_dir``; returns the report's path.

    With ``jobs`` > 1 every run trains with one torch thread in its own process; its settings,
    and so its reuse, do not depend on ``jobs``. With ``report_only`` nothing is trained: the
    report is written from the runs finished so far and names the others."""
    alfred_dir, out_dir = Path(alfred_dir), Path(out_dir)
    if not alfred_dir.is_dir():
        raise DataError(f"{alfred_dir}: no such folder (expected ALFRED's json_2.1.0)")
    if jobs < 1:
        raise MmintentError(f"--jobs must be at least 1, got {jobs}")
    check_out_dir(out_dir, OUT_FILES, "reproduce", force)
    out_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    specs = plan_runs(settings)
    folders = build_datasets(alfred_dir, out_dir / "data", settings, progress)
    runs_dir = out_dir / "runs"
    if report_only:
        for spec in specs:  # refuses runs made with other settings
            run_state(spec, folders[spec.augment_pct], runs_dir)
    elif jobs > 1:
        run_parallel([(spec, folders[spec.augment_pct]) for spec in execution_order(specs)],
                     runs_dir, jobs, run_one)
    else:
        for number, spec in enumerate(specs, start=1):
            _log(f"[{number}/{len(specs)}] {spec.run_id}", progress)
            run_one(spec, folders[spec.augment_pct], runs_dir, progress)
    results = collect_results(specs, runs_dir)
    write_text_atomic(out_dir / "results.csv", results.to_csv(index=False, float_format="%.6f"))
    write_text_atomic(out_dir / "results.json", json.dumps(
        results.to_dict(orient="records"), indent=2, default=float) + "\n")
    sweep_seconds = time.perf_counter() - started
    paper = results["preset"] == PAPER_PRESET  # the tables' runs; the others beside them
    return write_report(out_dir, results[paper].reset_index(drop=True),
                        [s for s in specs if s.paper], folders, settings,
                        command_line(alfred_dir, out_dir, settings, jobs, report_only),
                        sweep_seconds, 0 if report_only else jobs,
                        joint=[s for s in specs if not s.paper])


def reproduce(
    alfred_dir: Path, out_dir: Path, seeds: int | None = None, quick: bool = False,
    progress: bool = True, jobs: int = 1, report_only: bool = False, force: bool = False,
    joint: bool = False,
) -> Path:
    """Reproduce Tables 3 and 4 over ``seeds`` seeds (default 3; 1 with ``quick``, the small
    version that runs in minutes) with ``jobs`` runs at a time (or, with ``report_only``,
    from the runs finished so far); with ``joint`` also DIET-M with its defaults per seed,
    compared with the paper's intent-only DIET-M; returns the path of report.md."""
    if quick:
        settings = replace(quick_settings(1 if seeds is None else seeds), joint=joint)
    else:
        settings = ReproduceSettings(seeds=3 if seeds is None else seeds, joint=joint)
    return run_sweep(alfred_dir, out_dir, settings, progress, jobs, report_only, force)

