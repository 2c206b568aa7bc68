import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mmintent.core.errors import DataError, MmintentError
from mmintent.core.intents import INTENTS
from mmintent.evaluation.evaluate import evaluate_classifier
from mmintent.reproduction import reproduce as rp
from mmintent.reproduction.machine import code_version
from mmintent.reproduction.report import write_report

from test_evaluation import FeatureIndexClassifier

FIXTURE = Path(__file__).parent / "fixtures" / "alfred"


def test_plan_lists_every_model_and_ratio_per_seed():
    specs = rp.plan_runs(rp.ReproduceSettings(seeds=2, epochs=3))
    assert len(specs) == 2 * (5 + 3)
    ids = [s.run_id for s in specs]
    assert len(set(ids)) == len(ids)
    assert "diet-m-aug100-seed0" in ids and "diet-m-aug0-seed1" in ids
    assert "mlp-aug10-seed0" not in ids
    assert {s.model for s in specs if s.augment_pct == 100} == set(rp.MODELS)
    assert {s.augment_pct for s in specs if s.model == "diet-m"} == {0, 10, 50, 100}
    assert all(s.epochs == (None if s.model == "majority" else 3) for s in specs)
    with pytest.raises(MmintentError, match="at least 1"):
        rp.plan_runs(rp.ReproduceSettings(seeds=0))


def _annotations_frame(n_annotations, rows_each=3, extra=0):
    keys = [(f"trial_{i}", i % 3) for i in range(n_annotations)]
    rows = [{"trial_id": t, "ann_idx": a, "text": f"{t}-{a}-{r}"}
            for t, a in keys for r in range(rows_each + (extra if a == 0 else 0))]
    return pd.DataFrame(rows)


def test_subsample_keeps_whole_annotations_and_the_same_ones_across_ratios():
    full = _annotations_frame(40)
    fewer_rows = _annotations_frame(40, rows_each=1)  # as at a lower augmentation ratio
    a = rp.subsample_annotations(full, 0.25, seed=0)
    b = rp.subsample_annotations(fewer_rows, 0.25, seed=0)
    keys_a = set(zip(a["trial_id"], a["ann_idx"]))
    assert len(keys_a) == 10 and len(a) == 30
    assert keys_a == set(zip(b["trial_id"], b["ann_idx"]))
    assert rp.subsample_annotations(full, 0.25, seed=0).equals(a)
    assert not rp.subsample_annotations(full, 0.25, seed=1).equals(a)
    assert rp.subsample_annotations(full, 1.0, seed=0) is full


def test_evaluation_splits_must_match_across_ratios(tmp_path):
    frame = _annotations_frame(5)
    folders = {}
    for pct in (100.0, 0.0):
        folder = tmp_path / f"aug{pct:g}"
        folder.mkdir()
        for split in ("valid", "test"):
            frame.to_parquet(folder / f"{split}.parquet")
        folders[pct] = folder
    rp.check_same_evaluation_splits(folders)
    frame.iloc[:-1].to_parquet(folders[0.0] / "test.parquet")
    with pytest.raises(DataError, match="differs from the test split at 100 % augmentation"):
        rp.check_same_evaluation_splits(folders)


# Target test accuracy of each stand-in run, chosen so that the report must say DIET > MLP
# does not hold and augmentation rises.
ACCURACY = {("majority", 100): 0.14, ("mlp", 100): 0.50, ("diet", 100): 0.48,
            ("mlp-m", 100): 0.93, ("diet-m", 100): 0.99, ("diet-m", 50): 0.96,
            ("diet-m", 10): 0.93, ("diet-m", 0): 0.70}


