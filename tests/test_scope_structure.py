"""The detector's structure tokens: two objects, a carried receptacle, a count; and detector
folders written before them still load and score as they did."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mmintent.scope.detector import DETECTOR_FILE, DetectorConfig, OutOfScopeDetector
from mmintent.scope.detector_training import fit_detector
from mmintent.scope.structure import STRUCTURE_TOKENS, structure_tokens


@pytest.mark.parametrize("text, expected", [
    ("put a pencil in a mug and put the mug on the desk", ["objects:2", "carried-receptacle"]),
    ("Place a bowl holding a knife on a kitchen counter.", ["objects:2", "carried-receptacle"]),
    ("set the phone on a plate on the tv stand", ["objects:2", "carried-receptacle"]),
    ("put two keys on the table", ["count-object"]),
    ("Move both candles to the shelf.", ["count-object"]),
    ("put the salt, pepper on the rack", ["objects:2", "objects-and"]),
    ("Put the apple, the egg and the bread on the counter.", ["objects:3+", "objects-and"]),
    # in scope: one object moved, a receptacle that stays where it is
    ("Put a cup in the sink.", []),
    ("pick up the mug and put the mug on the desk", []),  # one object, named twice
    ("Take the knife out of the drawer and set it on the table.", []),
    ("turn left and walk to the fridge", []),
])
def test_structure_tokens(text, expected):
    assert structure_tokens(text) == expected


def test_tokens_are_listed_once_in_order():
    tokens = structure_tokens("put both apples and two mugs in a bowl, and the egg")
    assert tokens == [t for t in STRUCTURE_TOKENS if t in tokens] and len(set(tokens)) == len(tokens)


def _fit(structure: bool):
    in_scope = ["put the book on the desk", "pick up the pen", "put the cd on the shelf",
                "place the pencil on the desk", "put the mug in the sink", "take the watch",
                "put the spoon in the drawer", "put the laptop on the bed"] * 3
    out = ["put the pen in a mug and the mug on the desk", "put two books on the desk",
           "put a spoon in a bowl on the shelf", "move both watches to the bed",
           "place the cd in a box on the shelf", "put two pencils on the desk"] * 3
    texts = in_scope + out
    labels = np.r_[np.zeros(len(in_scope)), np.ones(len(out))]
    weights = np.ones(len(texts))
    groups = np.r_[np.full(len(in_scope), -1), np.zeros(len(out))]
    config = DetectorConfig(hidden=8, epochs=3, min_count=1, structure=structure)
    detector, _ = fit_detector(texts, labels, weights, None, texts, labels, groups, None, config)
    return detector, texts


def test_a_detector_with_structure_tokens_saves_and_loads(tmp_path):
    detector, texts = _fit(structure=True)
    assert detector.num_features == detector.params["table"].shape[0]
    assert detector.featurizer.num_features + len(detector.bigrams_) + len(STRUCTURE_TOKENS) \
        == detector.num_features
    detector.save(tmp_path)
    again = OutOfScopeDetector.load(tmp_path)
    assert again.config.structure
    np.testing.assert_array_equal(again.score(texts), detector.score(texts))


def test_a_folder_from_before_the_structure_tokens_loads_without_them(tmp_path):
    """Detector files written before the setting existed have no "structure" in their config:
    they load with it off, with the table they hold, and score as they did."""
    detector, texts = _fit(structure=False)
    detector.save(tmp_path)
    path = tmp_path / DETECTOR_FILE
    content = json.loads(path.read_text())
    del content["config"]["structure"]
    path.write_text(json.dumps(content))
    again = OutOfScopeDetector.load(tmp_path)
    assert not again.config.structure
    np.testing.assert_array_equal(again.score(texts), detector.score(texts))


def test_object_substitution_renames_pickupable_objects_only():
    from mmintent.data.object_names import default_names
    from mmintent.scope.structure import MOVABLE_RECEPTACLES, PICKUPABLE
    from mmintent.scope.substitution import substitute_objects

    names = default_names()
    text = "Put the pencil in the bowl and put the bowl on the desk."
    copy = substitute_objects(text, seed=0)
    assert copy == substitute_objects(text, seed=0)  # seeded by the text
    assert substitute_objects("turn left and walk to the fridge") is None
    mentions = names.find(copy)
    kinds = [m.types for m in mentions]
    assert len(mentions) == 4 and kinds[1] == kinds[2]  # one bowl, renamed the same twice
    assert any(t in MOVABLE_RECEPTACLES for t in kinds[1])  # a receptacle stays a receptacle
    assert any(t in PICKUPABLE and t not in MOVABLE_RECEPTACLES for t in kinds[0])
    assert copy.endswith(" on the desk.")  # fixed places stay
    copies = {substitute_objects(text, seed=s) for s in range(20)}
    assert len(copies) > 10  # the draw varies with the seed
    plural = substitute_objects("put two keys on the table", seed=3)
    assert plural.startswith("put two ") and plural.endswith(" on the table")


def test_detector_settings_are_checked():
    from mmintent.core.errors import ModelError

    with pytest.raises(ModelError, match="object_substitution must be a share"):
        DetectorConfig(object_substitution=1.0)


def test_substitutes_keep_each_texts_weight_and_label():
    from mmintent.evaluation.calibrate import _with_substitutes

    texts = ["put the pencil on the desk", "turn left", "slice the tomato", "put two keys here"]
    labels = np.array([0.0, 0.0, 1.0, 1.0])
    weights = np.array([0.25, 0.25, 0.1, 0.4])
    config = DetectorConfig(object_substitution=0.5)
    out_texts, out_labels, out_weights = _with_substitutes(texts, labels, weights, config)
    assert out_texts[:4] == texts and len(out_texts) == 7  # "turn left" names no object
    np.testing.assert_allclose(out_weights.sum(), weights.sum())
    np.testing.assert_array_equal(out_labels, [0, 0, 1, 1, 0, 1, 1])
    np.testing.assert_allclose(out_weights, [0.125, 0.25, 0.05, 0.2, 0.125, 0.05, 0.2])
    assert _with_substitutes(texts, labels, weights, config)[0] == out_texts  # by seed
