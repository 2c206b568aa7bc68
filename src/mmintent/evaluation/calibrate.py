"""``mmintent calibrate``: fit a trained model's temperature, its out-of-scope detector and its
ask / refuse thresholds on a prepared dataset, and save them into the model folder.

A step of its own after ``train``, not the end of training: it reads the out-of-scope rows,
which training never needs; it leaves ``train`` and the paper's reproduction (which trains
with the paper's settings) exactly as they were; it applies to model folders trained before it
existed, without retraining; and it runs in minutes (the detector's training), so the
thresholds can be chosen again for another target.

The targets (``CalibrationTargets``), all on the valid split:
- temperature: the T that minimises the NLL of the valid in-scope rows; then the isotonic map
  of the top confidence to the share of valid rows that are right
  (``mmintent.scope.calibration``);
- refuse threshold: the lowest score at which at most ``refuse_budget`` of the valid in-scope
  rows (those the stop rule does not take) are refused: as much out-of-scope recall as that
  loss of in-scope rows buys;
- ask threshold: the highest calibrated confidence below which at most ``ask_budget`` of the
  remaining valid in-scope rows are asked.
With the defaults (0.4 % and 0.1 %) at most 0.5 % of valid in-scope rows lose ``act``, the
0.5 percentage points the project allows; most of it goes to refusals, because the in-scope
rows' highest out-of-scope scores are ALFRED annotations that describe another task ("cook a
tomato in the microwave" for a pick-and-place trajectory), and the out-of-scope recall that a
budget buys is bounded by them.

The budgets must hold in rooms the model has never seen, not only on valid's own 20 floor
plans: a few rooms' commands decide where the budget runs out (a text is a row in
several scene conditions), and a threshold at valid's exact budget refused 0.61 % of the
test split's in-scope rows against 0.35 % of valid's. So each threshold is chosen so that its
budget holds in ``environments`` (0.9) of ``resamples`` (200) resamples of valid's
environments (its scenes drawn with replacement, seeded): the threshold of each resample, then
their 0.9 quantile (the refuse threshold) and their 0.1 quantile (the ask floor). With
``environments`` 0 it is valid's own threshold, the rule of folders calibrated before.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mmintent.core.errors import DataError, MmintentError
from mmintent.core.outputs import partial_folder, replace_folder
from mmintent.core.intents import INTENTS
from mmintent.data.out_of_scope import SOURCES, load_out_of_scope, split_file
from mmintent.evaluation.scope import ScoredRows, score_rows, scope_metrics, summary_lines
from mmintent.scope.calibration import (
    fit_temperature, fit_top_map, floor_for_budget, softmax, threshold_for_budget,
)
from mmintent.scope.decisions import Calibration, Thresholds
from mmintent.scope.detector import (
    DETECTOR_FILE, DETECTOR_WEIGHTS, DetectorConfig, stale_member_files,
)
from mmintent.scope.detector_training import fit_detector
from mmintent.scope.substitution import substitute_objects, with_copies

PLOT_FILE = "calibration.png"


@dataclass(frozen=True)
class CalibrationTargets:
    """What the thresholds are chosen for, on the valid split."""

    refuse_budget: float = 0.004  # share of valid in-scope rows that may be refused
    ask_budget: float = 0.001  # share of the remaining valid in-scope rows that may be asked
    # the share of resamples of valid's environments in which the budgets must hold (module
    # docstring); 0: on valid as it is
    environments: float = 0.9
    resamples: int = 200  # resamples of valid's environments (seeded)

    def __post_init__(self) -> None:
        if isinstance(self.resamples, bool) or not isinstance(self.resamples, int) \
                or self.resamples < 1:
            raise MmintentError(f"resamples must be a whole number >= 1, got "
                                f"{self.resamples!r}")
        for name in ("refuse_budget", "ask_budget", "environments"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not 0.0 <= value < 1.0:
                raise MmintentError(f"{name} must be a share in [0, 1), got {value!r}")


@dataclass
class CalibrationResult:
    model_dir: Path
    temperature: float
    thresholds: Thresholds
    valid: dict[str, Any]  # scope_metrics on the valid split
    detector_history: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0

    def summary(self) -> str:
        lines = [f"calibrated {self.model_dir} on the valid split in {self.seconds:.1f} s"]
        lines += [f"  {line}" for line in summary_lines(self.valid)]
        lines.append(f"  wrote calibration.json, {PLOT_FILE}"
                     + (", out_of_scope.json, its weights (out_of_scope*.safetensors)"
                        if self.detector_history else ""))
        return "\n".join(lines)


def calibrate(model_dir: Path, data_dir: Path, targets: CalibrationTargets = CalibrationTargets(),
              detector: bool = True, detector_config: DetectorConfig = DetectorConfig(),
              progress: bool = True, threads: int = 1) -> CalibrationResult:
    """Fit and save the calibration of the model in ``model_dir`` on ``data_dir`` (train and
    valid in-scope files; with ``detector``, also ``out_of_scope_train/valid.parquet``), with
    ``threads`` torch threads (one by default: the work is small and the machine shared)."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _calibrate(Path(model_dir), Path(data_dir), targets, detector, detector_config,
                          progress)
    finally:
        torch.set_num_threads(previous)


