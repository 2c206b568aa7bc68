"""The model registry: every list of models reads it, and a model from outside the package is
one module plus one registry entry, then trains, evaluates and sweeps like the paper's."""

from pathlib import Path

import pandas as pd
import pytest

from mmintent.cli import main
from mmintent.core.errors import ModelError
from mmintent.evaluation.evaluate import evaluate
from mmintent.models.classifier import IntentClassifier
from mmintent.models.registry import (
    MODELS,
    ModelSpec,
    get_model,
    model_names,
    paper_models,
    register,
    unregister,
)
from mmintent.reproduction import reproduce as rp
from mmintent.training.training import feature_defaults, train, train_defaults

FIXTURE = Path(__file__).parent / "fixtures" / "alfred"
TINY = ModelSpec("tiny", "Tiny", "tiny_model:Tiny", "tiny_model:TinyConfig", uses_scene=True,
                 defaults={"scene": True},
                 training={"epochs": 3, "optimizer": "adam", "learning_rate": 0.05,
                           "batch_strategy": "shuffled"})


@pytest.fixture
def tiny():
    register(TINY)
    yield TINY
    unregister("tiny")


def test_the_paper_models_and_their_defaults():
    assert paper_models() == ("majority", "mlp", "mlp-m", "diet", "diet-m")
    assert [MODELS[m].label for m in paper_models()] == ["Majority", "MLP", "MLP-M", "DIET",
                                                        "DIET-M"]
    for name in paper_models():
        MODELS[name].check_settings()
    assert train_defaults("diet-m").epochs == 16 and train_defaults("mlp").optimizer == "sgd"
    assert feature_defaults("diet").dense and not feature_defaults("mlp-m").dense
    assert [m for m in paper_models() if MODELS[m].text_only] == ["mlp", "diet"]
    with pytest.raises(ModelError, match="unknown model 'bert': expected one of majority"):
        get_model("bert")
    with pytest.raises(ModelError, match="already registered"):
        register(MODELS["mlp"])


def test_an_entry_with_unknown_settings_is_refused():
    bad = ModelSpec("bad", "Bad", "tiny_model:Tiny", "tiny_model:TinyConfig", uses_scene=True,
                    defaults={"width": 3}, training={"epoch": 3})
    with pytest.raises(ModelError, match="defaults names unknown setting.*width"):
        bad.check_settings()
    register(bad)
    try:
        with pytest.raises(ModelError, match="training names unknown setting.*epoch"):
            train_defaults("bad")
    finally:
        unregister("bad")


def test_a_registered_model_trains_evaluates_and_loads(tiny, tiny_data_dir, tmp_path):
    assert "tiny" in model_names()
    assert main(["train", "--model", "tiny", "--data", str(tiny_data_dir), "--out",
                 str(tmp_path / "cli"), "--quiet"]) == 0
    result = train("tiny", tiny_data_dir, tmp_path / "model", seed=0, progress=False)
    assert result.epochs_run == 3 and result.history[-1]["loss"] < result.history[0]["loss"]
    report = evaluate(tmp_path / "model", tiny_data_dir / "test.parquet")
    assert report.model_name == "tiny" and 0.0 <= report.metrics["accuracy"] <= 1.0
    classifier = IntentClassifier.load(tmp_path / "model")
    assert classifier.uses_scene and classifier.config["model"] == "tiny"
    assert classifier.config["training"]["learning_rate"] == 0.05


def test_a_registered_model_sweeps(tiny, tmp_path):
    settings = rp.ReproduceSettings(seeds=1, quick=True, epochs=2, models=("majority", "tiny"),
                                    augment_pcts=(100.0,), train_fraction=0.5)
    specs = rp.plan_runs(settings)
    assert [s.run_id for s in specs] == ["majority-aug100-seed0", "tiny-aug100-seed0"]
    report = rp.run_sweep(FIXTURE, tmp_path, settings, progress=False)
    results = pd.read_csv(tmp_path / "results.csv")
    assert list(results["model"]) == ["majority", "tiny"]
    assert results["accuracy"].between(0, 1).all()
    text = report.read_text()
    assert "| Tiny |" in text and "not a model of the paper" in text
    with pytest.raises(ModelError, match="unknown model 'nothing'"):
        rp.plan_runs(rp.ReproduceSettings(models=("nothing",)))
