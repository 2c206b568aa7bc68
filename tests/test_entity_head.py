"""DIET's entity half, trained jointly with the intent: BILOU tags with a CRF over the tokens,
the labels carried to augmented texts, the unnamed-receptacle placement, the NumPy answer path
and the service's rooms, on real trained model folders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mmintent.core.errors import ModelError
from mmintent.core.geometry import command_actions
from mmintent.data.sources.synthetic import write_synthetic_dataset
from mmintent.models.classifier import IntentClassifier
from mmintent.models.diet_config import DIETConfig
from mmintent.models.settings import check_section
from mmintent.training.entity_labels import project_entities
from mmintent.training.training import train
from mmintent.training.unnamed_objects import place_unnamed_receptacles

SMALL = {"model": {"transformer_size": 32, "num_heads": 2}}
QUICK = {**SMALL, "training": {"learning_rate": 0.01, "final_learning_rate": 0.001}}


@pytest.fixture(scope="module")
def joint(tmp_path_factory) -> tuple[Path, Path]:
    """DIET-M with its default settings (entity head, spoken augmentation, unnamed
    receptacles), small, trained on the synthetic dataset, whose entities are labelled as
    ALFRED's are."""
    root = tmp_path_factory.mktemp("joint")
    data = write_synthetic_dataset(root / "data", annotations=(24, 8, 8), seed=3)
    train("diet-m", data, root / "model", seed=0, epochs=15, progress=False, overrides=QUICK)
    return root / "model", data


def _spans(entities) -> set[tuple[str, int, int]]:
    return {(e["entity"], int(e["start"]), int(e["end"])) for e in entities}


def test_the_entity_head_learns_the_spans(joint):
    model_dir, data = joint
    classifier = IntentClassifier.load(model_dir)
    config = json.loads((model_dir / "config.json").read_text())
    assert config["model_config"]["entity_roles"] == ["target", "receptacle", "origin"]
    assert config["training"]["entity_labelled_texts"] > 0
    test = pd.read_parquet(data / "test.parquet").drop_duplicates("text")
    found = classifier.extract_entities(list(test["text"]))
    right = predicted = gold = 0
    for entities, truth in zip(found, test["entities"]):
        p = {(e.entity, e.start, e.end) for e in entities}
        g = _spans(truth)
        right, predicted, gold = right + len(p & g), predicted + len(p), gold + len(g)
    assert gold > 100
    f1 = 2 * right / (predicted + gold)
    # the synthetic commands name places of the receptacle's types as landmarks ("pick up the
    # pen from the bed" where a Bed is the receptacle): 0.83 after 15 epochs, 0 before training
    assert f1 > 0.75, f"entity F1 {f1:.3f} on unseen synthetic rooms"


def test_both_answer_paths_and_the_batch_give_the_same_entities(joint, monkeypatch):
    model_dir, data = joint
    texts = list(pd.read_parquet(data / "valid.parquet")["text"].drop_duplicates()[:40])
    features = np.array([[1.0, 2.0, 1.5, 30.0]] * len(texts))
    numpy_path = IntentClassifier.load(model_dir)
    assert numpy_path.answer is not None
    monkeypatch.setenv("MMINTENT_ANSWER_PATH", "torch")
    torch_path = IntentClassifier.load(model_dir)
    assert torch_path.answer is None
    batch = numpy_path.predict_batch(texts, features)
    for text, row, in_batch in zip(texts, features, batch):
        one, other = numpy_path.predict(text, row), torch_path.predict(text, row)
        for a, b, c in zip(one.entities, other.entities, in_batch.entities, strict=True):
            assert (a.entity, a.start, a.end, a.value) == (b.entity, b.start, b.end, b.value) \
                == (c.entity, c.start, c.end, c.value)
            assert abs(a.confidence - b.confidence) < 1e-4 and 0.0 < a.confidence <= 1.0
        assert len(one.entities) == len(other.entities) == len(in_batch.entities)
        assert one.intent == other.intent == in_batch.intent
    assert any(p.entities for p in batch)
    for extracted, prediction in zip(numpy_path.extract_entities(texts[:5]), batch):
        assert [(e.entity, e.start, e.end) for e in extracted] == [
            (e.entity, e.start, e.end) for e in prediction.entities]


def test_the_paper_preset_has_no_entity_head(tmp_path):
    data = write_synthetic_dataset(tmp_path / "data", annotations=(4, 2, 2), seed=1)
    train("diet-m", data, tmp_path / "model", seed=0, epochs=1, progress=False,
          overrides=SMALL, preset="paper")
    config = json.loads((tmp_path / "model" / "config.json").read_text())
    assert config["model_config"]["entity_roles"] == []
    assert "entity_labelled_texts" not in config["training"]
    classifier = IntentClassifier.load(tmp_path / "model")
    assert classifier.tag_set is None
    assert classifier.predict("pick up the book", [1.0, 2.0, 1.5, 30.0]).entities == ()


@pytest.mark.parametrize("roles, words", [(["table"], "distinct roles"),
                                          (["target", "target"], "distinct roles"),
                                          ("target", "list of entity roles"),
                                          ([1], "list of entity roles")])
