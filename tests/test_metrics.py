import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn import metrics as skm

from mmintent.core.intents import INTENTS
from mmintent.evaluation import metrics

GO, PICK, PUT = INTENTS[0], INTENTS[1], INTENTS[2]

# A fixed case: 3 intents occur, one of them (PUT) is never predicted right, one intent
# (INTENTS[3]) is predicted but never occurs.
Y_TRUE = [GO, GO, GO, GO, PICK, PICK, PUT, PUT, PUT, GO]
Y_PRED = [GO, GO, PICK, GO, PICK, INTENTS[3], GO, PICK, GO, GO]


def test_confusion_matrix_matches_sklearn_in_table5_order():
    ours = metrics.confusion_matrix(Y_TRUE, Y_PRED)
    theirs = skm.confusion_matrix(Y_TRUE, Y_PRED, labels=list(INTENTS))
    assert ours.shape == (16, 16)
    np.testing.assert_array_equal(ours, theirs)
    assert ours[0, 0] == 4 and ours[2, 0] == 2 and ours.sum() == len(Y_TRUE)


def test_accuracy_and_macro_scores_match_sklearn_fixed_case():
    assert metrics.accuracy(Y_TRUE, Y_PRED) == pytest.approx(skm.accuracy_score(Y_TRUE, Y_PRED))
    assert metrics.accuracy(Y_TRUE, Y_PRED) == pytest.approx(0.5)
    p, r, f = metrics.macro_scores(Y_TRUE, Y_PRED)
    sp, sr, sf, _ = skm.precision_recall_fscore_support(
        Y_TRUE, Y_PRED, labels=sorted(set(Y_TRUE)), average="macro", zero_division=0
    )
    assert (p, r, f) == pytest.approx((sp, sr, sf))
    # by hand: GO p 4/6 r 4/5, PICK p 1/3 r 1/2, PUT p 0 r 0 (never predicted)
    assert p == pytest.approx((4 / 6 + 1 / 3 + 0) / 3)
    assert r == pytest.approx((4 / 5 + 1 / 2 + 0) / 3)
    # over the fixed 16, intents that neither occur nor are predicted count as 0
    p16, r16, f16 = metrics.macro_scores(Y_TRUE, Y_PRED, labels=INTENTS)
    sp, sr, sf, _ = skm.precision_recall_fscore_support(
        Y_TRUE, Y_PRED, labels=list(INTENTS), average="macro", zero_division=0
    )
    assert (p16, r16, f16) == pytest.approx((sp, sr, sf))
    assert p16 < p
    assert metrics.averaged_intents(Y_TRUE) == [GO, PICK, PUT]


def test_per_intent_scores_match_sklearn_and_handle_zero_division():
    scores = metrics.per_intent_scores(Y_TRUE, Y_PRED)
    sp, sr, sf, ss = skm.precision_recall_fscore_support(
        Y_TRUE, Y_PRED, labels=list(INTENTS), zero_division=0
    )
    assert [s.intent for s in scores] == list(INTENTS)
    np.testing.assert_allclose([s.precision for s in scores], sp)
    np.testing.assert_allclose([s.recall for s in scores], sr)
    np.testing.assert_allclose([s.f1 for s in scores], sf)
    np.testing.assert_array_equal([s.support for s in scores], ss)
    put = scores[2]
    assert (put.precision, put.recall, put.f1, put.support, put.predicted) == (0, 0, 0, 3, 0)
    assert scores[3].support == 0 and scores[3].predicted == 1 and scores[3].precision == 0


def test_majority_class_own_scores_reproduce_paper_majority_row():
    # Majority predicts GoToLocation everywhere; with GoToLocation 1/7 of the rows its own
    # precision is 1/7 = 0.142..., recall 1, F1 0.25 (the paper's 0.142 / 1.0 / 0.248).
    y_true = [GO] * 4 + [INTENTS[i] for i in range(1, 16) for _ in range(2)][:24]
    y_pred = [GO] * len(y_true)
    own = metrics.intent_scores(y_true, y_pred, GO)
    assert own.precision == pytest.approx(4 / 28)
    assert own.recall == 1.0
    assert own.f1 == pytest.approx(skm.f1_score(y_true, y_pred, labels=[GO], average="macro"))
    p, r, f = metrics.macro_scores(y_true, y_pred)
    assert p == pytest.approx(skm.precision_score(y_true, y_pred, average="macro",
                                                  zero_division=0))
    assert p < own.precision and r < own.recall


def test_bad_labels_and_lengths_are_rejected():
    with pytest.raises(ValueError, match="not one of the 16 intents"):
        metrics.confusion_matrix([GO], ["Dance"])
    with pytest.raises(ValueError, match="1 true labels but 2 predictions"):
        metrics.accuracy([GO], [GO, GO])
    with pytest.raises(ValueError, match="not intents"):
        metrics.macro_scores([GO], [GO], labels=["Dance"])
    with pytest.raises(ValueError, match="unknown intent"):
        metrics.intent_scores([GO], [GO], "Dance")


def test_empty_input_gives_zeros():
    assert metrics.accuracy([], []) == 0.0
    assert metrics.macro_scores([], []) == (0.0, 0.0, 0.0)
    assert metrics.confusion_matrix([], []).sum() == 0


labels = st.lists(st.sampled_from(INTENTS), min_size=1, max_size=60)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_random_inputs_match_sklearn(data):
    y_true = data.draw(labels)
    y_pred = data.draw(st.lists(st.sampled_from(INTENTS), min_size=len(y_true),
                                max_size=len(y_true)))
    assert metrics.accuracy(y_true, y_pred) == pytest.approx(skm.accuracy_score(y_true, y_pred))
    sp, sr, sf, _ = skm.precision_recall_fscore_support(
        y_true, y_pred, labels=sorted(set(y_true)), average="macro", zero_division=0
    )
    assert metrics.macro_scores(y_true, y_pred) == pytest.approx((sp, sr, sf))
    sp, sr, sf, _ = skm.precision_recall_fscore_support(
        y_true, y_pred, labels=list(INTENTS), average="macro", zero_division=0
    )
    assert metrics.macro_scores(y_true, y_pred, labels=INTENTS) == pytest.approx((sp, sr, sf))
    np.testing.assert_array_equal(
        metrics.confusion_matrix(y_true, y_pred),
        skm.confusion_matrix(y_true, y_pred, labels=list(INTENTS)),
    )
