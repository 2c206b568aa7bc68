"""Measuring when a model does not act: calibration, out-of-scope detection, the decisions.

``score_rows`` runs a classifier once over in-scope rows (and out-of-scope rows) and keeps
what every measure needs: the raw intent scores, the detector's scores and the stop rule's
verdicts. ``scope_metrics`` turns them, for a temperature and thresholds, into the figures of
``mmintent evaluate`` and ``mmintent calibrate``:

- ``ece_before`` / ``ece_after``: expected calibration error (15 bins) of the top confidence
  on the in-scope rows at temperature 1 and calibrated (the model's temperature and top map), with their
  reliability bins;
- ``auroc``, ``fpr_at_95_tpr``: the detector's score separating out-of-scope rows (positive)
  from in-scope rows, beside the same figures for the classifier's own top confidence
  (``max_softmax_auroc``: the "before" of a model without a detector);
- ``out_of_scope_detected``: the detector's recall at the refuse threshold (the share of
  out-of-scope rows it scores at or above it); ``out_of_scope_refused``: the rows whose decision
  is ``refuse``, lower by the rows the stop rule takes first ("close the door, wait, open it"),
  which are stopped, not refused; ``out_of_scope_not_acted`` (refused, asked or stopped),
  overall and per source and category;
- all of the out-of-scope figures over the rows that count (``counted``): an ALFRED row whose
  words read as an in-scope command (``OutOfScopeRows.reads_in_scope``) is no missed refusal;
  those rows' own decisions are ``out_of_scope_reads_in_scope``, and
  ``out_of_scope_refused_all_rows`` is the recall over every row, them included;
- ``in_scope_lost_act``: the share of in-scope rows whose decision is not ``act`` (ask,
  refuse, stop; each also counted), and ``accuracy`` (16-way, whatever the decision).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from mmintent.scope.calibration import (
    auroc, expected_calibration_error, fpr_at_tpr, reliability_bins, softmax,
)
from mmintent.scope.decisions import (
    ACT,
    ASK,
    HANDS_FLOOR,
    REFUSE,
    STOP,
    Calibration,
    Thresholds,
)
from mmintent.scope.stop import default_rule


@dataclass
class ScoredRows:
    """One classifier's raw outputs on N rows."""

    texts: list[str]
    scores: np.ndarray  # (N, K) raw intent scores
    out_of_scope: np.ndarray | None  # (N,) detector scores, or None without a detector
    stopped: np.ndarray  # (N,) bool: the stop rule fires
    labels: np.ndarray | None  # (N,) intent ids for in-scope rows, None for out-of-scope
    hands: np.ndarray | None = None  # (N,) share of probability on intents that fit the
    # agent's hands (models.feasible.hands_share), None for a model without feasible_intents


def score_rows(classifier: Any, texts: list[str], features: np.ndarray,
               labels: np.ndarray | None = None, chunk_rows: int = 4096) -> ScoredRows:
    """Run ``classifier`` (an ``IntentClassifier``) over the rows in chunks."""
    scores, oos, hands = [], [], []
    for start in range(0, len(texts), chunk_rows):
        chunk = texts[start:start + chunk_rows]
        rows = classifier.encode(chunk, features[start:start + chunk_rows])
        chunk_scores, chunk_hands = classifier.scores_and_hands(
            rows, features[start:start + chunk_rows])
        scores.append(chunk_scores)
        if chunk_hands is not None:
            hands.append(chunk_hands)
        detector = classifier.out_of_scope_scores(chunk, rows)
        if detector is not None:
            oos.append(detector)
    rule = default_rule()
    stopped = np.array([rule.is_stop(text) for text in texts], dtype=bool)
    return ScoredRows(list(texts), np.concatenate(scores), np.concatenate(oos) if oos else None,
                      stopped, labels, np.concatenate(hands) if hands else None)


def decisions(rows: ScoredRows, calibration: Calibration, thresholds: Thresholds
              ) -> tuple[np.ndarray, np.ndarray]:
    """(N,) decision names and (N,) calibrated top confidences, as ``decisions.decide``
    makes them (stop, then refuse, then ask, else act)."""
    confidence = calibration.probabilities(rows.scores).max(axis=1)
    out = np.full(len(confidence), ACT, dtype=object)
    if thresholds.ask is not None:
        out[confidence < thresholds.ask] = ASK
    if rows.hands is not None:
        out[rows.hands < HANDS_FLOOR] = ASK
    if thresholds.refuse is not None and rows.out_of_scope is not None:
        out[rows.out_of_scope >= thresholds.refuse] = REFUSE
    out[rows.stopped] = STOP
    return out, confidence


