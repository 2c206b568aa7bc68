import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sklearn import metrics as skm

from mmintent.core.errors import DataError
from mmintent.core.intents import INTENTS
from mmintent.evaluation.evaluate import evaluate_classifier, load_evaluation_data


@dataclass(frozen=True)
class StandInPrediction:
    intent: str
    confidence: float
    ranking: list


class FeatureIndexClassifier:
    """Follows the IntentClassifier API: predicts INTENTS[round(features[0])], so a test
    decides each prediction through the features it writes."""

    name = "stand-in"
    uses_scene = True

    def __init__(self):
        self.batch_sizes = []

    def predict_batch(self, texts, features):
        assert features.shape == (len(texts), 4)
        self.batch_sizes.append(len(texts))
        return [StandInPrediction(INTENTS[int(round(f[0]))], 0.75, []) for f in features]


def make_frame(n=40, seed=0):
    rng = np.random.default_rng(seed)
    true_idx = rng.integers(0, 16, size=n)
    pred_idx = np.where(rng.random(n) < 0.7, true_idx, rng.integers(0, 16, size=n))
    return pd.DataFrame({
        "id": [f"row-{i}" for i in range(n)],
        "command": rng.choice(["H", "G1", "PG2U"], size=n),
        "text": [f"command number {i}" for i in range(n)],
        "features": [[float(p), 1.0, 2.0, 30.0] for p in pred_idx],
        "intent": [INTENTS[i] for i in true_idx],
        "multi_intent": rng.random(n) < 0.5,
    }), [INTENTS[i] for i in pred_idx]


def write(frame, tmp_path, name="data.parquet"):
    path = tmp_path / name
    frame.to_parquet(path)
    return path


