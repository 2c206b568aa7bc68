"""``mmintent calibrate`` on a real trained model: the files it writes, the decisions they
give, old folders without them, and bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from service_model import FACING, calibrated_model_dir, service_data_dir, service_model_dir

from mmintent.evaluation.calibrate import CalibrationTargets, calibrate
from mmintent.models.classifier import IntentClassifier
from mmintent.cli import main
from mmintent.scope.decisions import CALIBRATION_FILE, Calibration
from mmintent.core.errors import DataError, MmintentError, ModelError
from mmintent.core.intents import INTENTS
from mmintent.serving.scene import parse_scene
from mmintent.scope.detector import DETECTOR_FILE, DETECTOR_WEIGHTS

FEATURES = parse_scene(FACING).features()


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    return calibrated_model_dir(tmp_path_factory)


def test_files_and_contents(calibrated):
    for name in (CALIBRATION_FILE, DETECTOR_FILE, DETECTOR_WEIGHTS, "calibration.png"):
        assert (calibrated / name).is_file(), name
    content = json.loads((calibrated / CALIBRATION_FILE).read_text())
    assert content["temperature"] > 0
    assert 0 <= content["thresholds"]["ask"] <= 1 and 0 <= content["thresholds"]["refuse"] <= 1
    valid = content["valid"]
    # the targets hold on the split they were chosen on
    assert valid["in_scope_lost_act"] <= 0.005 + 1e-9
    assert valid["ece_after"] <= valid["ece_before"] + 1e-9
    assert valid["auroc"] is not None and valid["out_of_scope_rows"] > 0


def test_decisions_of_the_calibrated_model(calibrated):
    model = IntentClassifier.load(calibrated)
    assert model.detector is not None and model.calibration.temperature > 0
    assert model.predict("stop!", FEATURES).decision == "stop"
    refused = model.predict("slice the apple with the knife.", FEATURES)
    assert refused.decision == "refuse" and refused.intent == "out_of_scope"
    assert refused.out_of_scope_score >= model.calibration.thresholds.refuse
    assert refused.ranking[0][0] in INTENTS  # the ranking is kept
    acted = model.predict("pick up the book.", FEATURES)
    assert acted.decision == "act" and acted.intent in INTENTS
    # per call: refusing nothing, asking always
    assert model.predict("slice the apple with the knife.", FEATURES,
                         refuse_threshold=1.0).decision != "refuse"
    asked = model.predict("pick up the book.", FEATURES, ask_threshold=1.0)
    assert asked.decision == "ask" and asked.intent == "nlu_fallback"
    assert "below the ask threshold" in asked.reason and asked.ranking == acted.ranking


def test_batch_matches_single(calibrated):
    model = IntentClassifier.load(calibrated)
    texts = ["pick up the book.", "slice the apple with the knife.", "wait", "hello there"]
    batch = model.predict_batch(texts, np.array([FEATURES] * len(texts)))
    for text, prediction in zip(texts, batch):
        single = model.predict(text, FEATURES)
        assert (single.decision, single.intent) == (prediction.decision, prediction.intent)
        assert single.out_of_scope_score == pytest.approx(prediction.out_of_scope_score,
                                                          abs=1e-6)


def test_save_and_load_keep_the_calibration(calibrated, tmp_path):
    model = IntentClassifier.load(calibrated)
    model.save(tmp_path)
    again = IntentClassifier.load(tmp_path)
    assert again.calibration.temperature == model.calibration.temperature
    assert again.calibration.thresholds == model.calibration.thresholds
    text = "slice the apple with the knife."
    assert again.predict(text, FEATURES) == model.predict(text, FEATURES)


def test_old_folders_load_neutral(tmp_path_factory):
    model = IntentClassifier.load(service_model_dir(tmp_path_factory))
    assert model.calibration == Calibration() and model.detector is None
    prediction = model.predict("slice the apple with the knife.", FEATURES)
    assert prediction.decision == "act" and prediction.out_of_scope_score is None
    assert model.predict("hold on", FEATURES).decision == "stop"  # stop needs no calibration


def test_damaged_calibration_is_refused(calibrated, tmp_path):
    folder = tmp_path / "model"
    shutil.copytree(calibrated, folder)
    path = folder / CALIBRATION_FILE
    content = json.loads(path.read_text())
    content["thresholds"]["refuse"] = 1.5
    path.write_text(json.dumps(content))
    with pytest.raises(ModelError, match=r"calibration.json: refuse threshold"):
        IntentClassifier.load(folder)
    content["thresholds"]["refuse"], content["temperature"] = 0.5, -1
    path.write_text(json.dumps(content))
    with pytest.raises(ModelError, match="temperature must be a positive number"):
        IntentClassifier.load(folder)
    path.write_text(json.dumps({**content, "temperature": 1.0,
                                "top_map": {"confidence": [0.9, 0.5], "accuracy": [0.5, 0.6]}}))
    with pytest.raises(ModelError, match="'top_map' knots must be"):
        IntentClassifier.load(folder)
    path.write_text(json.dumps({**content, "temperature": 1.0}))
    (folder / DETECTOR_WEIGHTS).unlink()
    with pytest.raises(ModelError, match="out_of_scope.safetensors: missing"):
        IntentClassifier.load(folder)


def test_bad_input(calibrated, tmp_path_factory, tmp_path):
    with pytest.raises(MmintentError, match="refuse_budget"):
        CalibrationTargets(refuse_budget=1.5)
    shutil.copy(service_data_dir(tmp_path_factory) / "valid.parquet", tmp_path / "valid.parquet")
    with pytest.raises(DataError, match="out_of_scope_train.parquet: no such file"):
        calibrate(calibrated, tmp_path, progress=False)
    with pytest.raises(DataError, match="ask threshold"):
        IntentClassifier.load(calibrated).predict("pick up the book.", FEATURES,
                                                  ask_threshold=2.0)


def test_cli(calibrated, tmp_path_factory, tmp_path, capsys):
    data = service_data_dir(tmp_path_factory)
    folder = tmp_path / "model"
    shutil.copytree(calibrated, folder)
    assert main(["calibrate", "--model", str(folder), "--data", str(data), "--quiet",
                 "--no-detector"]) == 0
    out = capsys.readouterr().out
    assert "ECE (15 bins)" in out
    assert main(["calibrate", "--model", str(folder), "--data", str(tmp_path / "none"),
                 "--quiet"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["calibrate", "--model", str(folder), "--data", str(data), "--quiet",
                 "--environments", "150"]) == 2
    assert "environments must be a share in [0, 1), got 1.5" in capsys.readouterr().err
    # the thresholds on valid as it is, without resampling its environments
    assert main(["calibrate", "--model", str(folder), "--data", str(data), "--quiet",
                 "--no-detector", "--environments", "0"]) == 0
    assert json.loads((folder / CALIBRATION_FILE).read_text())["targets"]["environments"] == 0
    capsys.readouterr()
    assert main(["predict", "--model", str(calibrated), "slice the apple with the knife.",
                 "--features", ",".join(map(str, FEATURES))]) == 0
    assert "decision:   refuse" in capsys.readouterr().out
    assert main(["predict", "--model", str(calibrated), "pick up the book.", "--features",
                 ",".join(map(str, FEATURES)), "--ask-threshold", "1.5"]) == 2
    assert "ask threshold: expected a number in [0, 1]" in capsys.readouterr().err


def test_evaluate_reports_when_not_to_act(calibrated, tmp_path_factory, tmp_path, capsys):
    data = service_data_dir(tmp_path_factory)
    out = tmp_path / "eval"
    assert main(["evaluate", "--model", str(calibrated), "--data", str(data / "test.parquet"),
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "when not to act" in text and "AUROC" in text and "ECE (15 bins)" in text
    metrics = json.loads((out / "metrics.json").read_text())
    scope = metrics["scope"]
    assert scope["out_of_scope_file"].endswith("out_of_scope_test.parquet")  # found beside
    assert set(scope["in_scope_decisions"]) == {"act", "ask", "refuse", "stop"}
    assert sum(scope["in_scope_decisions"].values()) == metrics["n_rows"]
    assert 0.5 <= scope["auroc"] <= 1.0 and 0.0 <= scope["fpr_at_95_tpr"] <= 1.0
    assert set(scope["out_of_scope_by_source"]) == {"alfred_step", "alfred_task", "written"}
    assert scope["accuracy"] == pytest.approx(metrics["accuracy"])
    assert (out / "reliability.png").stat().st_size > 1000
    # the 16-way figures do not depend on the decisions
    plain = IntentClassifier.load(service_model_dir(tmp_path_factory))
    from mmintent.evaluation.evaluate import evaluate_classifier

    assert evaluate_classifier(plain, data / "test.parquet").metrics["accuracy"] == \
        metrics["accuracy"]



def test_the_reproduction_report_takes_the_evaluation(calibrated, tmp_path_factory, tmp_path):
    """``mmintent evaluate --out OUT/when-not-to-act`` of a calibrated model: the report's
    section with the ECE, the reliability diagram and the out-of-scope figures."""
    from mmintent.reproduction.report import _when_not_to_act

    data = service_data_dir(tmp_path_factory)
    folder = tmp_path / "when-not-to-act"
    assert _when_not_to_act(folder) == []  # nothing there, no section
    assert main(["evaluate", "--model", str(calibrated), "--data", str(data / "test.parquet"),
                 "--out", str(folder)]) == 0
    scope = json.loads((folder / "metrics.json").read_text())["scope"]
    text = "\n".join(_when_not_to_act(folder))
    assert "## When not to act" in text
    assert (f"| ECE (15 bins) before / after | {scope['ece_before']:.4f} / "
            f"{scope['ece_after']:.4f} |") in text
    assert f"| out-of-scope AUROC / FPR at 95 % TPR | {scope['auroc']:.4f} /" in text
    assert "![Reliability before and after calibration](when-not-to-act/reliability.png)" in text
    # a metrics file of another shape is named, not a crash
    (folder / "metrics.json").write_text(json.dumps({"scope": {"temperature": 1.0}}))
    assert "is not what `mmintent evaluate` writes" in "\n".join(_when_not_to_act(folder))


def test_a_crash_while_saving_leaves_the_folder_as_it_was(calibrated, tmp_path_factory,
                                                         tmp_path, monkeypatch):
    """The calibrated folder is built beside the model folder and renamed into place: a
    failure while writing it leaves the old calibration whole; without a detector, an
    earlier detector is not kept beside the new calibration."""
    from mmintent.scope import detector as detector_module

    data = service_data_dir(tmp_path_factory)
    folder = tmp_path / "model"
    shutil.copytree(calibrated, folder)
    before = {path.name: path.read_bytes() for path in folder.iterdir()}

    def disk_full(self, target):
        (target / DETECTOR_FILE).write_text("{", encoding="utf-8")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(detector_module.OutOfScopeDetector, "save", disk_full)
    with pytest.raises(MmintentError, match="No space left on device"):
        calibrate(folder, data, progress=False)
    assert {path.name: path.read_bytes() for path in folder.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["model"]  # no partial folder left
    monkeypatch.undo()
    assert main(["calibrate", "--model", str(folder), "--data", str(data), "--quiet",
                 "--no-detector"]) == 0
    assert not (folder / DETECTOR_FILE).exists() and not (folder / DETECTOR_WEIGHTS).exists()
    assert IntentClassifier.load(folder).detector is None
