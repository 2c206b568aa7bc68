"""Damaged model folders: every case is a real folder given to the real command in a
subprocess whose address space is capped (1.5 GB beyond what torch needs is never reached:
RLIMIT_AS), with a timeout. Each must exit 2 with one line naming the file and the field, no
traceback, no hang and no large allocation; ``serve`` must refuse it at start-up.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from service_model import free_port, service_model_dir

MEMORY_LIMIT = 3 * 2**30  # address space of the subprocess: torch's own mappings take ~1.5 GB


def limited() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mmintent", *args], capture_output=True,
                          text=True, timeout=timeout, preexec_fn=limited)


@pytest.fixture(scope="module")
def good_model(tmp_path_factory) -> Path:
    return service_model_dir(tmp_path_factory)


@pytest.fixture(scope="module")
def dense_model(tmp_path_factory) -> Path:
    """A tiny DIET-M with dense spaCy features (one epoch on the synthetic data)."""
    from mmintent.data.sources.synthetic import write_synthetic_dataset
    from mmintent.training.training import train

    pytest.importorskip("spacy")
    root = tmp_path_factory.mktemp("dense_model")
    data = write_synthetic_dataset(root / "data", annotations=(6, 2, 1), seed=0)
    return train("diet-m", data, root / "model", seed=0, epochs=1, progress=False).model_dir


def damaged(source: Path, tmp_path: Path, change) -> Path:
    folder = tmp_path / "model"
    shutil.copytree(source, folder)
    change(folder)
    return folder


def edit_config(section: str | None, key: str, value):
    def change(folder: Path) -> None:
        path = folder / "config.json"
        config = json.loads(path.read_text())
        (config if section is None else config[section])[key] = value
        path.write_text(json.dumps(config))
    return change


def raw_config(key: str, text: str):
    """Set ``model_config.key`` to a raw JSON text (numbers json cannot write)."""
    def change(folder: Path) -> None:
        path = folder / "config.json"
        config = json.loads(path.read_text())
        config["model_config"][key] = "@@"
        path.write_text(json.dumps(config).replace('"@@"', text))
    return change


def edit_json(name: str, edit):
    def change(folder: Path) -> None:
        path = folder / name
        content = json.loads(path.read_text())
        edit(content)
        path.write_text(json.dumps(content))
    return change


def check_refused(done: subprocess.CompletedProcess, *words: str) -> None:
    assert done.returncode == 2, (done.returncode, done.stdout[-2000:], done.stderr[-2000:])
    assert "Traceback" not in done.stderr and "Traceback" not in done.stdout, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])


# The MLP-M of the service tests: settings of every type. (change, words in the error)
MLP_CASES = {
    "hidden_size string": (edit_config("model_config", "hidden_size", "256"),
                           ("config.json", "model_config.hidden_size", "integer")),
    "hidden_size fraction": (edit_config("model_config", "hidden_size", 256.5),
                             ("model_config.hidden_size", "integer")),
    "hidden_size null": (edit_config("model_config", "hidden_size", None),
                         ("model_config.hidden_size", "null")),
    "hidden_size negative": (edit_config("model_config", "hidden_size", -5),
                             ("model_config.hidden_size", "-5")),
    "hidden_size huge": (edit_config("model_config", "hidden_size", 10**9),
                         ("model_config.hidden_size", "1000000000")),
    "hidden_size 1e6": (raw_config("hidden_size", "1e6"), ("model_config.hidden_size",)),
    "hidden_size 400 digits": (raw_config("hidden_size", "9" * 400), ("config.json", "400 digits")),
    "scene not bool": (edit_config("model_config", "scene", 1), ("model_config.scene",)),
    "num_intents": (edit_config("model_config", "num_intents", 15), ("num_intents",)),
    "num_features": (edit_config("model_config", "num_features", 10**7),
                     ("config.json", "weights")),
    "char_ngram order": (edit_config("features", "char_ngram_min", 5),
                         ("features.char_ngram_min",)),
    "spacy_model numpy": (lambda f: (edit_config("features", "spacy_model", "numpy")(f),
                                     edit_config("features", "dense", True)(f)),
                          ("features.spacy_model", "not a spaCy pipeline")),
    "spacy_model path": (edit_config("features", "spacy_model", "../../etc/passwd"),
                         ("features.spacy_model",)),
    "spacy_model missing": (lambda f: (edit_config("features", "spacy_model", "no_such_pkg")(f),
                                       edit_config("features", "dense", True)(f)),
                            ("features.spacy_model", "not installed")),
    "scene std tiny": (edit_json("scene_stats.json", lambda s: s.__setitem__(
        "std", [1e-300, 1.0, 1.0, 1.0])), ("scene_stats.json", "std")),
    "scene mean huge": (edit_json("scene_stats.json", lambda s: s.__setitem__(
        "mean", [1e300, 1.0, 1.0, 1.0])), ("scene_stats.json", "mean")),
    "scene std bool": (edit_json("scene_stats.json", lambda s: s.__setitem__(
        "std", [True, 1.0, 1.0, 1.0])), ("scene_stats.json",)),
    "vocabulary shorter": (edit_json("vocabulary.json", lambda v: v["words"].pop()),
                           ("vocabulary.json", "num_features")),
    "vocabulary nested": (lambda f: (f / "vocabulary.json").write_text("[" * 100_000),
                          ("vocabulary.json", "nested too deeply")),
    "config truncated": (lambda f: (f / "config.json").write_text(
        (f / "config.json").read_text()[:100]), ("config.json", "invalid JSON")),
    "config fifo": (lambda f: ((f / "config.json").unlink(), os.mkfifo(f / "config.json")),
                    ("config.json", "not a regular file")),
    "config /dev/zero": (lambda f: ((f / "config.json").unlink(),
                                    (f / "config.json").symlink_to("/dev/zero")),
                         ("config.json", "not a regular file")),
    "weights missing": (lambda f: (f / "model.safetensors").unlink(), ("model.safetensors",)),
    "weights truncated": (lambda f: (f / "model.safetensors").write_bytes(
        (f / "model.safetensors").read_bytes()[:5000]), ("model.safetensors",)),
}


def load_error(folder: Path) -> str:
    from mmintent.core.errors import ModelError
    from mmintent.models.classifier import IntentClassifier

    with pytest.raises(ModelError) as caught:
        IntentClassifier.load(folder)
    return str(caught.value)


@pytest.mark.parametrize("case", list(MLP_CASES))
def test_loading_refuses_a_damaged_model_folder(good_model, tmp_path, case):
    change, words = MLP_CASES[case]
    message = load_error(damaged(good_model, tmp_path, change))
    assert "\n" not in message
    for word in words:
        assert word in message, (word, message)


def _predict_in_subprocess(good_model, tmp_path, case):
    change, words = MLP_CASES[case]
    folder = damaged(good_model, tmp_path, change)
    done = run_cli("predict", "--model", str(folder), "pick up the book",
                   "--features", "0.3,2,2,20")
    check_refused(done, *words)


@pytest.mark.parametrize("case", ["hidden_size 400 digits", "config fifo"])
def test_predict_exits_2_with_one_line(good_model, tmp_path, case):
    _predict_in_subprocess(good_model, tmp_path, case)


@pytest.mark.slow
@pytest.mark.parametrize("case", list(MLP_CASES))
def test_predict_exits_2_with_one_line_every_case(good_model, tmp_path, case):
    _predict_in_subprocess(good_model, tmp_path, case)


DIET_CASES = {
    "transformer_size string": (edit_config("model_config", "transformer_size", "128"),
                                ("model_config.transformer_size", "integer")),
    "transformer_size fraction": (edit_config("model_config", "transformer_size", 128.5),
                                  ("model_config.transformer_size",)),
    "transformer_size null": (edit_config("model_config", "transformer_size", None),
                              ("model_config.transformer_size",)),
    "transformer_size negative": (edit_config("model_config", "transformer_size", -5),
                                  ("model_config.transformer_size",)),
    "transformer_size 1e9": (edit_config("model_config", "transformer_size", 10**9),
                             ("model_config.transformer_size",)),
    "num_heads 0": (edit_config("model_config", "num_heads", 0), ("model_config.num_heads",)),
    "num_heads 3": (edit_config("model_config", "num_heads", 3),
                    ("model_config.num_heads", "divide")),
    "transformer_layers 1e6": (raw_config("transformer_layers", "1e6"),
                               ("model_config.transformer_layers",)),
    "transformer_layers 24 wide": (lambda f: (
        edit_config("model_config", "transformer_layers", 24)(f),
        edit_config("model_config", "transformer_size", 4096)(f)), ("weights",)),
    "scene_hidden": (edit_config("model_config", "scene_hidden", [256, 0]),
                     ("model_config.scene_hidden[1]",)),
    "connection_density": (edit_config("model_config", "connection_density", 0.0),
                           ("model_config.connection_density",)),
    "drop_rate": (edit_config("model_config", "drop_rate", 1.5), ("model_config.drop_rate",)),
    "spacy_model uninstalled": (edit_config("features", "spacy_model", "en_core_web_lg"),
                                ("features.spacy_model", "not installed")),
}


def _edit_tensor(folder: Path, key: str, edit) -> None:
    from safetensors.torch import load_file, save_file

    tensors = load_file(str(folder / "model.safetensors"))
    tensors[key] = edit(tensors[key]).contiguous()
    save_file(tensors, str(folder / "model.safetensors"))


@pytest.mark.parametrize("case", list(DIET_CASES))
def test_loading_refuses_a_damaged_diet_folder(dense_model, tmp_path, case):
    change, words = DIET_CASES[case]
    message = load_error(damaged(dense_model, tmp_path, change))
    for word in words:
        assert word in message, (word, message)


def _evaluate_in_subprocess(dense_model, tmp_path, case, data_dir):
    change, words = DIET_CASES[case]
    folder = damaged(dense_model, tmp_path, change)
    done = run_cli("evaluate", "--model", str(folder), "--data",
                   str(data_dir / "test.parquet"))
    check_refused(done, *words)


@pytest.mark.parametrize("case", ["transformer_layers 24 wide"])
def test_evaluate_exits_2_without_allocating(dense_model, tmp_path, case, tiny_data_dir):
    _evaluate_in_subprocess(dense_model, tmp_path, case, tiny_data_dir)


@pytest.mark.slow
@pytest.mark.parametrize("case", list(DIET_CASES))
def test_evaluate_exits_2_every_case(dense_model, tmp_path, case, tiny_data_dir):
    _evaluate_in_subprocess(dense_model, tmp_path, case, tiny_data_dir)


@pytest.mark.parametrize("case", ["spacy_model uninstalled"])
def test_serve_refuses_a_damaged_model_at_start_up(dense_model, tmp_path, case):
    """A model that could only fail per request never starts serving."""
    change, words = DIET_CASES[case]
    folder = damaged(dense_model, tmp_path, change)
    done = run_cli("serve", "--model", str(folder), "--port", str(free_port()), timeout=120)
    check_refused(done, *words)


def test_saved_files_are_readable_by_other_users(good_model):
    for path in good_model.iterdir():
        assert stat.S_IMODE(path.stat().st_mode) == 0o644, path
    assert stat.S_IMODE(good_model.stat().st_mode) == 0o755