def _fake_sweep(tmp_path, seeds=2, n=400, accuracy=ACCURACY, shared_texts=False):
    """Finished run folders as run_one leaves them, evaluated for real on a stand-in. With
    ``shared_texts`` every text occurs twice with two intents (a text-only ceiling of 0.5)."""
    true_idx = np.arange(n) % 16
    texts = [f"command {i // 2 if shared_texts else i}" for i in range(n)]
    test = pd.DataFrame({
        "text": texts, "intent": [INTENTS[i] for i in true_idx],
        "command": "PG2U", "condition": "far", "multi_intent": true_idx % 2 == 1,
        "features": [[0.0, 1.0, 2.0, 3.0]] * n,
    })
    data = tmp_path / "data"
    folders = {}
    for pct in rp.AUGMENT_PCTS:
        folder = data / f"aug{pct:g}"
        folder.mkdir(parents=True)
        for split in ("train", "valid", "test"):
            test.to_parquet(folder / f"{split}.parquet")
        folders[pct] = folder
    settings = rp.ReproduceSettings(seeds=seeds)
    specs = rp.plan_runs(settings)
    for spec in specs:
        folder = tmp_path / "runs" / spec.run_id
        (folder / "model").mkdir(parents=True)
        target = accuracy[(spec.model, int(spec.augment_pct))] - 0.005 * spec.seed
        wrong = (np.arange(n) * 7919 + spec.seed) % n >= round(target * n)
        predicted = np.where(wrong, (true_idx + 1) % 16, true_idx)
        frame = test.assign(features=[[float(p), 1.0, 2.0, 3.0] for p in predicted])
        frame.to_parquet(folder / "test.parquet")
        evaluate_classifier(FeatureIndexClassifier(), folder / "test.parquet", folder / "eval")
        (folder / "train.json").write_text(json.dumps({
            "epochs_run": 3, "best_epoch": 2, "best_valid_accuracy": 0.9, "train_seconds": 12.0,
            "seconds_to_best": 8.0, "history": []}))
        (folder / "settings.json").write_text(json.dumps(
            rp._run_settings(spec, folders[spec.augment_pct])))
    return settings, specs, folders


def test_report_from_finished_runs(tmp_path):
    settings, specs, folders = _fake_sweep(tmp_path)
    results = rp.collect_results(specs, tmp_path / "runs")
    assert len(results) == len(specs)
    path = write_report(tmp_path, results, specs, folders, settings, "mmintent reproduce ...",
                        60.0)
    text = path.read_text()
    assert "QUICK" not in text
    for paper in ("0.985", "0.591", "0.248", "0.630", "0.981"):
        assert paper in text
    dietm = results[(results["model"] == "diet-m") & (results["augment_pct"] == 100)]
    assert f"{dietm['accuracy'].mean():.3f} ± {dietm['accuracy'].std(ddof=1):.3f}" in text
    assert "DIET > MLP: **does not hold**" in text and "text-only ceiling" in text
    assert "DIET-M > MLP-M: **holds**" in text
    assert "rises with the augmentation ratio: **holds**" in text
    assert "majority class's own precision / recall / F1" in text
    # every DIET-M error pair appears with its count and an example
    errors = pd.concat(pd.read_csv(tmp_path / "runs" / r / "eval" / "errors.csv")
                       for r in dietm["run_id"])
    (true, predicted), count = next(iter(errors.groupby(["true", "predicted"]).size().items()))
    assert re.search(rf"\| {re.escape(true)} \| {re.escape(predicted)} \| {count} \| "
                     rf"[\d.]+ \| \[PG2U, far\]", text)
    assert "Machine" in text and "torch" in text
    assert f"code that trained the runs: not recorded: {len(specs)} run(s)" in text
    # records without a model folder: the threads come from settings.json
    assert "torch threads while training (the models' setting; 0 = torch's default): 1" in text
    for image in ("diet-m_confusion.png", "augmentation.png"):
        assert (tmp_path / image).read_bytes()[:4] == b"\x89PNG"
    assert "## Robustness" not in text
    # the figures of `mmintent robustness --out OUT/robustness`, when there, are in the report
    (tmp_path / "robustness").mkdir()
    (tmp_path / "robustness" / "robustness.json").write_text(json.dumps({
        "data_file": "test.parquet", "seed": 0, "scores": [
            {"data": "test.parquet", "model": "diet-m (m)", "perturbation": "typed",
             "accuracy": 0.98, "rule_accuracy": None},
            {"data": "test.parquet", "model": "diet-m (m)", "perturbation": "position noise 0.05 m",
             "accuracy": 0.93, "rule_accuracy": 0.92}]}))
    text = write_report(tmp_path, results, specs, folders, settings, "mmintent reproduce ...",
                        60.0).read_text()
    assert "## Robustness" in text and "| position noise 0.05 m | 0.9300 | 0.9200 |" in text