def _calibrate(model_dir: Path, data_dir: Path, targets: CalibrationTargets, detector: bool,
               detector_config: DetectorConfig, progress: bool) -> CalibrationResult:
    from mmintent.models.classifier import IntentClassifier
    from mmintent.evaluation.evaluate import load_evaluation_data
    from mmintent.evaluation.plots import plot_reliability

    started = time.perf_counter()
    valid = load_evaluation_data(data_dir / "valid.parquet")
    oos_train = oos_valid = None
    if detector:
        oos_train = load_out_of_scope(data_dir / split_file("train"))
        oos_valid = load_out_of_scope(data_dir / split_file("valid"))
    classifier = IntentClassifier.load(model_dir)
    classifier.calibration, classifier.detector = Calibration(), None
    labels = np.array([INTENTS.index(i) for i in valid.intents], dtype=np.int64)
    _say(progress, f"scoring {len(valid.texts):,} valid rows")
    valid_rows = score_rows(classifier, valid.texts, valid.features, labels)
    temperature = fit_temperature(valid_rows.scores, labels)
    scaled = softmax(valid_rows.scores, temperature)
    top_map = fit_top_map(scaled.max(axis=1), scaled.argmax(axis=1) == labels)
    calibration = Calibration(temperature, top_map=top_map)

    history: list[dict[str, float]] = []
    oos_rows = None
    if detector:
        _say(progress, "training the out-of-scope detector")
        classifier.detector, history = _fit_detector(classifier, data_dir, valid, oos_train,
                                                     oos_valid, detector_config)
        valid_rows = score_rows(classifier, valid.texts, valid.features, labels)
        oos_rows = score_rows(classifier, oos_valid.texts, oos_valid.features)
    thresholds = choose_thresholds(valid_rows, calibration, targets,
                                   split_scenes(data_dir / "valid.parquet", len(valid.texts)))
    metrics = scope_metrics(valid_rows, oos_rows, calibration, thresholds,
                            oos_valid.sources if oos_valid else None,
                            oos_valid.categories if oos_valid else None,
                            oos_valid.counted() if oos_valid else None)
    details = {"fitted_on": {"data": data_dir.name, "split": "valid"},
               "targets": asdict(targets), "valid": metrics,
               "detector": {"config": asdict(detector_config), "history": history}
               if detector else None}
    classifier.calibration = Calibration(temperature, thresholds, details, top_map)
    # The calibrated folder is built as a copy beside the model folder and renamed into its
    # place, so that a crash never leaves a folder with a half-written calibration.
    partial = partial_folder(model_dir)
    try:
        for entry in model_dir.iterdir():
            if entry.is_dir():
                shutil.copytree(entry, partial / entry.name)
            else:
                shutil.copy2(entry, partial / entry.name)
        classifier.calibration.save(partial)
        if classifier.detector is not None:
            classifier.detector.save(partial)
        else:  # an earlier calibration's detector is not this one's
            for name in (DETECTOR_FILE, DETECTOR_WEIGHTS):
                (partial / name).unlink(missing_ok=True)
            for path in stale_member_files(partial, 1):
                path.unlink()
        plot_reliability({"before (T = 1)": metrics["reliability_before"],
                          f"after (T = {temperature:.2f}, isotonic top)":
                          metrics["reliability_after"]},
                         partial / PLOT_FILE,
                         f"{classifier.name} on valid: ECE {metrics['ece_before']:.4f} before, "
                         f"{metrics['ece_after']:.4f} after")
        replace_folder(partial, model_dir)
    except OSError as error:
        shutil.rmtree(partial, ignore_errors=True)
        raise MmintentError(f"cannot write the calibration into {model_dir}: {error}") from None
    return CalibrationResult(model_dir, temperature, thresholds, metrics, history,
                             time.perf_counter() - started)


