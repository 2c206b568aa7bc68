"""Evaluate a trained classifier on a Parquet file of the dataset's rows.

Any Parquet file with the columns ``text``, ``features`` (the scene features of
``mmintent.core.scene_features`` per row) and ``intent`` (one of the 16) works, not only the
files ``prepare`` writes (``mmintent.data.rows.read_labelled_rows`` reads and checks it);
``multi_intent`` (bool) is optional and, without it, the multi-intent figures are reported as
not available.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import pandas as pd

from mmintent.core.outputs import check_out_dir, partial_folder, replace_folder
from mmintent.core.intents import INTENTS
from mmintent.data.rows import LabelledRows, read_labelled_rows
from mmintent.evaluation import metrics
from mmintent.evaluation.plots import plot_confusion
from mmintent.models.classifier import IntentClassifier

OUTPUT_FILES = ("metrics.json", "per_intent.csv", "confusion_matrix.csv", "confusion_matrix.png",
                "errors.csv", "reliability.png")  # what --out receives
CHUNK_ROWS = 2048  # rows per predict_batch call: bounds memory on large files


class BatchPredictor(Protocol):
    """What evaluation needs of a classifier (mmintent.models.classifier.IntentClassifier)."""

    name: str

    def predict_batch(self, texts: Sequence[str], features: np.ndarray) -> list: ...


# The validated rows of one data file, read by ``mmintent.data.rows``.
EvaluationData = LabelledRows
load_evaluation_data = read_labelled_rows


@dataclass
class EvaluationReport:
    """Metrics of one model on one data file, with the files written for it."""

    model_name: str  # the classifier's name, e.g. "diet-m"
    data_file: Path  # the evaluated Parquet file
    metrics: dict[str, Any]  # what metrics.json holds
    confusion: np.ndarray  # (16, 16) counts, rows true, columns predicted, Table 5 order
    errors: pd.DataFrame  # the misclassified rows (text, true, predicted, confidence, ...)
    out_dir: Path | None = None  # where the files went, if anywhere
    files: list[Path] = field(default_factory=list)  # the files written

    def summary(self) -> str:
        """A readable table of the overall, multi-intent and per-intent figures."""
        m = self.metrics
        lines = [
            f"model {self.model_name} on {self.data_file} ({m['n_rows']} rows)",
            "",
            f"{'':24}{'accuracy':>10}{'precision':>11}{'recall':>9}{'f1':>9}{'rows':>8}",
            f"{'all rows':24}{m['accuracy']:>10.4f}{m['precision']:>11.4f}"
            f"{m['recall']:>9.4f}{m['f1']:>9.4f}{m['n_rows']:>8}",
        ]
        if m["multi_intent_available"]:
            lines.append(
                f"{'multi-intent rows':24}{m['multi_intent_accuracy']:>10.4f}"
                f"{m['multi_intent_precision']:>11.4f}{m['multi_intent_recall']:>9.4f}"
                f"{m['multi_intent_f1']:>9.4f}{m['multi_intent_n_rows']:>8}"
            )
        else:
            lines.append(f"{'multi-intent rows':24}not available: {m['multi_intent_note']}")
        own = m["majority_class"]
        lines += ["", f"majority class {own['intent']} ({own['share']:.1%} of rows), its own "
                      f"precision {own['precision']:.4f}, recall {own['recall']:.4f}, "
                      f"F1 {own['f1']:.4f} (as the paper's Majority row reports them)"]
        lines += ["", f"{'intent':49}{'precision':>10}{'recall':>9}{'f1':>9}{'support':>9}"]
        for intent, s in m["per_intent"].items():
            lines.append(
                f"{intent:49}{s['precision']:>10.4f}{s['recall']:>9.4f}{s['f1']:>9.4f}"
                f"{s['support']:>9}"
            )
        lines.append("")
        lines.append(f"{m['n_errors']} misclassified rows; "
                     f"prediction took {m['predict_seconds']:.1f} s")
        if "scope" in m:
            from mmintent.evaluation.scope import summary_lines

            lines += ["", "when not to act"
                      + ("" if m["scope"]["calibrated"] else
                         " (the model folder has no calibration: run mmintent calibrate)")]
            lines += [f"  {line}" for line in summary_lines(m["scope"])]
        if "entities" in m:
            from mmintent.evaluation.entities import summary_lines as entity_lines

            lines += ["", *entity_lines(m["entities"])]
        if self.out_dir is not None:
            lines.append(f"files written to {self.out_dir}: "
                         + ", ".join(path.name for path in self.files))
        return "\n".join(lines)


def predict_intents(
    classifier: BatchPredictor, data: EvaluationData, chunk_rows: int = CHUNK_ROWS,
    progress: bool = False,
) -> tuple[list[str], np.ndarray]:
    """Predicted intents (N names) and confidences (N,) in chunks of ``chunk_rows``."""
    from tqdm import tqdm

    predicted: list[str] = []
    confidence = np.empty(len(data.texts), dtype=np.float64)
    starts = range(0, len(data.texts), chunk_rows)
    for start in tqdm(starts, desc="evaluate", unit="chunk", disable=not progress):
        stop = min(start + chunk_rows, len(data.texts))
        batch = classifier.predict_batch(data.texts[start:stop], data.features[start:stop])
        if len(batch) != stop - start:
            raise RuntimeError(f"predict_batch returned {len(batch)} predictions for "
                               f"{stop - start} rows")
        # the 16-way answer, whatever the decision (a stand-in may have no ranking)
        predicted.extend(getattr(p, "top_intent", p.intent) for p in batch)
        confidence[start:stop] = [p.ranking[0][1] if p.ranking else p.confidence
                                  for p in batch]
    return predicted, confidence


def _multi_intent_metrics(data: EvaluationData, predicted: list[str]) -> dict[str, Any]:
    keys = ("accuracy", "precision", "recall", "f1")
    if data.multi_intent is None:
        note = "the data file has no multi_intent column"
        return {"multi_intent_available": False, "multi_intent_note": note,
                "multi_intent_n_rows": None, **{f"multi_intent_{k}": None for k in keys}}
    rows = np.flatnonzero(data.multi_intent)
    if len(rows) == 0:
        note = "the data file has no multi-intent rows"
        return {"multi_intent_available": False, "multi_intent_note": note,
                "multi_intent_n_rows": 0, **{f"multi_intent_{k}": None for k in keys}}
    summary = metrics.classification_summary([data.intents[i] for i in rows],
                                             [predicted[i] for i in rows])
    return {"multi_intent_available": True, "multi_intent_note": "",
            "multi_intent_n_rows": int(len(rows)),
            **{f"multi_intent_{k}": summary[k] for k in keys},
            "multi_intent_averaged_over": summary["averaged_over"]}


def compute_metrics(data: EvaluationData, predicted: list[str]) -> dict[str, Any]:
    """The metrics.json content (without model and timing fields) for true vs predicted."""
    overall = metrics.classification_summary(data.intents, predicted)
    # the most frequent true intent, ties broken by Table 5 order as the majority baseline
    # breaks them (GoToLocation and the four-action intent both hold 4/28 of a full split)
    counts = pd.Series(data.intents).value_counts().reindex(list(INTENTS), fill_value=0)
    majority = str(counts.idxmax())
    own = metrics.intent_scores(data.intents, predicted, majority)
    per_intent = {
        s.intent: {"precision": s.precision, "recall": s.recall, "f1": s.f1,
                   "support": s.support, "predicted": s.predicted}
        for s in metrics.per_intent_scores(data.intents, predicted)
    }
    return {
        **overall,
        **_multi_intent_metrics(data, predicted),
        "majority_class": {"intent": majority, "share": float(counts[majority] / len(predicted)),
                           "precision": own.precision, "recall": own.recall, "f1": own.f1,
                           "note": "the most frequent true intent's own precision/recall/F1, "
                                   "as the paper's Majority row reports them"},
        "per_intent": per_intent,
        "n_errors": int(sum(t != p for t, p in zip(data.intents, predicted))),
    }


def _errors_frame(data: EvaluationData, predicted: list[str], confidence: np.ndarray):
    wrong = np.flatnonzero(np.asarray(data.intents, dtype=object)
                           != np.asarray(predicted, dtype=object))
    frame = pd.DataFrame({
        "row": wrong,
        "text": [data.texts[i] for i in wrong],
        "true": [data.intents[i] for i in wrong],
        "predicted": [predicted[i] for i in wrong],
        "confidence": confidence[wrong],
    })
    for column in data.context.columns:
        frame[column] = data.context[column].to_numpy()[wrong]
    frame["features"] = [json.dumps([round(x, 4) for x in data.features[i]]) for i in wrong]
    return frame


def write_outputs(report: EvaluationReport, out_dir: Path) -> list[Path]:
    """metrics.json, per_intent.csv, confusion_matrix.csv/.png and errors.csv in ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {name: out_dir / name for name in OUTPUT_FILES if name != "reliability.png"}
    paths["metrics.json"].write_text(json.dumps(report.metrics, indent=2, allow_nan=False) + "\n")
    per_intent = pd.DataFrame.from_dict(report.metrics["per_intent"], orient="index")
    per_intent.index.name = "intent"
    per_intent.to_csv(paths["per_intent.csv"], float_format="%.6f")
    confusion = pd.DataFrame(report.confusion, index=list(INTENTS), columns=list(INTENTS))
    confusion.index.name = "true \\ predicted"
    confusion.to_csv(paths["confusion_matrix.csv"])
    m = report.metrics
    plot_confusion(report.confusion, paths["confusion_matrix.png"],
                   f"{report.model_name} on {report.data_file.name}: accuracy "
                   f"{m['accuracy']:.4f}, macro F1 {m['f1']:.4f} ({m['n_rows']} rows)")
    report.errors.to_csv(paths["errors.csv"], index=False, float_format="%.6f")
    if "scope" in m:
        from mmintent.evaluation.plots import plot_reliability

        scope = m["scope"]
        paths["reliability.png"] = plot_reliability(
            {"before (T = 1)": scope["reliability_before"],
             f"after (T = {scope['temperature']:.2f}"
             + (", isotonic top)" if scope.get("top_map") else ")"): scope["reliability_after"]},
            out_dir / "reliability.png",
            f"{report.model_name} on {report.data_file.name}: ECE {scope['ece_before']:.4f} "
            f"before, {scope['ece_after']:.4f} after")
    return list(paths.values())