# Runs that contradict every finding: text-only at 0.2, DIET-M below MLP-M, accuracy falling
# as augmentation grows.
BAD_ACCURACY = {("majority", 100): 0.14, ("mlp", 100): 0.20, ("diet", 100): 0.20,
                ("mlp-m", 100): 0.93, ("diet-m", 100): 0.80, ("diet-m", 50): 0.85,
                ("diet-m", 10): 0.88, ("diet-m", 0): 0.90}


def test_report_of_bad_runs_says_each_finding_does_not_hold(tmp_path):
    settings, specs, folders = _fake_sweep(tmp_path, accuracy=BAD_ACCURACY, shared_texts=True)
    results = rp.collect_results(specs, tmp_path / "runs")
    text = write_report(tmp_path, results, specs, folders, settings, "mmintent reproduce ...",
                        60.0).read_text()
    findings = text.split("## The paper's findings")[1].split("## DIET-M confusion")[0]
    assert "DIET-M accuracy at least the paper's 0.985: **not reached**" in findings
    assert "DIET-M > MLP-M: **does not hold**, DIET-M 0.7975 vs MLP-M 0.9275" in findings
    assert "MLP-M > DIET: **holds**" in findings
    assert "DIET > MLP: **does not hold**" in findings
    assert ("the text-only ceiling of this test split is 0.5000 and they are below it by: "
            "DIET +0.3025, MLP +0.3025") in findings
    assert "Accuracy rises with the augmentation ratio: **does not hold** at 0 % -> 10 %, " \
           "10 % -> 50 %, 50 % -> 100 %" in findings
    assert "50 % -> 100 % falls by 0.0500, beyond twice the seed-to-seed spread" in findings
    assert "Scene features help MLP: **holds**, MLP-M 0.9275 vs MLP 0.1975" in findings
    assert "text only: ceiling 0.500 on this test split" in text
    assert "is 0.5000, because the same words occur" in text
    assert "MLP 0.1975 (40% of it), DIET 0.1975 (40% of it)" in text
    for fixed in ("sit at or near", "depended less on the scene", "cannot beat",
                  "diminishing returns", "nothing left to win"):
        assert fixed not in text


def test_text_only_ceiling_is_a_brute_force_best(tmp_path):
    import itertools

    from mmintent.evaluation.metrics import text_only_ceiling

    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(1, 12))
        texts = [f"t{int(i)}" for i in rng.integers(0, 3, size=n)]
        intents = [INTENTS[int(i)] for i in rng.integers(0, 3, size=n)]
        distinct = sorted(set(texts))
        best = max(sum(answer[distinct.index(t)] == y for t, y in zip(texts, intents)) / n
                   for answer in itertools.product(INTENTS[:3], repeat=len(distinct)))
        assert text_only_ceiling(texts, intents) == pytest.approx(best)
    # the committed sweep's test split: the report's ceiling
    settings, specs, folders = _fake_sweep(tmp_path, seeds=1, n=64, shared_texts=True)
    from mmintent.reproduction.report import ceiling_of_test_split
    assert ceiling_of_test_split(folders) == 0.5