def scope_metrics(in_scope: ScoredRows, out_of_scope: ScoredRows | None,
                  calibration: Calibration, thresholds: Thresholds,
                  sources: list[str] | None = None,
                  categories: list[str] | None = None,
                  counted: np.ndarray | None = None) -> dict[str, Any]:
    """The figures listed in the module docstring (JSON-ready), with ``calibration``'s
    confidences as "after"; ``counted`` ((N,) bool, default all) the out-of-scope rows that
    count as out of scope."""
    before = softmax(in_scope.scores, 1.0)
    after = calibration.probabilities(in_scope.scores)
    correct = before.argmax(axis=1) == in_scope.labels
    made, _ = decisions(in_scope, calibration, thresholds)
    counts = Counter(made.tolist())
    result: dict[str, Any] = {
        "temperature": calibration.temperature,
        "top_map": calibration.top_map is not None,
        "thresholds": {"ask": thresholds.ask, "refuse": thresholds.refuse},
        "in_scope_rows": int(len(made)),
        "accuracy": float(correct.mean()),
        "ece_before": expected_calibration_error(before.max(axis=1), correct),
        "ece_after": expected_calibration_error(after.max(axis=1), correct),
        "reliability_before": reliability_bins(before.max(axis=1), correct),
        "reliability_after": reliability_bins(after.max(axis=1), correct),
        "in_scope_decisions": {d: int(counts.get(d, 0)) for d in (ACT, ASK, REFUSE, STOP)},
        "in_scope_lost_act": float((made != ACT).mean()),
        "in_scope_asked_were_wrong": (float((~correct[made == ASK]).mean())
                                      if counts.get(ASK) else None),
        "false_stops": int(in_scope.stopped.sum()),
    }
    if out_of_scope is None:
        return result
    all_made, _ = decisions(out_of_scope, calibration, thresholds)
    counted = (np.ones(len(all_made), dtype=bool) if counted is None
               else np.asarray(counted, dtype=bool))
    oos_made = all_made[counted]
    read = all_made[~counted]
    positive_conf = softmax(out_of_scope.scores[counted], 1.0).max(axis=1)
    positive = None if out_of_scope.out_of_scope is None else out_of_scope.out_of_scope[counted]
    result.update({
        "out_of_scope_rows": int(len(oos_made)),
        # the classifier alone, as it was before: a lower top confidence should mean out of
        # scope
        "max_softmax_auroc": auroc(-positive_conf, -before.max(axis=1)),
        "max_softmax_fpr_at_95_tpr": fpr_at_tpr(-positive_conf, -before.max(axis=1)),
        "out_of_scope_decisions": {d: int((oos_made == d).sum()) for d in (ACT, ASK, REFUSE,
                                                                           STOP)},
        "out_of_scope_refused": float((oos_made == REFUSE).mean()),
        "out_of_scope_not_acted": float((oos_made != ACT).mean()),
        "out_of_scope_detected": (
            float((positive >= thresholds.refuse).mean())
            if positive is not None and thresholds.refuse is not None and len(positive)
            else None),
        "out_of_scope_refused_all_rows": float((all_made == REFUSE).mean()),
        "out_of_scope_reads_in_scope": {
            "rows": int(len(read)),
            "decisions": {d: int((read == d).sum()) for d in (ACT, ASK, REFUSE, STOP)}},
    })
    if positive is not None and in_scope.out_of_scope is not None:
        result["auroc"] = auroc(positive, in_scope.out_of_scope)
        result["fpr_at_95_tpr"] = fpr_at_tpr(positive, in_scope.out_of_scope)
    else:
        result["auroc"] = result["fpr_at_95_tpr"] = None
    for name, groups in (("by_source", sources), ("by_category", categories)):
        if groups is None:
            continue
        table = {}
        labels = np.asarray(groups, dtype=object)[counted]
        for group in sorted(set(labels.tolist())):
            members = labels == group
            entry = {"rows": int(members.sum()),
                     "refused": float((oos_made[members] == REFUSE).mean()),
                     "not_acted": float((oos_made[members] != ACT).mean())}
            if result["auroc"] is not None:
                entry["auroc"] = auroc(positive[members], in_scope.out_of_scope)
            table[group] = entry
        result[f"out_of_scope_{name}"] = table
    return result


def summary_lines(metrics: dict[str, Any]) -> list[str]:
    """A few readable lines of ``scope_metrics``."""
    m = metrics
    mapped = " and an isotonic map of the top confidence" if m.get("top_map") else ""
    lines = [f"calibration: temperature {m['temperature']:.3f}{mapped}, ECE (15 bins) "
             f"{m['ece_before']:.4f} before, {m['ece_after']:.4f} after",
             f"thresholds: ask {_fmt(m['thresholds']['ask'])}, refuse "
             f"{_fmt(m['thresholds']['refuse'])}",
             f"in-scope rows: {m['in_scope_rows']:,}, {m['in_scope_lost_act']:.2%} lose act ("
             + ", ".join(f"{d} {n:,}" for d, n in m["in_scope_decisions"].items()) + ")"]
    if "out_of_scope_rows" in m:
        auroc_text = "no detector" if m["auroc"] is None else (
            f"AUROC {m['auroc']:.4f}, FPR at 95 % TPR {m['fpr_at_95_tpr']:.4f}")
        lines += [f"out-of-scope rows: {m['out_of_scope_rows']:,}: {auroc_text}; "
                  f"max-softmax AUROC {m['max_softmax_auroc']:.4f}",
                  f"  refused {m['out_of_scope_refused']:.2%}, not acted on "
                  f"{m['out_of_scope_not_acted']:.2%}"
                  + ("" if m.get("out_of_scope_detected") is None else
                     f"; the detector's recall at the refuse threshold "
                     f"{m['out_of_scope_detected']:.2%} (the stop rule takes some first)")]
        read = m.get("out_of_scope_reads_in_scope")
        if read and read["rows"]:
            lines.append(f"  not counted: {read['rows']:,} ALFRED rows whose words read as an "
                         f"in-scope command ({read['decisions'][REFUSE]:,} refused); over every "
                         f"row {m['out_of_scope_refused_all_rows']:.2%} refused")
        for source, entry in m.get("out_of_scope_by_source", {}).items():
            extra = f", AUROC {entry['auroc']:.4f}" if "auroc" in entry else ""
            lines.append(f"  {source:>12}: {entry['rows']:>6,} rows, refused "
                         f"{entry['refused']:.2%}, not acted on {entry['not_acted']:.2%}{extra}")
    return lines