def evaluate_classifier(
    classifier: BatchPredictor, data: EvaluationData | Path, out_dir: Path | None = None,
    model_dir: Path | None = None, chunk_rows: int = CHUNK_ROWS, progress: bool = False,
    scope: bool = False, out_of_scope: Any = None,
) -> EvaluationReport:
    """Evaluate an already loaded classifier on a data file or its loaded rows (see
    ``evaluate``). With ``scope`` (an ``IntentClassifier``) also the calibration, decision
    and out-of-scope figures (``mmintent.evaluation.scope``; ``out_of_scope`` the loaded
    out-of-scope rows or None), under ``metrics["scope"]``."""
    if not isinstance(data, EvaluationData):
        data = load_evaluation_data(Path(data))
    started = time.perf_counter()
    scope_values = None
    if scope:
        from mmintent.evaluation.scope import evaluate_scope

        scope_values, predicted, confidence = evaluate_scope(
            classifier, data.texts, data.features, data.intents, out_of_scope)
    else:
        predicted, confidence = predict_intents(classifier, data, chunk_rows, progress)
    seconds = time.perf_counter() - started
    unknown = sorted(set(predicted).difference(INTENTS))
    if unknown:
        raise RuntimeError(f"classifier {classifier.name} predicted non-intents {unknown}")
    values = compute_metrics(data, predicted)
    values = {
        "model": classifier.name,
        "model_dir": None if model_dir is None else str(model_dir),
        "data_file": str(data.data_file),
        **values,
        "predict_seconds": seconds,
        "rows_per_second": len(predicted) / seconds if seconds > 0 else math.inf,
    }
    if not math.isfinite(values["rows_per_second"]):
        values["rows_per_second"] = None
    if scope_values is not None:
        values["scope"] = scope_values
    from mmintent.evaluation.entities import entity_figures

    entities = entity_figures(classifier, data.data_file)
    if entities is not None:
        values["entities"] = entities
    report = EvaluationReport(
        model_name=classifier.name, data_file=data.data_file, metrics=values,
        confusion=metrics.confusion_matrix(data.intents, predicted),
        errors=_errors_frame(data, predicted, confidence),
    )
    if out_dir is not None:
        report.out_dir = Path(out_dir)
        partial = partial_folder(report.out_dir)  # renamed into place once all is written
        try:
            written = write_outputs(report, partial)
            replace_folder(partial, report.out_dir, owned=OUTPUT_FILES)
        finally:
            shutil.rmtree(partial, ignore_errors=True)
        report.files = [report.out_dir / path.name for path in written]
    return report


