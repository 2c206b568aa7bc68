"""``mmintent robustness``: the figures and the files it writes, on a real trained model."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from service_model import service_model_dir

from mmintent.cli import main
from mmintent.core.errors import DataError
from mmintent.evaluation.robustness import (
    PERTURBATIONS, Perturbation, RobustnessData, boundary_distance_m, perturbed_inputs,
    robustness, rule_intents,
)
from mmintent.data.sources.synthetic import write_synthetic_dataset


@pytest.fixture(scope="module")
def test_file(tmp_path_factory):
    folder = write_synthetic_dataset(tmp_path_factory.mktemp("robustness"), (6, 1, 1), seed=11)
    return folder / "train.parquet"


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return service_model_dir(tmp_path_factory)


def test_perturbed_inputs_change_only_what_they_say(test_file):
    data = RobustnessData.from_file(test_file)
    texts, features = perturbed_inputs(data, Perturbation("recogniser form", 0.0), 0)
    assert features is data.features and all("." not in t for t in texts)
    texts, features = perturbed_inputs(data, Perturbation("recogniser errors", 0.2), 0)
    assert texts != data.texts and features is data.features
    assert texts == perturbed_inputs(data, Perturbation("recogniser errors", 0.2), 0)[0]
    texts, features = perturbed_inputs(data, Perturbation("position noise", 0.1), 0)
    assert texts is data.texts and not np.allclose(features, data.features)


def test_the_rule_on_true_features_is_the_label(test_file):
    data = RobustnessData.from_file(test_file)
    assert rule_intents(data.commands, data.features) == data.intents
    distance = boundary_distance_m(data.commands, data.features)
    scene_free = np.array([c.startswith("G") for c in data.commands])
    assert np.isinf(distance[scene_free]).all() and np.isfinite(distance[~scene_free]).all()


@pytest.mark.parametrize("command, features, expected", [
    ("P", [0.3, 2.0, 2.0, 10.0], 0.2),  # 0.2 m inside reach; 50 degrees at 0.3 m is farther
    ("P", [0.45, 2.0, 2.0, 55.0], 0.45 * math.radians(5.0)),  # 5 degrees from the field's edge
    ("U", [0.0, 0.7, 0.7, 100.0], 0.2),  # holding: the receptacle is the next object
    ("H", [1.0, 2.0, 0.52, 30.0], 0.02),  # the target 2 cm beyond its receptacle's reach
    ("G1P", [0.3, 2.0, 2.0, 10.0], math.inf),  # going first: the scene does not matter
])
def test_boundary_distance(command, features, expected):
    assert boundary_distance_m([command], np.array([features]))[0] == pytest.approx(expected)


def test_robustness_writes_its_files_and_table(test_file, model_dir, tmp_path):
    out = tmp_path / "out"
    chosen = (Perturbation("typed", 0.0), Perturbation("recogniser form", 0.0),
              Perturbation("recogniser errors", 0.1), Perturbation("position noise", 0.1))
    report = robustness([model_dir], test_file, out, perturbations=chosen)
    saved = json.loads((out / "robustness.json").read_text())
    assert (out / "robustness.png").stat().st_size > 10_000
    assert [s["perturbation"] for s in saved["scores"] if s["data"] == "train.parquet"] == [
        "typed", "recogniser form", "recogniser errors 10 %", "position noise 0.1 m"]
    everyday = [s for s in saved["scores"] if s["data"] == "everyday"]
    assert everyday and everyday[0]["n_rows"] >= 1000
    typed = saved["scores"][0]
    assert typed["n_rows"] == len(pd.read_parquet(test_file))
    from mmintent.evaluation.evaluate import evaluate
    assert typed["accuracy"] == pytest.approx(evaluate(model_dir, test_file).metrics["accuracy"])
    noisy = saved["scores"][3]
    assert 0.5 < noisy["rule_accuracy"] < 1.0  # 10 cm of noise flips some true labels
    assert sum(b["n_rows"] for b in noisy["by_boundary"]) == typed["n_rows"]
    assert "position noise 0.1 m" in report.summary()


def test_the_command_line(test_file, model_dir, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["robustness", "--model", str(model_dir), "--data", str(test_file),
                 "--out", str(out), "--quiet", "--no-everyday"]) == 0
    printed = capsys.readouterr().out
    for perturbation in PERTURBATIONS:
        assert perturbation.label in printed
    assert (out / "robustness.json").is_file() and (out / "robustness.png").is_file()
    assert main(["everyday", "--out", str(tmp_path / "everyday.parquet")]) == 0
    assert len(pd.read_parquet(tmp_path / "everyday.parquet")) >= 1000
    assert main(["everyday", "--set", "dev", "--out", str(tmp_path / "dev.parquet")]) == 0
    assert not set(pd.read_parquet(tmp_path / "dev.parquet")["text"]) & set(
        pd.read_parquet(tmp_path / "everyday.parquet")["text"])


def test_the_development_set_scored_instead_of_the_test_set(test_file, model_dir, tmp_path,
                                                            capsys):
    out = tmp_path / "dev"
    assert main(["robustness", "--model", str(model_dir), "--data", str(test_file),
                 "--out", str(out), "--quiet", "--everyday-set", "dev"]) == 0
    data = {s["data"] for s in json.loads((out / "robustness.json").read_text())["scores"]}
    assert data == {"train.parquet", "everyday dev"}
    capsys.readouterr()
    assert main(["robustness", "--model", str(model_dir), "--data", str(test_file),
                 "--quiet", "--everyday-set", "holdout"]) == 2
    assert "everyday set 'holdout'" in capsys.readouterr().err


def test_bad_data_is_one_line_naming_the_file(test_file, model_dir, tmp_path, capsys):
    no_positions = tmp_path / "no_positions.parquet"
    pd.read_parquet(test_file).drop(columns=["agent_x"]).to_parquet(no_positions)
    assert main(["robustness", "--model", str(model_dir), "--data", str(no_positions),
                 "--quiet"]) == 2
    error = capsys.readouterr().err
    assert "no_positions.parquet" in error and "agent_x" in error and len(error.splitlines()) == 1
    with pytest.raises(DataError, match="no such file"):
        RobustnessData.from_file(tmp_path / "missing.parquet")


def test_the_figures_as_markdown_for_the_reproduction_report(test_file, model_dir, tmp_path):
    from mmintent.evaluation.robustness_report import robustness_markdown

    chosen = (Perturbation("typed", 0.0), Perturbation("position noise", 0.1))
    robustness([model_dir], test_file, tmp_path, perturbations=chosen, everyday=False)
    saved = json.loads((tmp_path / "robustness.json").read_text())
    lines = robustness_markdown(saved, "robustness/robustness.png")
    table = [line for line in lines if line.startswith("| position noise 0.1 m")]
    assert len(table) == 1 and table[0].count("|") == 4
    assert f"{saved['scores'][1]['rule_accuracy']:.4f}" in table[0]
    assert lines[-2] == "![accuracy under the perturbations](robustness/robustness.png)"