def test_run_state_and_settings_mismatch(tmp_path):
    settings, specs, folders = _fake_sweep(tmp_path, seeds=1, n=32)
    spec = specs[0]
    runs = tmp_path / "runs"
    assert rp.run_state(spec, folders[spec.augment_pct], runs) == "finished"
    (runs / spec.run_id / "eval" / "metrics.json").unlink()
    assert rp.run_state(spec, folders[spec.augment_pct], runs) == "trained"
    (runs / spec.run_id / "train.json").unlink()
    assert rp.run_state(spec, folders[spec.augment_pct], runs) == "new"
    finished = specs[1]  # a finished run's record without its weights is still finished
    shutil.rmtree(runs / finished.run_id / "model")
    assert rp.run_state(finished, folders[finished.augment_pct], runs) == "finished"
    (runs / finished.run_id / "eval" / "metrics.json").unlink()
    assert rp.run_state(finished, folders[finished.augment_pct], runs) == "new"
    other = rp.RunSpec(spec.model, spec.augment_pct, spec.seed, epochs=99)
    with pytest.raises(MmintentError, match="made with other settings"):
        rp.run_state(other, folders[spec.augment_pct], runs)


def test_changed_code_defaults_block_reuse(tmp_path, monkeypatch):
    settings, specs, folders = _fake_sweep(tmp_path, seeds=1, n=32)
    spec = specs[4]  # diet-m
    defaults = rp.code_defaults("diet-m")
    assert defaults["model"]["embedding_dimension"] == 40 and "epochs" in defaults["training"]
    changed = {**defaults, "training": {**defaults["training"], "epochs": 999}}
    monkeypatch.setattr(rp, "code_defaults", lambda model, preset=None: changed)
    with pytest.raises(MmintentError, match="differing: code_defaults"):
        rp.run_state(spec, folders[spec.augment_pct], tmp_path / "runs")


def _forbid_training(monkeypatch):
    def no_training(*args, **kwargs):
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr(rp, "train", no_training)


def _real_pipeline_available():
    try:
        import mmintent.data.dataset  # noqa: F401
        import mmintent.training.training  # noqa: F401
    except ImportError:
        return False
    return FIXTURE.is_dir()


@pytest.mark.skipif(not _real_pipeline_available(), reason="dataset/training or fixture missing")
def test_sweep_on_fixture_end_to_end_and_resumes(tmp_path, monkeypatch):
    tiny_diet = {"model": {"transformer_layers": 1, "transformer_size": 32, "num_heads": 2,
                           "dense_dimension": 32}}
    settings = rp.ReproduceSettings(seeds=1, quick=True, epochs=1,
                                    overrides={"diet": tiny_diet, "diet-m": tiny_diet})
    report = rp.run_sweep(FIXTURE, tmp_path, settings, progress=False)
    text = report.read_text()
    assert "QUICK RUN" in text and "Table 3" in text and "Table 4" in text
    results = pd.read_csv(tmp_path / "results.csv")
    assert len(results) == 8 and results["accuracy"].between(0, 1).all()
    version = code_version()
    assert (results["code"] == version).all()  # each run records the code that trained it
    assert f"code that trained the runs: {version}: 8 run(s)" in text
    assert json.loads((tmp_path / "results.json").read_text())[0]["run_id"] == results["run_id"][0]
    stamp = {p: os.path.getmtime(p) for p in (tmp_path / "runs").glob("*/train.json")}

    _forbid_training(monkeypatch)
    rp.run_sweep(FIXTURE, tmp_path, settings, progress=False)
    assert stamp == {p: os.path.getmtime(p) for p in (tmp_path / "runs").glob("*/train.json")}
    assert pd.read_csv(tmp_path / "results.csv").equals(results)