def evaluate(
    model_dir: Path, data_file: Path, out_dir: Path | None = None,
    chunk_rows: int = CHUNK_ROWS, progress: bool = False,
    out_of_scope_file: Path | None = None, scope: bool = True, force: bool = False,
) -> EvaluationReport:
    """Load the model in ``model_dir``, predict every row of ``data_file`` and compute the
    metrics; with ``out_dir``, write metrics.json, per_intent.csv, confusion_matrix.csv,
    confusion_matrix.png, errors.csv and reliability.png there. With ``scope`` also the
    calibration and decision figures, and the out-of-scope ones on ``out_of_scope_file``
    (by default ``out_of_scope_<name>.parquet`` beside ``data_file`` when it exists). A
    missing or damaged model raises ModelError, a bad data file DataError."""
    from mmintent.data.out_of_scope import FILE_PREFIX, load_out_of_scope

    if out_dir is not None:  # before anything is read
        check_out_dir(Path(out_dir), OUTPUT_FILES, "evaluate", force)
    data = load_evaluation_data(Path(data_file))  # fail on bad data before loading a model
    out_of_scope = None
    if scope:
        if out_of_scope_file is None:
            beside = Path(data_file).with_name(f"{FILE_PREFIX}{Path(data_file).name}")
            out_of_scope_file = beside if beside.is_file() else None
        if out_of_scope_file is not None:
            out_of_scope = load_out_of_scope(Path(out_of_scope_file))
    classifier = IntentClassifier.load(model_dir)
    return evaluate_classifier(classifier, data, out_dir, Path(model_dir), chunk_rows, progress,
                               scope=scope, out_of_scope=out_of_scope)