def scope_markdown(metrics: dict[str, Any], reliability_image: str | None = None) -> list[str]:
    """``scope_metrics`` (of ``mmintent evaluate``) as the reproduction report's section."""
    m = metrics
    rows = [("calibration", f"temperature {m['temperature']:.3f}"
             + (" and an isotonic map of the top confidence" if m.get("top_map") else "")),
            ("ECE (15 bins) before / after", f"{m['ece_before']:.4f} / {m['ece_after']:.4f}"),
            ("thresholds: ask / refuse", f"{_fmt(m['thresholds']['ask'])} / "
                                         f"{_fmt(m['thresholds']['refuse'])}"),
            ("16-way accuracy (whatever the decision)", f"{m['accuracy']:.4f}"),
            ("in-scope rows losing `act`", f"{m['in_scope_lost_act']:.2%} of "
             f"{m['in_scope_rows']:,} (" + ", ".join(f"{d} {n:,}" for d, n in
                                                     m["in_scope_decisions"].items()) + ")")]
    if "out_of_scope_rows" in m:
        rows += [("out-of-scope rows", f"{m['out_of_scope_rows']:,}"),
                 ("out-of-scope AUROC / FPR at 95 % TPR", "no detector" if m["auroc"] is None
                  else f"{m['auroc']:.4f} / {m['fpr_at_95_tpr']:.4f}"),
                 ("the classifier's own top confidence: AUROC", f"{m['max_softmax_auroc']:.4f}")]
        if m.get("out_of_scope_detected") is not None:
            rows.append(("the detector's recall at the refuse threshold",
                         f"{m['out_of_scope_detected']:.2%}"))
        rows += [("refused / not acted on (refused, asked, stopped)",
                  f"{m['out_of_scope_refused']:.2%} / {m['out_of_scope_not_acted']:.2%}")]
        read = m.get("out_of_scope_reads_in_scope")
        if read and read["rows"]:
            every = m["out_of_scope_refused_all_rows"]
            rows.append(("ALFRED rows whose words read in scope (not counted): rows, refused; "
                         "refused over every row",
                         f"{read['rows']:,}, {read['decisions'][REFUSE]:,}; {every:.2%}"))
        for source, entry in m.get("out_of_scope_by_source", {}).items():
            rows.append((f"refused: {source}", f"{entry['refused']:.2%} of {entry['rows']:,}"))
    out = ["| | |", "|---|---:|", *(f"| {name} | {value} |" for name, value in rows), ""]
    if reliability_image:
        out += [f"![Reliability before and after calibration]({reliability_image})", ""]
    return out


def _fmt(value: float | None) -> str:
    return "none" if value is None else f"{value:.4f}"


def evaluate_scope(classifier: Any, texts: list[str], features: np.ndarray,
                   intents: list[str], out_of_scope: Any | None = None
                   ) -> tuple[dict[str, Any], list[str], np.ndarray]:
    """Score in-scope rows (and ``out_of_scope``, an ``OutOfScopeRows``) once; returns the
    ``scope_metrics`` at the classifier's temperature and thresholds, the 16-way predicted
    intents and their calibrated confidences."""
    from mmintent.core.intents import INTENTS

    labels = np.array([INTENTS.index(i) for i in intents], dtype=np.int64)
    rows = score_rows(classifier, texts, features, labels)
    oos_rows = None if out_of_scope is None else score_rows(
        classifier, out_of_scope.texts, out_of_scope.features)
    calibration = classifier.calibration
    metrics = scope_metrics(rows, oos_rows, calibration, calibration.thresholds,
                            None if out_of_scope is None else out_of_scope.sources,
                            None if out_of_scope is None else out_of_scope.categories,
                            None if out_of_scope is None else out_of_scope.counted())
    metrics["calibrated"] = calibration.details is not None
    metrics["detector"] = classifier.detector is not None
    metrics["out_of_scope_file"] = None if out_of_scope is None else str(out_of_scope.data_file)
    probabilities = calibration.probabilities(rows.scores)
    predicted = [INTENTS[i] for i in probabilities.argmax(axis=1)]
    return metrics, predicted, probabilities.max(axis=1)
