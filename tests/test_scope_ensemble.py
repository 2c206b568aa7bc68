"""The out-of-scope detector as an ensemble (``DetectorConfig.members``): its members saved one
weights file each and loaded back, its score the sigmoid of their mean logit, deterministic by
seed; one-member folders written before the setting load and score as they did."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mmintent.core.errors import ModelError
from mmintent.scope.detector import (
    DETECTOR_FILE,
    DETECTOR_WEIGHTS,
    DetectorConfig,
    OutOfScopeDetector,
    config_from,
    logits,
    member_weights,
)
from mmintent.scope.detector_training import fit_detector, member_seed

IN_SCOPE = ["put the book on the desk", "pick up the pen", "put the cd on the shelf",
            "place the pencil on the desk", "put the mug in the sink", "take the watch",
            "put the book on the shelf", "pick up the book", "grab the keys",
            "put the keys on the table"]
OUT = ["slice the tomato", "put two books on the desk", "heat the mug in the microwave",
       "slice the bread", "what time is it", "put two pens on the shelf", "thanks a lot",
       "clean the plate in the sink"]
TEXTS = IN_SCOPE + OUT
LABELS = np.r_[np.zeros(len(IN_SCOPE)), np.ones(len(OUT))]
DENSE = np.random.default_rng(0).normal(size=(len(TEXTS), 6)).astype(np.float32)


def _fit(**settings) -> OutOfScopeDetector:
    config = DetectorConfig(**{"hidden": 8, "epochs": 3, "min_count": 1, **settings})
    groups = np.where(LABELS == 1, np.arange(len(TEXTS)) % 2, -1)
    detector, history = fit_detector(TEXTS, LABELS, np.ones(len(TEXTS)), DENSE, TEXTS, LABELS,
                                     groups, DENSE, config)
    assert len(history) == config.epochs
    if config.members > 1:
        assert all(len(entry["members_valid_mean_group_auroc"]) == config.members
                   for entry in history)
    return detector


@pytest.fixture(scope="module")
def ensemble() -> OutOfScopeDetector:
    return _fit(members=3)


def test_the_members_are_saved_one_file_each_and_load_back(ensemble, tmp_path):
    assert len(ensemble.members) == 3 and ensemble.config.members == 3
    ensemble.save(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [DETECTOR_FILE, DETECTOR_WEIGHTS, "out_of_scope.1.safetensors",
         "out_of_scope.2.safetensors"])
    content = json.loads((tmp_path / DETECTOR_FILE).read_text())
    assert content["config"]["members"] == 3 and content["config"]["hidden"] == 8
    assert content["member_files"] == [member_weights(m) for m in range(3)]
    loaded = OutOfScopeDetector.load(tmp_path)
    assert loaded.config == ensemble.config and len(loaded.members) == 3
    for mine, theirs in zip(ensemble.members, loaded.members):
        assert mine.keys() == theirs.keys()
        assert all(np.array_equal(mine[k], theirs[k]) for k in mine)
    assert np.array_equal(loaded.score(TEXTS, DENSE), ensemble.score(TEXTS, DENSE))


def test_the_score_is_the_sigmoid_of_the_members_mean_logit(ensemble):
    batch = ensemble.inputs(TEXTS, DENSE)
    each = np.stack([logits(params, batch) for params in ensemble.members])  # (3, N)
    assert not np.allclose(each[0], each[1])  # the members differ
    expected = 1.0 / (1.0 + np.exp(-each.mean(axis=0).astype(np.float64)))
    np.testing.assert_allclose(ensemble.score(TEXTS, DENSE), expected, rtol=1e-6)


def test_an_ensemble_is_deterministic_by_seed(ensemble):
    again = _fit(members=3)
    assert all(np.array_equal(a[k], b[k])
               for a, b in zip(ensemble.members, again.members) for k in a)
    other = _fit(members=3, seed=1)
    assert not np.array_equal(other.members[0]["table"], ensemble.members[0]["table"])
    assert len({member_seed(0, m) for m in range(3)} | {member_seed(1, m) for m in range(3)}) == 6


def test_a_one_member_folder_from_before_loads_and_scores_as_it_did(tmp_path):
    single = _fit(members=1)
    assert len(single.members) == 1
    single.save(tmp_path)
    content = json.loads((tmp_path / DETECTOR_FILE).read_text())
    assert "member_files" not in content  # a one-member file is as it always was
    del content["config"]["members"]  # written before the setting existed
    (tmp_path / DETECTOR_FILE).write_text(json.dumps(content))
    loaded = OutOfScopeDetector.load(tmp_path)
    assert loaded.config.members == 1 and len(loaded.members) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [DETECTOR_FILE, DETECTOR_WEIGHTS]
    assert np.array_equal(loaded.score(TEXTS, DENSE), single.score(TEXTS, DENSE))
    expected = 1.0 / (1.0 + np.exp(-logits(single.params, single.inputs(TEXTS, DENSE))
                                   .astype(np.float64)))
    assert np.array_equal(loaded.score(TEXTS, DENSE), expected)


def test_a_detector_saved_over_a_larger_ensemble_leaves_none_of_its_members(ensemble, tmp_path):
    ensemble.save(tmp_path)
    _fit(members=1).save(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [DETECTOR_FILE, DETECTOR_WEIGHTS]
    assert OutOfScopeDetector.load(tmp_path).config.members == 1


def test_damaged_ensembles_are_refused_naming_the_file(ensemble, tmp_path):
    ensemble.save(tmp_path)
    (tmp_path / "out_of_scope.2.safetensors").unlink()
    with pytest.raises(ModelError, match=r"out_of_scope\.2\.safetensors: missing"):
        OutOfScopeDetector.load(tmp_path)
    ensemble.save(tmp_path)
    content = json.loads((tmp_path / DETECTOR_FILE).read_text())
    content["config"]["members"] = 2
    (tmp_path / DETECTOR_FILE).write_text(json.dumps(content))
    with pytest.raises(ModelError, match="'member_files' must be"):
        OutOfScopeDetector.load(tmp_path)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ModelError, match="members must be a whole number >= 1"):
            config_from({"members": bad})
    with pytest.raises(ModelError, match="3 member networks, its settings 2"):
        OutOfScopeDetector(config_from({"members": 2}), ensemble.featurizer, ensemble.bigrams_,
                           ensemble.dense_dim, ensemble.members).save(tmp_path)