def test_a_joint_sweep_compares_beside_the_tables_and_keeps_them(tmp_path):
    tiny_diet = {"model": {"transformer_layers": 1, "transformer_size": 32, "num_heads": 2,
                           "dense_dimension": 32}}
    settings = rp.ReproduceSettings(seeds=1, quick=True, epochs=1, joint=True,
                                    models=("majority", "diet-m"), augment_pcts=(100.0,),
                                    overrides={"diet-m": tiny_diet})
    specs = rp.plan_runs(settings)
    assert [s.run_id for s in specs] == ["majority-aug100-seed0", "diet-m-aug100-seed0",
                                         "diet-m-defaults-aug100-seed0"]
    assert "preset" not in specs[1].to_json() and specs[2].to_json()["preset"] is None
    report = rp.run_sweep(FIXTURE, tmp_path, settings, progress=False).read_text()
    results = pd.read_csv(tmp_path / "results.csv")
    assert list(results["preset"]) == ["paper", "paper", "defaults"]
    joint = json.loads((tmp_path / "runs" / specs[2].run_id / "model" / "config.json")
                       .read_text())
    paper = json.loads((tmp_path / "runs" / specs[1].run_id / "model" / "config.json")
                       .read_text())
    assert joint["model_config"]["entity_roles"] and not paper["model_config"]["entity_roles"]
    metrics = json.loads((tmp_path / "runs" / specs[2].run_id / "eval" / "metrics.json")
                         .read_text())
    assert set(metrics["entities"]["roles"]) == {"target", "receptacle", "origin"}
    section = report[report.index("## The joint model against the intent-only one"):]
    assert "| the defaults, entities jointly | 1 |" in section
    assert "| the paper's settings, intent only | 1 |" in section
    table3 = report[report.index("## Table 3"):report.index("## Table 4")]
    assert "defaults" not in table3  # the tables hold the paper's settings only
    assert "--joint" in next(l for l in report.splitlines() if "Command:" in l)


@pytest.mark.skipif(not _real_pipeline_available(), reason="dataset/training or fixture missing")
def test_the_reproduce_command_runs_and_resumes(tmp_path, capsys):
    from mmintent.cli import main

    out = tmp_path / "out"
    command = ["reproduce", "--alfred", str(FIXTURE), "--out", str(out), "--quick", "--quiet"]
    assert main(command) == 0
    results = pd.read_csv(out / "results.csv")
    assert len(results) == 8 and "report written to" in capsys.readouterr().out
    assert "QUICK RUN" in (out / "report.md").read_text()

    # trained but not evaluated: evaluated now, not trained again
    evaluated = out / "runs" / "mlp-aug100-seed0"
    stamp = os.path.getmtime(evaluated / "train.json")
    shutil.rmtree(evaluated / "eval")
    # killed while training: its settings and a half-written model, no train.json
    killed = out / "runs" / "majority-aug100-seed0"
    (killed / "train.json").unlink()
    shutil.rmtree(killed / "eval")
    (killed / "model" / "model.safetensors").write_bytes(b"half a file")
    assert main(command) == 0
    assert os.path.getmtime(evaluated / "train.json") == stamp
    assert (evaluated / "eval" / "metrics.json").is_file()
    assert (killed / "train.json").is_file() and (killed / "eval" / "metrics.json").is_file()
    columns = ["run_id", "accuracy", "f1", "n_errors", "best_epoch"]
    pd.testing.assert_frame_equal(pd.read_csv(out / "results.csv")[columns], results[columns])

    assert main([*command, "--report-only"]) == 0
    line = next(l for l in (out / "report.md").read_text().splitlines() if "Command:" in l)
    assert "--quick --report-only" in line
    assert "--alfred tests/fixtures/alfred" in line and " /" not in line  # relative paths


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("MMINTENT_ALFRED"), reason="MMINTENT_ALFRED not set")
def test_quick_reproduce_on_real_alfred(tmp_path):
    report = rp.reproduce(Path(os.environ["MMINTENT_ALFRED"]), tmp_path, quick=True,
                          progress=False)
    text = report.read_text()
    results = pd.read_csv(tmp_path / "results.csv")
    assert len(results) == 8 and "QUICK RUN" in text
    majority = results[results["model"] == "majority"].iloc[0]
    assert majority["own_intent"] == INTENTS[0] and majority["own_recall"] == 1.0
    assert majority["own_precision"] == pytest.approx(4 / 28, abs=1e-3)
    best = results.set_index("run_id")["accuracy"]
    assert best["diet-m-aug100-seed0"] > best["majority-aug100-seed0"]
    assert best["mlp-m-aug100-seed0"] > best["mlp-aug100-seed0"]