def choose_thresholds(rows: ScoredRows, calibration: Calibration, targets: CalibrationTargets,
                      scenes: np.ndarray | None = None) -> Thresholds:
    """The refuse and ask thresholds of the module docstring, on in-scope ``rows``; with
    ``scenes`` ((N,) each row's environment) and ``targets.environments`` > 0, robust to
    resampling the environments."""
    samples = _environment_samples(scenes, targets)
    free = ~rows.stopped
    refuse = None
    if rows.out_of_scope is not None:
        refuse = _robust(samples, free, rows.out_of_scope, targets.refuse_budget,
                         threshold_for_budget, targets.environments)
        free &= rows.out_of_scope < refuse
    confidence = calibration.probabilities(rows.scores).max(axis=1)
    ask = (_robust(samples, free, confidence, targets.ask_budget, floor_for_budget,
                   1.0 - targets.environments) if free.any() else None)
    return Thresholds(ask, refuse)


def _environment_samples(scenes: np.ndarray | None, targets: CalibrationTargets
                         ) -> list[np.ndarray] | None:
    """The row indices of each resample of the environments (``targets.resamples`` of them,
    seeded), or None for the rows as they are."""
    if scenes is None or targets.environments <= 0:
        return None
    names, inverse = np.unique(np.asarray(scenes, dtype=str), return_inverse=True)
    members = [np.flatnonzero(inverse == k) for k in range(len(names))]
    rng = np.random.default_rng(0)
    return [np.concatenate([members[k] for k in rng.integers(len(names), size=len(names))])
            for _ in range(targets.resamples)]


def _robust(samples: list[np.ndarray] | None, free: np.ndarray, scores: np.ndarray,
            budget: float, choose, quantile: float) -> float:
    """``choose(scores[free], budget)``, or its ``quantile`` over the resamples."""
    if samples is None:
        return choose(scores[free], budget)
    values = np.sort([choose(scores[rows[free[rows]]], budget) for rows in samples
                      if free[rows].any()])
    chosen = float(values[min(int(np.ceil(quantile * len(values))), len(values)) - 1]
                   if quantile > 0 else values[0])
    return _between(np.unique(scores[free]), chosen)


def _between(values: np.ndarray, threshold: float) -> float:
    """``threshold`` moved to halfway between the two of ``values`` (sorted, distinct) it lies
    between, which flags the same rows: a resample's threshold is halfway between two of its
    own scores, and a row outside it could lie within float rounding of it."""
    above = np.searchsorted(values, threshold, side="left")
    if above == 0 or above == len(values):
        return threshold
    return float(values[above - 1] + (values[above] - values[above - 1]) / 2)


def split_scenes(path: Path, rows: int) -> np.ndarray | None:
    """The ``scene`` column of ``path`` (None where it has none: the thresholds are then
    chosen on the rows as they are)."""
    try:
        frame = pd.read_parquet(path, columns=["scene"])
    except Exception:  # no scene column: a file not written by prepare
        return None
    scenes = frame["scene"].to_numpy()
    return scenes if len(scenes) == rows else None


def _fit_detector(classifier: Any, data_dir: Path, valid: Any, oos_train: Any, oos_valid: Any,
                  config: DetectorConfig):
    """The detector of ``config`` fitted on ``detector_inputs``; (detector, history)."""
    return fit_detector(**detector_inputs(classifier, data_dir, valid, oos_train, oos_valid,
                                          config), config=config)


