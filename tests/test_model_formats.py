"""Model folders across format versions: every past format loads, is migrated and predicts
exactly as when it was saved; a newer format is refused with a clear message."""

import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from mmintent.core.errors import ModelError
from mmintent.models.classifier import IntentClassifier
from mmintent.models.folder import FORMAT_VERSION, MIGRATIONS, V1_SCENE_FEATURES, migrate_config

FIXTURES = Path(__file__).parent / "fixtures" / "models"
FOLDERS = sorted(p for p in FIXTURES.iterdir() if p.is_dir())

_SPEC = importlib.util.spec_from_file_location("make_fixtures", FIXTURES / "make_fixtures.py")
_MAKER = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(_MAKER)
TEXTS, FEATURES = _MAKER.TEXTS, _MAKER.FEATURES


def test_there_is_a_fixture_of_every_past_format():
    versions = {int(p.name.split("-")[0].removeprefix("v")) for p in FOLDERS}
    assert set(range(1, FORMAT_VERSION)) <= versions
    assert set(MIGRATIONS) == set(range(2, FORMAT_VERSION + 1))


@pytest.mark.parametrize("folder", FOLDERS, ids=[p.name for p in FOLDERS])
def test_past_formats_load_and_predict_the_same(folder):
    expected = json.loads((folder / "expected_predictions.json").read_text())
    model = IntentClassifier.load(folder)
    assert model.config["format_version"] == FORMAT_VERSION
    for prediction, saved in zip(model.predict_batch(TEXTS, FEATURES), expected, strict=True):
        assert prediction.intent == saved["intent"]
        assert prediction.confidence == pytest.approx(saved["confidence"], abs=1e-6)
        assert [name for name, _ in prediction.ranking] == [name for name, _ in saved["ranking"]]
        np.testing.assert_allclose([c for _, c in prediction.ranking],
                                   [c for _, c in saved["ranking"]], atol=1e-6)


def test_a_migrated_folder_saves_as_the_current_format(tmp_path):
    model = IntentClassifier.load(FIXTURES / "v1-mlp-m")
    model.save(tmp_path / "again")
    config = json.loads((tmp_path / "again" / "config.json").read_text())
    assert config["format_version"] == FORMAT_VERSION
    assert config["scene_features"] == list(V1_SCENE_FEATURES)
    again = IntentClassifier.load(tmp_path / "again")
    assert again.predict_batch(TEXTS, FEATURES) == model.predict_batch(TEXTS, FEATURES)


def test_version_1_gets_its_documented_scene_features():
    config = json.loads((FIXTURES / "v1-diet-m" / "config.json").read_text())
    assert config["format_version"] == 1 and "scene_features" not in config
    migrated = migrate_config(config, "config.json")
    assert migrated["scene_features"] == list(V1_SCENE_FEATURES)
    assert {k: v for k, v in migrated.items() if k not in ("scene_features", "format_version")} \
        == {k: v for k, v in config.items() if k != "format_version"}


def _copy_with(tmp_path, change):
    folder = tmp_path / "model"
    shutil.copytree(FIXTURES / "v1-mlp-m", folder)
    config = json.loads((folder / "config.json").read_text())
    change(config)
    (folder / "config.json").write_text(json.dumps(config))
    return folder


def test_a_newer_format_is_refused_clearly(tmp_path):
    folder = _copy_with(tmp_path, lambda c: c.update(format_version=FORMAT_VERSION + 1,
                                                     mmintent_version="9.0"))
    with pytest.raises(ModelError, match=rf"written by a newer mmintent \(model folder format "
                                         rf"version {FORMAT_VERSION + 1}, from mmintent 9.0\).*"
                                         r"upgrade mmintent"):
        IntentClassifier.load(folder)


@pytest.mark.parametrize("version", [0, "1", None, True])
def test_a_format_version_that_is_no_version_is_refused(tmp_path, version):
    folder = _copy_with(tmp_path, lambda c: c.update(format_version=version))
    with pytest.raises(ModelError, match="is not a format version"):
        IntentClassifier.load(folder)


def test_a_setting_missing_from_its_own_version_is_damage(tmp_path):
    folder = _copy_with(tmp_path, lambda c: c["features"].pop("min_count"))
    with pytest.raises(ModelError, match=r"missing key\(s\) features.min_count"):
        IntentClassifier.load(folder)


def test_other_scene_features_are_refused(tmp_path):
    def change(config):
        config.update(format_version=2, scene_features=["agent_target_m", "height_m"])
    with pytest.raises(ModelError, match="reads the scene features"):
        IntentClassifier.load(_copy_with(tmp_path, change))
