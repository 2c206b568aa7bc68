"""The model folder: save, load, predictions, and clear errors for damaged folders."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from mmintent.core.errors import DataError, ModelError
from mmintent.core.intents import INTENTS
from mmintent.models.classifier import IntentClassifier, Prediction
from mmintent.training.training import train


@pytest.fixture(scope="module")
def majority_dir(tiny_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("majority")
    train("majority", tiny_data_dir, out, progress=False)
    return out


@pytest.fixture(scope="module")
def diet_m_dir(tiny_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("diet_m")
    train("diet-m", tiny_data_dir, out, epochs=1, progress=False,
          overrides={"model": {"transformer_size": 32, "num_heads": 2}})
    return out


def test_majority_predicts_the_most_frequent_train_intent(majority_dir, tiny_frames):
    classifier = IntentClassifier.load(majority_dir)
    assert classifier.name == "majority" and classifier.uses_scene is False
    prediction = classifier.predict("pick up the apple.", [1.0, 2.0, 1.5, 90.0])
    assert isinstance(prediction, Prediction)
    counts = tiny_frames["train"]["intent"].value_counts()
    assert counts[prediction.intent] == counts.max()
    assert prediction.confidence == pytest.approx(counts.max() / counts.sum())
    assert len(prediction.ranking) == 10
    assert [c for _, c in prediction.ranking] == sorted((c for _, c in prediction.ranking),
                                                        reverse=True)


def test_folder_contents_and_config(diet_m_dir):
    names = sorted(p.name for p in diet_m_dir.iterdir())
    assert names == ["config.json", "model.safetensors", "scene_stats.json", "vocabulary.json"]
    config = json.loads((diet_m_dir / "config.json").read_text())
    assert config["model"] == "diet-m" and config["intents"] == list(INTENTS)
    assert config["model_config"]["transformer_size"] == 32
    assert config["training"]["epochs"] == 1 and config["training"]["seed"] == 0


def test_predict_batch_matches_predict(diet_m_dir, tiny_frames):
    classifier = IntentClassifier.load(diet_m_dir)
    assert classifier.uses_scene
    frame = tiny_frames["test"].head(40)
    features = np.stack(frame["features"].to_numpy())
    batch = classifier.predict_batch(list(frame["text"]), features)
    for row, prediction in zip(range(0, 40, 7), batch[::7]):
        single = classifier.predict(frame["text"].iloc[row], features[row])
        assert single.intent == prediction.intent
        assert single.confidence == pytest.approx(prediction.confidence, abs=1e-5)
    assert all(0.0 <= p.confidence <= 1.0 and p.intent in INTENTS for p in batch)
    assert sum(c for _, c in batch[0].ranking) <= 1.0 + 1e-5


def test_save_and_load_again_gives_identical_predictions(diet_m_dir, tmp_path, tiny_frames):
    classifier = IntentClassifier.load(diet_m_dir)
    classifier.save(tmp_path / "copy")
    again = IntentClassifier.load(tmp_path / "copy")
    frame = tiny_frames["valid"]
    features = np.stack(frame["features"].to_numpy())
    assert [p.ranking for p in classifier.predict_batch(list(frame["text"]), features)] == \
        [p.ranking for p in again.predict_batch(list(frame["text"]), features)]


def test_bad_prediction_input_is_a_data_error(majority_dir):
    classifier = IntentClassifier.load(majority_dir)
    with pytest.raises(DataError, match="scene features"):
        classifier.predict("walk", [1.0, 2.0])
    with pytest.raises(DataError, match="scene features"):
        classifier.predict("walk", [1.0, 2.0, float("nan"), 3.0])
    with pytest.raises(DataError, match="string"):
        classifier.predict_batch([3], np.zeros((1, 4)))


def _damaged(source: Path, tmp_path: Path) -> Path:
    folder = tmp_path / "damaged"
    shutil.copytree(source, folder)
    return folder


def _edit_config(folder: Path, change) -> None:
    config = json.loads((folder / "config.json").read_text())
    change(config)
    (folder / "config.json").write_text(json.dumps(config))


@pytest.mark.parametrize("damage, message", [
    (lambda f: (f / "config.json").unlink(), "config.json: missing"),
    (lambda f: (f / "model.safetensors").unlink(), "model.safetensors: missing"),
    (lambda f: (f / "vocabulary.json").unlink(), "vocabulary.json: missing"),
    (lambda f: (f / "config.json").write_text("{not json"), "config.json: invalid JSON at line 1"),
    (lambda f: (f / "scene_stats.json").write_text("[1, 2]"), "scene_stats.json"),
    (lambda f: (f / "model.safetensors").write_bytes(b"\x00" * 64), "safetensors"),
    (lambda f: _edit_config(f, lambda c: c.update(model="bert")), "unknown model 'bert'"),
    (lambda f: _edit_config(f, lambda c: c.update(format="other")), "not an mmintent model"),
    (lambda f: _edit_config(f, lambda c: c["model_config"].update(colour=1)),
     "unknown key.*model_config.colour"),
    (lambda f: _edit_config(f, lambda c: c["model_config"].pop("num_heads")),
     "missing key.*model_config.num_heads"),
    (lambda f: _edit_config(f, lambda c: c["model_config"].update(transformer_size=64)),
     "shape"),
    (lambda f: _edit_config(f, lambda c: c.update(model="diet")), "needs model_config.scene"),
    (lambda f: _edit_config(f, lambda c: c.update(model="mlp-m")), "missing key"),
])
def test_damaged_folder_gives_a_clear_model_error(diet_m_dir, tmp_path, damage, message):
    folder = _damaged(diet_m_dir, tmp_path)
    damage(folder)
    with pytest.raises(ModelError, match=message):
        IntentClassifier.load(folder)


def test_missing_folder(tmp_path):
    with pytest.raises(ModelError, match="no such model folder"):
        IntentClassifier.load(tmp_path / "nothing")


def test_empty_and_unknown_texts_still_get_a_prediction(diet_m_dir):
    classifier = IntentClassifier.load(diet_m_dir)
    for text in ("", "?!", "xyzzy plugh"):
        prediction = classifier.predict(text, [0.3, 2.0, 1.0, 100.0])
        assert prediction.intent in INTENTS and 0.0 <= prediction.confidence <= 1.0
    assert len(classifier.predict_batch(["", "walk to the table."], np.ones((2, 4)))) == 2
