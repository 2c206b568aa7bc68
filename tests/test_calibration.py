"""Temperature scaling, ECE, AUROC, FPR at 95 % TPR and thresholds for a budget."""

from __future__ import annotations

import numpy as np
import pytest

from mmintent.scope.calibration import (
    auroc, expected_calibration_error, fit_temperature, floor_for_budget, fpr_at_tpr,
    negative_log_likelihood, reliability_bins, softmax, threshold_for_budget,
)


def _overconfident(rng, n=4000, k=5, scale=4.0):
    """Scores whose softmax at T = 1 is too sure: labels drawn from softmax(logits),
    scores = scale x logits."""
    logits = rng.normal(size=(n, k))
    probabilities = softmax(logits)
    labels = np.array([rng.choice(k, p=p) for p in probabilities])
    return logits * scale, labels


def test_temperature_recovers_the_scale():
    scores, labels = _overconfident(np.random.default_rng(0))
    temperature = fit_temperature(scores, labels)
    assert temperature == pytest.approx(4.0, rel=0.1)
    assert negative_log_likelihood(scores, labels, temperature) < \
        negative_log_likelihood(scores, labels, 1.0)


def test_calibration_lowers_ece():
    scores, labels = _overconfident(np.random.default_rng(1))
    correct = scores.argmax(axis=1) == labels
    before = expected_calibration_error(softmax(scores).max(axis=1), correct)
    after = expected_calibration_error(
        softmax(scores, fit_temperature(scores, labels)).max(axis=1), correct)
    assert before > 0.1 and after < 0.03


def test_ece_by_hand():
    # two bins used: 0.9 confident (1 of 2 right), 0.2 confident (1 of 1 right)
    confidence = np.array([0.9, 0.9, 0.2])
    correct = np.array([True, False, True])
    expected = 2 / 3 * abs(0.5 - 0.9) + 1 / 3 * abs(1.0 - 0.2)
    assert expected_calibration_error(confidence, correct) == pytest.approx(expected)
    bins = reliability_bins(confidence, correct)
    assert len(bins) == 15 and sum(b["count"] for b in bins) == 3
    assert bins[0]["low"] == 0.0 and bins[-1]["high"] == 1.0
    # a confidence of exactly 1 falls in the last bin, 0 in the first
    edges = reliability_bins(np.array([0.0, 1.0]), np.array([True, True]))
    assert edges[0]["count"] == 1 and edges[-1]["count"] == 1


def test_auroc_against_scikit_learn():
    from sklearn.metrics import roc_auc_score

    rng = np.random.default_rng(2)
    positive = np.round(rng.normal(1.0, 1.0, 300), 1)  # rounded: ties
    negative = np.round(rng.normal(0.0, 1.0, 500), 1)
    expected = roc_auc_score(np.r_[np.ones(300), np.zeros(500)], np.r_[positive, negative])
    assert auroc(positive, negative) == pytest.approx(expected)
    assert auroc(np.array([2.0]), np.array([1.0])) == 1.0
    assert auroc(np.array([1.0]), np.array([2.0])) == 0.0


def test_fpr_at_95_tpr():
    positive = np.arange(100, dtype=float)  # 95 % of them are >= 5
    negative = np.array([4.0, 5.0, 6.0, 50.0])
    assert fpr_at_tpr(positive, negative) == pytest.approx(3 / 4)


def test_thresholds_respect_the_budget():
    scores = np.random.default_rng(3).random(1000)
    threshold = threshold_for_budget(scores, 0.01)
    assert (scores >= threshold).sum() == 10
    ranked = np.sort(scores)  # halfway between the last row left and the first flagged
    assert threshold == pytest.approx((ranked[-11] + ranked[-10]) / 2)
    floor = floor_for_budget(scores, 0.01)
    assert (scores < floor).sum() == 10
    assert floor == pytest.approx((ranked[9] + ranked[10]) / 2)
    assert not np.isin([threshold, floor], scores).any()  # no row on a threshold
    assert threshold_for_budget(scores, 0.0) > scores.max()
    assert floor_for_budget(scores, 0.0) == pytest.approx(scores.min() - 1e-6)
    assert threshold_for_budget(scores, 0.0) == pytest.approx(scores.max() + 1e-6)


def test_top_map_fixes_underconfidence_and_keeps_rankings():
    from mmintent.scope.calibration import apply_top_map, fit_top_map

    rng = np.random.default_rng(4)
    # under-confident: rows at confidence c are right with probability sqrt(c)
    probabilities = softmax(rng.normal(size=(5000, 6)) * 2.0)
    top = probabilities.max(axis=1)
    correct = rng.random(5000) < np.sqrt(top)
    knots = fit_top_map(top, correct)
    assert all(b >= a for a, b in zip(knots[1], knots[1][1:]))  # isotonic
    mapped = apply_top_map(probabilities, knots)
    assert np.allclose(mapped.sum(axis=1), 1.0)
    assert (mapped.argmax(axis=1) == probabilities.argmax(axis=1)).all()
    before = expected_calibration_error(top, correct)
    after = expected_calibration_error(mapped.max(axis=1), correct)
    assert before > 0.1 and after < 0.03