def test_entity_roles_are_checked(roles, words):
    with pytest.raises(ModelError, match=rf"settings: model\.entity_roles.*{words}"):
        check_section({"entity_roles": roles}, DIETConfig, "settings", "model.")


def test_training_the_head_without_entity_columns_names_the_file(tmp_path):
    data = write_synthetic_dataset(tmp_path / "data", annotations=(4, 2, 2), seed=1)
    frame = pd.read_parquet(data / "train.parquet").drop(columns=["entities"])
    frame.to_parquet(data / "train.parquet")
    with pytest.raises(Exception, match=r"train\.parquet.*entity_roles"):
        train("diet-m", data, tmp_path / "model", seed=0, epochs=1, progress=False,
              overrides=SMALL)


# ---- labels of augmented texts -------------------------------------------------------------
ORIGINAL = "Walk past the couch to the dresser. Pick up the Keys from the dresser."
ENTITIES = [{"entity": "origin", "start": 27, "end": 34, "value": "dresser",
             "object_type": "Dresser"},
            {"entity": "target", "start": 48, "end": 52, "value": "Keys",
             "object_type": "KeyChain"},
            {"entity": "origin", "start": 62, "end": 69, "value": "dresser",
             "object_type": "Dresser"}]
ROLES = {"target": "KeyChain", "receptacle": "Sofa", "origin": "Dresser"}


def test_labels_follow_the_names_into_the_recogniser_form():
    variant = "walk past the couch to the dresser and grab the keys from the dresser"
    projected = project_entities(ORIGINAL, ENTITIES, variant, ROLES)
    assert [(e["entity"], variant[e["start"]:e["end"]]) for e in projected] == [
        ("origin", "dresser"), ("target", "keys"), ("origin", "dresser")]
    # the couch (the receptacle's type, a landmark here) stays unlabelled, as in the original
    assert all(e["value"] != "couch" for e in projected)


def test_labels_are_unknown_where_a_name_was_misheard():
    variant = "walk past the couch to the dresser and grab the kids from the dresser"
    assert project_entities(ORIGINAL, ENTITIES, variant, ROLES) is None


def test_a_short_form_is_labelled_by_type():
    variant = "grab the keys and put them on the couch"
    projected = project_entities(ORIGINAL, ENTITIES, variant, ROLES, short=True)
    assert [(e["entity"], e["value"]) for e in projected] == [("target", "keys"),
                                                              ("receptacle", "couch")]
    assert project_entities(ORIGINAL, ENTITIES, variant, ROLES, short=False) is None
    same_type = {"target": "KeyChain", "receptacle": "Dresser", "origin": "Dresser"}
    assert project_entities(ORIGINAL, ENTITIES, "put the keys on the dresser", same_type,
                            short=True) is None


# ---- the unnamed receptacle ----------------------------------------------------------------
def test_unnamed_receptacles_are_placed_where_the_label_stays(tmp_path):
    data = write_synthetic_dataset(tmp_path / "data", annotations=(8, 2, 2), seed=4)
    path = data / "train.parquet"
    frame = pd.read_parquet(path)
    features = np.stack(frame["features"].to_numpy())
    entities = [list(e) for e in frame["entities"]]
    placed, changed = place_unnamed_receptacles(path, entities, features, 1.0, seed=0)
    names_none = np.array([not any(e["entity"] == "receptacle" for e in spans)
                           for spans in entities])
    moved = np.any(placed != features, axis=1)
    assert changed == int(moved.sum()) > 0
    assert not (moved & ~names_none).any()  # a named receptacle keeps its place
    for i in np.flatnonzero(moved):
        row = frame.iloc[i]
        assert placed[i][2] == 0.0 or row["holding"]  # target_receptacle_m: at the target
        assert "+".join(command_actions(row["command"], placed[i])) == row["intent"]
    half, some = place_unnamed_receptacles(path, entities, features, 0.5, seed=0)
    again, same = place_unnamed_receptacles(path, entities, features, 0.5, seed=0)
    assert 0 < some < changed and some == same and np.array_equal(half, again)


def test_numpy_marginals_agree_with_log_space_and_survive_underflow():
    from mmintent.models import numpy_crf

    rng = np.random.default_rng(3)
    for length in (1, 2, 7, 40):
        emissions = rng.normal(0, 5, (length, 13))
        transitions = rng.normal(0, 3, (13, 13))
        transitions[rng.random((13, 13)) < 0.3] = -1e4  # forbidden, as BILOU's are
        fast = numpy_crf._marginals(emissions, transitions)
        assert np.allclose(fast, numpy_crf._log_marginals(emissions, transitions), atol=1e-9)
        assert np.allclose(fast.sum(axis=1), 1.0)
    # every allowed path hundreds below the best emission: the log-space answer, no NaN
    emissions = np.array([[0.0, -900.0], [-900.0, 0.0]])
    transitions = np.array([[0.0, -1e4], [-1e4, 0.0]])
    assert np.allclose(numpy_crf._marginals(emissions, transitions), 0.5)