def test_execution_order_puts_quick_models_then_dietm_full_data_first():
    specs = rp.plan_runs(rp.ReproduceSettings(seeds=2))
    ordered = rp.execution_order(specs)
    assert sorted(s.run_id for s in ordered) == sorted(s.run_id for s in specs)
    ids = [s.run_id for s in ordered]
    quick = [i for i in ids if not i.startswith("diet")]
    assert ids[:len(quick)] == quick
    assert ids[len(quick):len(quick) + 2] == ["diet-m-aug100-seed0", "diet-m-aug100-seed1"]
    assert ids[-1] == "diet-m-aug0-seed1"


@pytest.mark.skipif(not _real_pipeline_available(), reason="dataset/training or fixture missing")
def test_parallel_sweep_matches_serial_and_is_reused(tmp_path, monkeypatch):
    tiny = {"model": {"transformer_layers": 1, "transformer_size": 32, "num_heads": 2,
                      "dense_dimension": 32}, "features": {"dense": False}}
    settings = rp.ReproduceSettings(seeds=1, quick=True, epochs=1,
                                    overrides={"diet": tiny, "diet-m": tiny})
    with pytest.raises(MmintentError, match="--jobs must be at least 1"):
        rp.run_sweep(FIXTURE, tmp_path / "bad", settings, progress=False, jobs=0)
    rp.run_sweep(FIXTURE, tmp_path / "serial", settings, progress=False)
    report = rp.run_sweep(FIXTURE, tmp_path / "parallel", settings, progress=False, jobs=2)
    text = report.read_text()
    assert "--jobs 2" in text and "runs at a time in this invocation: 2" in text
    serial = pd.read_csv(tmp_path / "serial" / "results.csv")
    parallel = pd.read_csv(tmp_path / "parallel" / "results.csv")
    columns = ["run_id", "accuracy", "f1", "n_errors", "best_epoch", "best_valid_accuracy"]
    pd.testing.assert_frame_equal(serial[columns], parallel[columns])

    _forbid_training(monkeypatch)
    rp.run_sweep(FIXTURE, tmp_path / "parallel", settings, progress=False, jobs=1)

    shutil.rmtree(tmp_path / "parallel" / "runs" / "diet-m-aug0-seed0")
    report = rp.run_sweep(FIXTURE, tmp_path / "parallel", settings, progress=False,
                          report_only=True)
    text = report.read_text()
    assert "Unfinished runs, left out of the tables**: diet-m-aug0-seed0." in text
    assert "nothing trained in this invocation (report only)" in text
    assert len(pd.read_csv(tmp_path / "parallel" / "results.csv")) == 7


@pytest.mark.skipif(not _real_pipeline_available(), reason="dataset/training or fixture missing")
def test_data_is_reused_only_from_the_same_builder_version(tmp_path, monkeypatch):
    settings = rp.ReproduceSettings(seeds=1, augment_pcts=(100.0,))
    folders = rp.build_datasets(FIXTURE, tmp_path, settings, progress=False)
    marker = folders[100.0] / "reproduce_data.json"
    assert json.loads(marker.read_text())["builder_version"] == rp.BUILDER_VERSION
    stamp = os.path.getmtime(folders[100.0] / "train.parquet")
    rp.build_datasets(FIXTURE, tmp_path, settings, progress=False)
    assert os.path.getmtime(folders[100.0] / "train.parquet") == stamp  # reused
    monkeypatch.setattr(rp, "BUILDER_VERSION", rp.BUILDER_VERSION + 1)
    rp.build_datasets(FIXTURE, tmp_path, settings, progress=False)
    assert json.loads(marker.read_text())["builder_version"] == rp.BUILDER_VERSION
    assert os.path.getmtime(folders[100.0] / "train.parquet") != stamp  # built again
