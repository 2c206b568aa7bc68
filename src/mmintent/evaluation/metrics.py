"""Classification metrics over the 16 intents, in numpy (docs/models.md).

Accuracy is micro (the share of rows predicted right); precision, recall and F1 are computed
per intent and macro-averaged. Zero divisions count as 0 (an intent never predicted has
precision 0; one that never occurs has recall 0), as scikit-learn's ``zero_division=0``.

Macro averages run over the intents that occur in the true labels: on a complete split all 16
intents. A subset such as the multi-intent rows holds only some of them (8); averaging in a 0
for every intent that does not occur would measure the subset's composition, not the model,
and so would counting an intent that does not occur but is predicted once (its precision,
recall and F1 are all 0). A wrong prediction still costs the true intent's recall and the
accuracy. This equals scikit-learn's ``average="macro", labels=sorted(set(y_true))``; pass
``labels=INTENTS`` to average over the fixed 16 instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mmintent.core.intents import INTENTS


@dataclass(frozen=True)
class IntentScores:
    """Precision, recall and F1 of one intent, with its support (true rows) and predicted rows."""

    intent: str  # the intent's name, e.g. "GoToLocation+PutObject"
    precision: float  # right predictions of it / all predictions of it (0 if never predicted)
    recall: float  # right predictions of it / its true rows (0 if it never occurs)
    f1: float  # harmonic mean of precision and recall (0 if both are 0)
    support: int  # rows whose true intent it is
    predicted: int  # rows predicted as it


def _index(labels: Sequence[str], names: Sequence[str], what: str) -> np.ndarray:
    """Map names to their position in ``labels``; ValueError for a name outside them."""
    position = {label: i for i, label in enumerate(labels)}
    try:
        return np.fromiter((position[name] for name in names), dtype=np.int64, count=len(names))
    except KeyError as error:
        raise ValueError(
            f"{what} holds {error.args[0]!r}, which is not one of the {len(labels)} intents"
        ) from None


def confusion_matrix(
    y_true: Sequence[str], y_pred: Sequence[str], labels: Sequence[str] = INTENTS
) -> np.ndarray:
    """Counts of (true, predicted) pairs: array (K, K), rows true, columns predicted, in the
    order of ``labels`` (the paper's Table 5 order by default)."""
    if len(y_true) != len(y_pred):
        raise ValueError(f"{len(y_true)} true labels but {len(y_pred)} predictions")
    k = len(labels)
    true_idx = _index(labels, y_true, "y_true")
    pred_idx = _index(labels, y_pred, "y_pred")
    counts = np.bincount(true_idx * k + pred_idx, minlength=k * k)
    return counts.reshape(k, k)


def accuracy(y_true: Sequence[str], y_pred: Sequence[str]) -> float:
    """The share of rows whose prediction equals the truth (0 for no rows)."""
    if len(y_true) != len(y_pred):
        raise ValueError(f"{len(y_true)} true labels but {len(y_pred)} predictions")
    if len(y_true) == 0:
        return 0.0
    return float(np.mean(np.asarray(y_true, dtype=object) == np.asarray(y_pred, dtype=object)))


def _safe_divide(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    """Element-wise numerator / denominator, 0 where the denominator is 0."""
    out = np.zeros(numerator.shape, dtype=np.float64)
    np.divide(numerator, denominator, out=out, where=denominator != 0)
    return out


def scores_from_confusion(
    matrix: np.ndarray, labels: Sequence[str] = INTENTS
) -> list[IntentScores]:
    """Per-intent precision, recall, F1, support and predicted counts from a (K, K)
    confusion matrix (rows true, columns predicted)."""
    matrix = np.asarray(matrix, dtype=np.int64)
    hits = np.diag(matrix).astype(np.float64)  # (K,)
    support = matrix.sum(axis=1)  # (K,) true rows per intent
    predicted = matrix.sum(axis=0)  # (K,) predictions per intent
    precision = _safe_divide(hits, predicted.astype(np.float64))
    recall = _safe_divide(hits, support.astype(np.float64))
    f1 = _safe_divide(2 * precision * recall, precision + recall)
    return [
        IntentScores(label, float(p), float(r), float(f), int(s), int(n))
        for label, p, r, f, s, n in zip(labels, precision, recall, f1, support, predicted)
    ]


def per_intent_scores(
    y_true: Sequence[str], y_pred: Sequence[str], labels: Sequence[str] = INTENTS
) -> list[IntentScores]:
    """Precision, recall, F1, support and predicted count of every intent in ``labels``."""
    return scores_from_confusion(confusion_matrix(y_true, y_pred, labels), labels)


def macro_scores(
    y_true: Sequence[str], y_pred: Sequence[str], labels: Sequence[str] | None = None
) -> tuple[float, float, float]:
    """Macro-averaged (precision, recall, F1), F1 being the mean of per-intent F1s.

    ``labels=None`` averages over the intents occurring in ``y_true`` (all names in both must
    be among the 16); a sequence of names averages over exactly those.
    """
    scores = per_intent_scores(y_true, y_pred, INTENTS)
    if labels is None:
        chosen = [s for s in scores if s.support > 0]
    else:
        wanted = set(labels)
        unknown = wanted.difference(INTENTS)
        if unknown:
            raise ValueError(f"labels holds {sorted(unknown)!r}, which are not intents")
        chosen = [s for s in scores if s.intent in wanted]
    if not chosen:
        return 0.0, 0.0, 0.0
    return (
        float(np.mean([s.precision for s in chosen])),
        float(np.mean([s.recall for s in chosen])),
        float(np.mean([s.f1 for s in chosen])),
    )


def averaged_intents(y_true: Sequence[str]) -> list[str]:
    """The intents that ``macro_scores(..., labels=None)`` averages over, in Table 5 order."""
    present = set(y_true)
    return [intent for intent in INTENTS if intent in present]


def intent_scores(y_true: Sequence[str], y_pred: Sequence[str], intent: str) -> IntentScores:
    """The scores of a single intent, e.g. the majority class's own precision/recall/F1 that
    the paper's Majority row reports (docs/models.md)."""
    for scores in per_intent_scores(y_true, y_pred, INTENTS):
        if scores.intent == intent:
            return scores
    raise ValueError(f"unknown intent {intent!r}: expected one of {', '.join(INTENTS)}")


def classification_summary(y_true: Sequence[str], y_pred: Sequence[str]) -> dict:
    """Accuracy and macro precision/recall/F1 with the row count, as one JSON-ready dict."""
    precision, recall, f1 = macro_scores(y_true, y_pred)
    return {
        "n_rows": len(y_true),
        "accuracy": accuracy(y_true, y_pred),
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "averaged_over": len(averaged_intents(y_true)),
    }


def text_only_ceiling(texts: Sequence[str], y_true: Sequence[str]) -> float:
    """The best accuracy any function of the text alone can reach on these rows: each
    distinct text answered with its most frequent true intent there. Where the same words
    occur in scenes with different intents, a model that does not see the scene cannot
    do better (docs/dataset.md, "What text alone can reach")."""
    if len(texts) != len(y_true):
        raise ValueError(f"{len(texts)} texts but {len(y_true)} labels")
    if not texts:
        return float("nan")
    counts: dict[str, dict[str, int]] = {}
    for text, intent in zip(texts, y_true):
        per_text = counts.setdefault(text, {})
        per_text[intent] = per_text.get(intent, 0) + 1
    return sum(max(per_text.values()) for per_text in counts.values()) / len(texts)