def test_metrics_and_files_match_sklearn(tmp_path):
    frame, predicted = make_frame()
    path = write(frame, tmp_path)
    out = tmp_path / "eval"
    report = evaluate_classifier(FeatureIndexClassifier(), path, out, chunk_rows=7)
    y_true = frame["intent"].tolist()
    m = report.metrics
    assert m["accuracy"] == pytest.approx(skm.accuracy_score(y_true, predicted))
    p, r, f, _ = skm.precision_recall_fscore_support(
        y_true, predicted, labels=sorted(set(y_true)), average="macro", zero_division=0)
    assert (m["precision"], m["recall"], m["f1"]) == pytest.approx((p, r, f))
    multi = frame["multi_intent"].to_numpy()
    mt = [t for t, k in zip(y_true, multi) if k]
    mp = [q for q, k in zip(predicted, multi) if k]
    assert m["multi_intent_accuracy"] == pytest.approx(skm.accuracy_score(mt, mp))
    assert m["multi_intent_f1"] == pytest.approx(
        skm.f1_score(mt, mp, labels=sorted(set(mt)), average="macro", zero_division=0))
    assert m["multi_intent_n_rows"] == int(multi.sum())
    assert m["n_rows"] == 40 and m["model"] == "stand-in" and m["data_file"] == str(path)
    assert list(m["per_intent"]) == list(INTENTS)

    on_disk = json.loads((out / "metrics.json").read_text())
    for key in ("accuracy", "precision", "recall", "f1", "multi_intent_accuracy", "per_intent"):
        assert on_disk[key] == m[key]
    confusion = pd.read_csv(out / "confusion_matrix.csv", index_col=0)
    np.testing.assert_array_equal(
        confusion.to_numpy(), skm.confusion_matrix(y_true, predicted, labels=list(INTENTS)))
    assert list(confusion.columns) == list(INTENTS)
    per_intent = pd.read_csv(out / "per_intent.csv", index_col=0)
    np.testing.assert_allclose(
        per_intent["f1"], skm.f1_score(y_true, predicted, labels=list(INTENTS), average=None,
                                       zero_division=0), atol=1e-6)
    errors = pd.read_csv(out / "errors.csv")
    assert len(errors) == sum(t != q for t, q in zip(y_true, predicted)) == m["n_errors"]
    assert set(errors.columns) >= {"text", "true", "predicted", "confidence", "id", "command"}
    assert (errors["true"] != errors["predicted"]).all()
    assert (out / "confusion_matrix.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "multi-intent rows" in report.summary() and "stand-in" in report.summary()


def test_predicts_in_chunks_with_identical_results(tmp_path):
    frame, _ = make_frame(n=23)
    path = write(frame, tmp_path)
    small, large = FeatureIndexClassifier(), FeatureIndexClassifier()
    a = evaluate_classifier(small, path, chunk_rows=5)
    b = evaluate_classifier(large, path)
    assert small.batch_sizes == [5, 5, 5, 5, 3] and large.batch_sizes == [23]
    assert a.metrics["accuracy"] == b.metrics["accuracy"]
    np.testing.assert_array_equal(a.confusion, b.confusion)


def test_without_multi_intent_column_reports_not_available(tmp_path):
    frame, _ = make_frame()
    frame = frame[["text", "features", "intent"]]
    report = evaluate_classifier(FeatureIndexClassifier(), write(frame, tmp_path), tmp_path / "o")
    assert report.metrics["multi_intent_accuracy"] is None
    assert report.metrics["multi_intent_available"] is False
    assert "no multi_intent column" in report.metrics["multi_intent_note"]
    assert "not available" in report.summary()
    saved = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert saved["multi_intent_accuracy"] is None


def test_majority_class_own_scores(tmp_path):
    frame, _ = make_frame(n=30)
    frame["intent"] = [INTENTS[0]] * 10 + [INTENTS[i % 15 + 1] for i in range(20)]
    frame["features"] = [[0.0, 1.0, 2.0, 3.0]] * 30  # always predicts INTENTS[0]
    own = evaluate_classifier(FeatureIndexClassifier(), write(frame, tmp_path)).metrics[
        "majority_class"]
    assert own["intent"] == INTENTS[0]
    assert own["precision"] == pytest.approx(1 / 3) and own["recall"] == 1.0
    assert own["f1"] == pytest.approx(0.5)


def test_majority_class_ties_follow_table5_order(tmp_path):
    frame, _ = make_frame(n=8)
    frame["intent"] = [INTENTS[15]] * 4 + [INTENTS[0]] * 4  # a tie, the later intent first
    frame["features"] = [[0.0, 1.0, 2.0, 3.0]] * 8
    own = evaluate_classifier(FeatureIndexClassifier(), write(frame, tmp_path)).metrics[
        "majority_class"]
    assert own["intent"] == INTENTS[0] and own["share"] == 0.5 and own["recall"] == 1.0


@pytest.mark.parametrize("change, message", [
    (lambda f: f.drop(columns=["features"]), "missing column(s) features"),
    (lambda f: f.assign(features=[[1.0, 2.0, 3.0]] * len(f)), "column 'features', row 0"),
    (lambda f: f.assign(features=[[1.0, 2.0, float("nan"), 3.0]] * len(f)),
     "column 'features', row 0 (id 'row-0'): target_receptacle_m must be a finite number"),
    (lambda f: f.assign(features=[[1.0, 2.0, 3.0, 270.0]] * len(f)),
     "column 'features', row 0 (id 'row-0'): bearing_deg must be in [0, 180]"),
    (lambda f: f.assign(intent=["Dance"] * len(f)), "column 'intent', row 0 (id 'row-0')"),
    (lambda f: f.assign(intent=[["GoToLocation"]] * len(f)), "column 'intent', row 0"),
    (lambda f: f.assign(text=[None] * len(f)), "column 'text', row 0"),
    (lambda f: f.assign(multi_intent=[None] * len(f)), "column 'multi_intent', row 0"),
    (lambda f: f.iloc[:0], "holds no rows"),
])
def test_bad_files_name_file_column_and_row(tmp_path, change, message):
    frame, _ = make_frame(n=5)
    path = write(change(frame), tmp_path)
    with pytest.raises(DataError) as caught:
        load_evaluation_data(path)
    assert str(path) in str(caught.value)
    assert message in str(caught.value)


def test_missing_and_damaged_files(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        load_evaluation_data(tmp_path / "absent.parquet")
    damaged = tmp_path / "damaged.parquet"
    damaged.write_text("not parquet at all")
    with pytest.raises(DataError, match="not a readable Parquet file"):
        load_evaluation_data(damaged)


def test_bad_row_is_named_beyond_the_first(tmp_path):
    frame, _ = make_frame(n=6)
    frame.loc[4, "intent"] = "PickUpObject+Dance"
    with pytest.raises(DataError, match=r"row 4 \(id 'row-4'\)"):
        load_evaluation_data(write(frame, tmp_path))


def test_evaluate_rejects_missing_model_dir(tmp_path):
    pytest.importorskip("mmintent.models.classifier")
    from mmintent.core.errors import ModelError
    from mmintent.evaluation.evaluate import evaluate

    frame, _ = make_frame(n=5)
    with pytest.raises(ModelError):
        evaluate(tmp_path / "no-model", write(frame, tmp_path))


ALFRED_FIXTURE = Path(__file__).parent / "fixtures" / "alfred"


@pytest.fixture(scope="module")
def fixture_dataset(tmp_path_factory):
    pytest.importorskip("mmintent.data.dataset")
    from mmintent.cli import main

    out = tmp_path_factory.mktemp("fixture_data")
    assert main(["prepare", "--alfred", str(ALFRED_FIXTURE), "--out", str(out), "--quiet"]) == 0
    return out


def test_cli_train_then_evaluate_end_to_end(fixture_dataset, tmp_path, capsys):
    import subprocess
    import sys

    from mmintent.cli import main

    model_dir, out = tmp_path / "model", tmp_path / "eval"
    assert main(["train", "--model", "diet-m", "--data", str(fixture_dataset), "--out",
                 str(model_dir), "--epochs", "2", "--quiet"]) == 0
    test_file = fixture_dataset / "test.parquet"
    done = subprocess.run(
        [sys.executable, "-m", "mmintent", "evaluate", "--model", str(model_dir), "--data",
         str(test_file), "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "diet-m" in done.stdout and "multi-intent rows" in done.stdout
    saved = json.loads((out / "metrics.json").read_text())
    frame = pd.read_parquet(test_file)
    assert saved["n_rows"] == len(frame) and saved["model"] == "diet-m"
    assert 0.0 <= saved["accuracy"] <= 1.0
    assert saved["multi_intent_n_rows"] == int(frame["multi_intent"].sum())
    for name in ("per_intent.csv", "confusion_matrix.csv", "confusion_matrix.png", "errors.csv"):
        assert (out / name).is_file()
    errors = pd.read_csv(out / "errors.csv")
    assert len(errors) == saved["n_errors"]
    assert saved["accuracy"] == pytest.approx(1 - len(errors) / len(frame))

    # the same model on a file with only the three required columns
    bare = tmp_path / "bare.parquet"
    frame[["text", "features", "intent"]].to_parquet(bare)
    assert main(["evaluate", "--model", str(model_dir), "--data", str(bare)]) == 0
    assert "not available" in capsys.readouterr().out

    # bad input: exit code 2 and a message naming the file, no traceback
    broken = tmp_path / "broken.parquet"
    frame.assign(intent="Dance").to_parquet(broken)
    assert main(["evaluate", "--model", str(model_dir), "--data", str(broken)]) == 2
    err = capsys.readouterr().err
    assert str(broken) in err and "column 'intent'" in err and "Traceback" not in err
    assert main(["evaluate", "--model", str(tmp_path / "absent"), "--data", str(test_file)]) == 2
    assert "Traceback" not in capsys.readouterr().err
