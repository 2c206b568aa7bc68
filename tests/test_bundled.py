"""The model bundled with the package: current settings, small, described, used by default;
and the script that rebuilds it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import asdict, replace
from pathlib import Path

import httpx
import pytest

from mmintent.bundled import BUNDLE_FILE, BUNDLED_DIR, SPEECH_LM_DIR
from mmintent.bundled.info import folder_preset, model_info, stale_settings
from mmintent.cli import main
from mmintent.models.classifier import IntentClassifier
from mmintent.models.folder import FORMAT_VERSION
from mmintent.models.registry import MODELS
from mmintent.scope.detector import DETECTOR_FILE, DetectorConfig, member_weights

REPOSITORY = Path(__file__).resolve().parent.parent
SCENE = REPOSITORY / "docs" / "examples" / "scene.json"
SCRIPT = REPOSITORY / "scripts" / "build_bundled_model.py"
ALFRED_FIXTURE = Path(__file__).parent / "fixtures" / "alfred" / "json_2.1.0"
REBUILD = "rebuild it: python scripts/build_bundled_model.py --alfred ALFRED/json_2.1.0"


def _config() -> dict:
    return json.loads((BUNDLED_DIR / "config.json").read_text())


def test_the_bundled_model_has_the_code_default_settings():
    assert stale_settings(_config()) == [], REBUILD


def test_a_folder_of_another_preset_is_stale_against_the_defaults():
    config = _config()
    paper = json.loads(json.dumps(config))
    paper["training"]["preset"] = "paper"
    paper["training"]["augment_text_share"] = 0.0
    paper["features"]["punctuation"] = False
    assert stale_settings(paper) == ["features.punctuation: False -> True",
                                     "training.augment_text_share: 0.0 -> 0.5"]
    assert folder_preset(paper) == "paper"


def test_a_changed_default_makes_the_bundled_model_stale(monkeypatch):
    config = _config()
    spec = MODELS["diet-m"]
    monkeypatch.setitem(MODELS, "diet-m", replace(
        spec, defaults={**spec.defaults, "transformer_size": 256},
        training={**spec.training, "epochs": 20}, features={**spec.features, "char_ngram_max": 5}))
    assert stale_settings(config) == ["features.char_ngram_max: 4 -> 5",
                                      "model_config.transformer_size: 128 -> 256",
                                      "training.epochs: 16 -> 20"]
    assert stale_settings(config, seed=1)[-1] == "training.seed: 0 -> 1"


def test_the_bundled_folder_is_small_compact_and_described():
    files = {path.name: path.stat().st_size for path in BUNDLED_DIR.iterdir()}
    # the out-of-scope detector fitted with the code's defaults (its members included):
    # ``scripts/build_bundled_model.py`` is run again whenever they change
    detector = json.loads((BUNDLED_DIR / DETECTOR_FILE).read_text())["config"]
    assert detector == asdict(DetectorConfig())
    assert set(files) == {"config.json", "vocabulary.json", "scene_stats.json",
                          "model.safetensors", "calibration.json", "out_of_scope.json",
                          BUNDLE_FILE} | {member_weights(m) for m in range(detector["members"])}
    # DIET-M's own files within the issue's 5 MB; with the out-of-scope detector (its members'
    # n-gram tables, each of ``hidden`` columns in float16, one file a member; its bigrams
    # bounded by ``DetectorConfig``) the folder stays within the wheel's 10 MB, and no file
    # above the repository's 4 MB a file
    model_files = ("config.json", "vocabulary.json", "scene_stats.json", "model.safetensors")
    assert sum(files[name] for name in model_files) <= 5_000_000
    assert sum(files.values()) <= 10_000_000
    assert max(files.values()) <= 4_000_000, files
    config = _config()
    assert config["model"] == "diet-m" and config["format_version"] == FORMAT_VERSION
    assert config["training"]["seed"] == 0 and config["model_config"]["mask_seed"] == 0
    bundle = json.loads((BUNDLED_DIR / BUNDLE_FILE).read_text())
    assert bundle["model"] == "diet-m" and bundle["seed"] == 0
    assert bundle["data"]["prepare"] == {"seed": 0, "augment_pct": 100.0}
    assert bundle["test"]["n_rows"] == bundle["data"]["splits"]["test"]["instances"]
    assert 0.9 < bundle["test"]["accuracy"] <= 1.0
    assert bundle["training"]["best_valid_accuracy"] == config["training"]["best_valid_accuracy"]
    assert bundle["code"].startswith("0.") and "git" in bundle["code"]
    assert "uncommitted" not in bundle["code"]
    assert str(REPOSITORY) not in json.dumps(bundle)  # no path of the machine that built it


def test_the_bundled_speech_lm_is_built_from_the_bundled_models_train_split():
    from mmintent.speech.lm import LanguageModel

    lm = LanguageModel.load(SPEECH_LM_DIR)
    assert {p.name for p in SPEECH_LM_DIR.iterdir()} == {"domain.lm", "domain.dict", "lm.json"}
    assert sum(p.stat().st_size for p in SPEECH_LM_DIR.iterdir()) <= 1_000_000
    bundle = json.loads((BUNDLED_DIR / BUNDLE_FILE).read_text())
    assert lm.meta["source"]["file"] == "train.parquet"
    assert lm.meta["source"]["sha256"] == bundle["data"]["sha256"]["train.parquet"], REBUILD
    assert lm.meta["vocabulary_size"] > 500 and "countertop" in lm.dict_path.read_text()


def test_listen_and_serve_fall_back_to_the_bundled_speech_lm(tmp_path):
    from mmintent.speech.listen import default_language_model

    assert default_language_model(BUNDLED_DIR, None) == SPEECH_LM_DIR
    assert default_language_model(tmp_path, None) == SPEECH_LM_DIR  # a folder without its own
    (tmp_path / "speech-lm").mkdir()
    assert default_language_model(tmp_path, None) == tmp_path / "speech-lm"
    assert default_language_model(tmp_path, "general") == "general"
    from mmintent.serving.speech_api import load_recognizer

    recognizer, note = load_recognizer(BUNDLED_DIR, None)  # serve without --model or --lm
    assert note == "" and recognizer.language_model.lm_path.parent == SPEECH_LM_DIR
    assert load_recognizer(BUNDLED_DIR, "none")[0] is None


def test_load_without_a_folder_gives_the_bundled_model():
    classifier = IntentClassifier.load()
    assert classifier.name == "diet-m"
    prediction = classifier.predict("pick up the book", [0.316, 2.5, 2.766, 108.435])
    assert prediction.intent == "RotateAgent+PickUpObject"


def test_predict_info_and_version_without_model(capsys):
    assert main(["predict", "pick up the book", "--scene", str(SCENE)]) == 0
    out = capsys.readouterr().out
    assert "intent:     RotateAgent+PickUpObject" in out
    assert "RotateAgent(toward=Book, degrees=108)" in out and "diet-m (bundled" in out
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    bundle = json.loads((BUNDLED_DIR / BUNDLE_FILE).read_text())
    assert "diet-m (bundled with the package" in out and "seed:           0" in out
    assert f"test accuracy:  {bundle['test']['accuracy']:.4f}" in out
    assert "the code's default settings for diet-m" in out and bundle["code"] in out
    assert "ALFRED json_2.1.0" in out
    valid = json.loads((BUNDLED_DIR / "calibration.json").read_text())["valid"]["accuracy"]
    assert f"{valid:.4f} as it answers, choosing among the intents the scene allows" in out
    assert main(["info", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(model_info()))
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("mmintent 0.") and "bundled model: diet-m, seed 0" in out


def test_info_of_another_folder_and_of_a_bad_one(tmp_path, capsys):
    assert main(["info", "--model", str(REPOSITORY / "tests/fixtures/models/v1-diet-m")]) == 0
    out = capsys.readouterr().out
    assert "model folder" in out and "format 1 (dense weights)" in out
    assert "differ from the code's default settings" in out and "not recorded" in out
    assert main(["info", "--model", str(tmp_path)]) == 2
    assert "config.json: missing" in capsys.readouterr().err


def test_serve_without_model_serves_the_bundled_model():
    from test_server import HOST, free_port, wait_healthy

    port = free_port()
    process = subprocess.Popen([sys.executable, "-m", "mmintent", "serve", "--port", str(port)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    base = f"http://{HOST}:{port}"
    try:
        wait_healthy(base, process)
        scene = json.loads(SCENE.read_text())
        answer = httpx.post(f"{base}/parse", json={"text": "pick up the book", "scene": scene},
                            timeout=30).json()
        assert answer["intent"]["name"] == "RotateAgent+PickUpObject"
        version = httpx.get(f"{base}/version", timeout=30).json()
        assert version["model"]["name"] == "diet-m" and version["model"]["directory"] == "diet-m"
        assert version["model"]["answer_path"] == "onnxruntime"
    finally:
        process.terminate()
        log = process.communicate(timeout=30)[0]
    assert "serving the diet-m model" in log and "Traceback" not in log


def _build(tmp_path: Path, name: str, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(SCRIPT), "--alfred", str(ALFRED_FIXTURE), "--work",
         str(tmp_path / name), "--out", str(tmp_path / name / "bundled"), "--quiet", *extra],
        capture_output=True, text=True, timeout=600)


def test_the_build_script_prepares_trains_evaluates_and_writes_a_compact_folder(tmp_path):
    done = _build(tmp_path, "a", "--epochs", "1")
    assert done.returncode == 0, done.stderr
    out = tmp_path / "a" / "bundled"
    bundle = json.loads((out / BUNDLE_FILE).read_text())
    metrics = json.loads((tmp_path / "a" / "eval" / "metrics.json").read_text())
    assert bundle["test"]["accuracy"] == metrics["accuracy"]
    assert bundle["data"]["annotations"] > 0 and bundle["seed"] == 0
    assert json.loads((out / "config.json").read_text())["format_version"] == FORMAT_VERSION
    classifier = IntentClassifier.load(out)
    assert classifier.name == "diet-m" and classifier.detector is not None  # calibrated
    assert "wrote" in done.stdout
    from mmintent.speech.lm import LanguageModel

    lm = LanguageModel.load(tmp_path / "a" / "speech-lm")  # beside the model folder
    assert lm.meta["source"]["sha256"] == bundle["data"]["sha256"]["train.parquet"]
    # a folder trained with other settings is not taken for the default model
    again = _build(tmp_path, "b", "--trained", str(tmp_path / "a" / "model"))
    assert again.returncode == 2
    assert "not trained with the default settings" in again.stderr
    assert "training.epochs: 1 -> 16" in again.stderr


@pytest.mark.slow
def test_the_build_script_gives_the_same_bytes_twice(tmp_path):
    for name in ("a", "b"):
        assert _build(tmp_path, name, "--epochs", "2").returncode == 0
    first, second = tmp_path / "a" / "bundled", tmp_path / "b" / "bundled"
    assert sorted(p.name for p in first.iterdir()) == sorted(p.name for p in second.iterdir())
    for path in first.iterdir():
        assert path.read_bytes() == (second / path.name).read_bytes(), path.name


def test_the_build_script_writes_the_speech_lm_alone(tmp_path):
    done = _build(tmp_path, "a", "--speech-lm-only")
    assert done.returncode == 0, done.stderr
    assert not (tmp_path / "a" / "model").exists()  # nothing trained
    lm = tmp_path / "a" / "speech-lm"
    assert "speech-lm" in done.stdout and (lm / "domain.lm").is_file()
    again = _build(tmp_path, "b", "--speech-lm-only")
    assert again.returncode == 0, again.stderr
    for name in ("domain.lm", "domain.dict", "lm.json"):
        assert (lm / name).read_bytes() == (tmp_path / "b" / "speech-lm" / name).read_bytes()


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("MMINTENT_ALFRED"), reason="needs $MMINTENT_ALFRED")
def test_the_bundled_speech_lm_is_what_the_script_builds(tmp_path):
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--alfred", os.environ["MMINTENT_ALFRED"], "--work",
         str(tmp_path / "work"), "--out", str(tmp_path / "diet-m"), "--quiet",
         "--speech-lm-only"], capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr
    for path in SPEECH_LM_DIR.iterdir():
        assert path.read_bytes() == (tmp_path / "speech-lm" / path.name).read_bytes(), REBUILD


def test_a_recalibrated_bundle_records_the_code_that_trained_its_weights(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("build_bundled_model", SCRIPT)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script._trained_code(tmp_path) is None  # a folder of mmintent train: no record
    record = tmp_path / BUNDLE_FILE
    record.write_text(json.dumps({"code": "0.1.0 (git aaaaaaa)", "training": {"best_epoch": 3}}))
    assert script._trained_code(tmp_path) == "0.1.0 (git aaaaaaa)"  # trained by its own code
    record.write_text(json.dumps({"code": "0.1.0 (git ccccccc)",
                                  "training": {"code": "0.1.0 (git bbbbbbb)"}}))
    assert script._trained_code(tmp_path) == "0.1.0 (git bbbbbbb)"  # recalibrated before
    record.write_text("{not json")
    with pytest.raises(Exception, match="not a readable bundle record"):
        script._trained_code(tmp_path)
    bundle = json.loads((BUNDLED_DIR / BUNDLE_FILE).read_text())
    assert bundle["training"].get("code", bundle["code"]).startswith("0.")
    assert bundle["environment"]["packages"]["torch"].startswith("2.")
