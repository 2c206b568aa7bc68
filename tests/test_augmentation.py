"""Training-time augmentation and the presets: seeded, labels untouched, the paper's preset
the training of before."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from mmintent.core.errors import ModelError
from mmintent.data.perturbations import SceneRows, recogniser_form
from mmintent.models.classifier import IntentClassifier
from mmintent.models.features import FeatureConfig, TextFeaturizer
from mmintent.training.augmentation import (
    RowContext, augment_rows, object_words, short_variant, spoken_variant, text_variant,
)
from mmintent.training.config import ADDED_TRAIN_SETTINGS, TrainConfig
from mmintent.models.registry import PRESET_NAMES
from mmintent.training.training import resolved_defaults, train

SMALL_DIET = {"model": {"transformer_size": 32, "num_heads": 2, "dense_dimension": 32},
              "features": {"dense": False}}
TEXT = ("Turn right and walk to the stove. Pick up the tea pot on the left side of the stove. "
        "Turn left and walk to the shelf. Put the tea pot on the shelf.")


def test_variants_are_seeded_and_in_recogniser_form():
    rng = np.random.default_rng(0)
    spoken = spoken_variant(TEXT, rng)
    assert spoken == recogniser_form(spoken) and "." not in spoken
    assert text_variant(TEXT, 3, 0.5, 0.1) == text_variant(TEXT, 3, 0.5, 0.1)
    assert len({text_variant(TEXT, s, 1.0, 0.0) for s in range(20)}) > 5


def test_short_forms_follow_the_command_type():
    context = RowContext("G1PG2U", "tea kettle", "shelf")
    for seed in range(20):
        short = short_variant(TEXT, context, np.random.default_rng(seed))
        assert short == recogniser_form(short)
        assert len(short.split()) < len(TEXT.split())
    assert object_words("CoffeeTable") == "coffee table"
    assert short_variant(TEXT, context, np.random.default_rng(1)).count(" the stove") <= 1


@pytest.fixture(scope="module")
def train_frame(tiny_data_dir):
    return pd.read_parquet(tiny_data_dir / "train.parquet")


def test_augmentation_replaces_a_share_of_texts_and_keeps_labels_and_row_count(train_frame):
    config = TrainConfig(augment_text_share=0.5, augment_paraphrase=0.5, augment_short=0.5,
                         augment_word_errors=0.1)
    texts, features = list(train_frame["text"]), np.stack(train_frame["features"])
    contexts = [RowContext(c, object_words(t), object_words(r)) for c, t, r in
                zip(train_frame["command"], train_frame["target_type"],
                    train_frame["receptacle_type"])]
    result = augment_rows(texts, features, None, config, seed=0, contexts=contexts)
    assert len(result.texts) == len(texts)
    unique = len(set(texts))
    assert 0.3 * unique < result.texts_changed < 0.7 * unique
    assert len(set(result.texts)) <= unique  # a text's rows share its variant
    np.testing.assert_array_equal(result.features, features)
    again = augment_rows(texts[::-1], features[::-1], None, config, seed=0,
                         contexts=contexts[::-1])
    assert again.texts[::-1] == result.texts  # by content, not by position


def test_scene_augmentation_perceives_a_share_of_rows_with_noise(train_frame):
    config = TrainConfig(augment_scene_share=0.5, augment_position_m=0.05,
                         augment_heading_deg=3.0)
    scenes = SceneRows.from_frame(train_frame, "train")
    features = np.stack(train_frame["features"])
    result = augment_rows(list(train_frame["text"]), features, scenes, config, seed=0)
    moved = ~np.all(np.isclose(result.features, features), axis=1)
    assert result.rows_jittered == pytest.approx(0.5 * len(features), rel=0.25)
    assert moved.sum() <= result.rows_jittered and moved.sum() > 0.3 * len(features)
    assert result.texts == list(train_frame["text"])


def test_all_zero_leaves_the_rows_alone(train_frame):
    texts, features = list(train_frame["text"]), np.stack(train_frame["features"])
    result = augment_rows(texts, features, None, TrainConfig(), seed=0)
    assert result.texts == texts and result.texts_changed == result.rows_jittered == 0


def test_without_punctuation_typed_and_recogniser_text_are_the_same_tokens():
    featurizer = TextFeaturizer(FeatureConfig(punctuation=False)).fit([TEXT])
    assert featurizer.tokens(TEXT) == featurizer.tokens(recogniser_form(TEXT))
    with_marks = TextFeaturizer(FeatureConfig()).fit([TEXT])
    assert "." in with_marks.tokens(TEXT)


def test_the_paper_preset_is_the_settings_of_before_and_the_defaults_add_augmentation():
    features, _, training = resolved_defaults("diet-m", "paper")
    assert features.punctuation is True
    assert all(getattr(training, k) == v for k, v in ADDED_TRAIN_SETTINGS.items())
    default_features, _, default_training = resolved_defaults("diet-m")
    assert default_features == features and default_training.augment_text_share > 0
    assert replace(default_training, **ADDED_TRAIN_SETTINGS) == training
    bare_features, _, bare_training = resolved_defaults("diet-m", "no-punctuation")
    assert bare_features.punctuation is False and bare_training == default_training
    for model in ("majority", "mlp", "mlp-m", "diet"):
        assert resolved_defaults(model, "paper") == resolved_defaults(model)
        assert resolved_defaults(model, "no-punctuation") == resolved_defaults(model)
    assert PRESET_NAMES == ("paper", "no-punctuation")
    with pytest.raises(ModelError, match="unknown preset 'fast'"):
        resolved_defaults("diet-m", "fast")


def test_robust_training_end_to_end_and_the_preset_recorded(tiny_data_dir, tmp_path):
    robust = train("diet-m", tiny_data_dir, tmp_path / "robust", epochs=1, progress=False,
                   overrides=SMALL_DIET, preset="no-punctuation")
    saved = json.loads((tmp_path / "robust" / "config.json").read_text())
    assert saved["features"]["punctuation"] is False
    assert saved["training"]["preset"] == "no-punctuation"
    assert saved["training"]["augmented_texts"] > 0
    paper = train("diet-m", tiny_data_dir, tmp_path / "paper", epochs=1, progress=False,
                  overrides=SMALL_DIET, preset="paper")
    saved = json.loads((tmp_path / "paper" / "config.json").read_text())
    assert saved["training"]["preset"] == "paper" and "augmented_texts" not in saved["training"]
    model = IntentClassifier.load(robust.model_dir)
    one = model.predict("pick up the pen. walk to the desk.", [0.3, 2.0, 2.0, 10.0])
    two = model.predict("pick up the pen walk to the desk", [0.3, 2.0, 2.0, 10.0])
    assert one.ranking == two.ranking  # without punctuation tokens both read the same
    assert paper.best_epoch == 1


def test_a_model_folder_from_before_the_punctuation_setting_loads(tiny_data_dir, tmp_path):
    train("mlp", tiny_data_dir, tmp_path / "old", epochs=1, progress=False)
    for name in ("config.json", "vocabulary.json"):
        path = tmp_path / "old" / name
        content = json.loads(path.read_text())
        section = content["features"] if name == "config.json" else content["config"]
        del section["punctuation"]
        path.write_text(json.dumps(content))
    assert IntentClassifier.load(tmp_path / "old").featurizer.config.punctuation is True


def test_bad_augmentation_settings_are_refused(tiny_data_dir, tmp_path):
    with pytest.raises(ModelError, match="augment_text_share: must be in"):
        train("mlp", tiny_data_dir, tmp_path / "m", epochs=1, progress=False,
              overrides={"training": {"augment_text_share": 1.5}})