def detector_inputs(classifier: Any, data_dir: Path, valid: Any, oos_train: Any, oos_valid: Any,
                    config: DetectorConfig) -> dict[str, Any]:
    """``fit_detector``'s arguments but the config: the unique texts of in-scope train (label
    0) and out-of-scope train (label 1; not the rows whose words read as an in-scope command,
    ``OutOfScopeRows.reads_in_scope``, on train or valid); the loss gives in-scope and
    out-of-scope equal weight, and within out-of-scope each source (ALFRED steps, ALFRED tasks, written lines) a third, so
    the few written lines count. With ``config.spoken_copies`` / ``object_substitution`` s > 0,
    each text also appears as spoken (``mmintent.scope.spoken_copies``) / with other objects
    named (``mmintent.scope.substitution``), with s of its weight (the text keeps 1 - s);
    ``copies`` marks those, for the bigram vocabulary (``DetectorConfig.bigrams_of_copies``)."""
    path = data_dir / "train.parquet"
    try:
        frame = pd.read_parquet(path)
        train_texts = list(dict.fromkeys(frame["text"]))
    except Exception as error:  # pyarrow raises several types for damaged files
        raise DataError(f"{path}: cannot read its 'text' column ({error})") from None
    oos_texts = dict.fromkeys((t, s) for t, s, c in zip(
        oos_train.texts, oos_train.sources, oos_train.counted(), strict=True) if c)
    in_set = set(train_texts)
    oos_pairs = [(t, s) for t, s in oos_texts if t not in in_set]
    texts = train_texts + [t for t, _ in oos_pairs]
    labels = np.r_[np.zeros(len(train_texts)), np.ones(len(oos_pairs))]
    source_counts = {s: sum(1 for _, x in oos_pairs if x == s) for s in SOURCES}
    present = [s for s in SOURCES if source_counts[s]]
    weights = np.r_[np.full(len(train_texts), 0.5 / max(len(train_texts), 1)),
                    [0.5 / len(present) / source_counts[s] for _, s in oos_pairs]]
    originals = len(texts)  # the copies below come after the texts
    if config.spoken_copies > 0:
        from mmintent.scope.spoken_copies import with_spoken_copies

        texts, labels, weights = with_spoken_copies(texts, labels, weights, frame,
                                                    config.spoken_copies, config.seed)
    if config.object_substitution > 0:
        texts, labels, weights = _with_substitutes(texts, labels, weights, config)
    valid_in = list(dict.fromkeys(valid.texts))
    valid_oos = list(dict.fromkeys((t, s) for t, s, c in zip(
        oos_valid.texts, oos_valid.sources, oos_valid.counted(), strict=True) if c))
    valid_texts = valid_in + [t for t, _ in valid_oos]
    valid_labels = np.r_[np.zeros(len(valid_in)), np.ones(len(valid_oos))]
    valid_groups = np.r_[np.full(len(valid_in), -1), [SOURCES.index(s) for _, s in valid_oos]]
    dense = _dense_means(classifier, texts)
    valid_dense = _dense_means(classifier, valid_texts)
    return {"texts": texts, "labels": labels, "weights": weights, "dense": dense,
            "valid_texts": valid_texts, "valid_labels": valid_labels,
            "valid_groups": valid_groups, "valid_dense": valid_dense,
            "copies": np.arange(len(texts)) >= originals}


def _with_substitutes(texts: list[str], labels: np.ndarray, weights: np.ndarray,
                      config: DetectorConfig) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The texts, then each one's copy with other objects named (where it names one and the
    copy is not a text already there), the copy taking ``object_substitution`` of its weight."""
    return with_copies(texts, labels, weights, config.object_substitution,
                       lambda i: substitute_objects(texts[i], config.seed))


def _dense_means(classifier: Any, texts: list[str]) -> np.ndarray | None:
    from mmintent.models.classifier import _mean_dense

    if not classifier.featurizer.dense_dim:
        return None
    return np.stack([_mean_dense(f) for f in classifier.featurizer.transform_many(texts)])


def _say(progress: bool, message: str) -> None:
    if progress:
        import sys

        print(f"calibrate: {message}", file=sys.stderr, flush=True)
