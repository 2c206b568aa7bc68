"""No work is lost: ``--out`` folders are checked before any input is read, nothing of the
user's is overwritten or deleted without ``--force``, and outputs appear whole."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mmintent.core.errors import MmintentError
from mmintent.core.outputs import check_out_dir, replace_folder, partial_folder, write_text_atomic
from mmintent.models.classifier import IntentClassifier
from mmintent.training.training import train

FIXTURE = Path(__file__).parent / "fixtures" / "alfred"


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mmintent", *args], capture_output=True,
                          text=True, timeout=300)


def test_train_never_replaces_a_model_without_force(tiny_data_dir, tmp_path):
    out = tmp_path / "model"
    train("mlp-m", tiny_data_dir, out, epochs=1, progress=False)
    before = (out / "model.safetensors").read_bytes()
    with pytest.raises(MmintentError, match="--force"):
        train("majority", tiny_data_dir, out, progress=False)
    assert (out / "model.safetensors").read_bytes() == before
    assert IntentClassifier.load(out).name == "mlp-m"
    (out / "notes.txt").write_text("mine")
    train("majority", tiny_data_dir, out, progress=False, force=True)
    assert IntentClassifier.load(out).name == "majority"
    assert (out / "notes.txt").read_text() == "mine"  # replaced the model, kept the note


def test_out_is_checked_before_any_input_is_read(tmp_path):
    taken = tmp_path / "taken"
    taken.write_text("a file")
    done = cli("train", "--model", "mlp", "--data", str(tmp_path / "no-such-data"),
               "--out", str(taken))
    assert done.returncode == 2 and "is a file" in done.stderr, done.stderr
    folder = tmp_path / "docs"
    folder.mkdir()
    (folder / "index.md").write_text("the user's docs")
    done = cli("prepare", "--alfred", str(tmp_path / "no-such-alfred"), "--out", str(folder))
    assert done.returncode == 2 and "index.md" in done.stderr and "--force" in done.stderr
    assert "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert (folder / "index.md").read_text() == "the user's docs"


def test_train_epochs_0_is_a_clear_error(tiny_data_dir, tmp_path):
    done = cli("train", "--model", "mlp", "--data", str(tiny_data_dir), "--out",
               str(tmp_path / "m"), "--epochs", "0")
    assert done.returncode == 2, done.stderr
    assert "needs at least 1" in done.stderr and "Traceback" not in done.stderr


def test_prepare_rewrites_its_own_output_but_not_a_foreign_folder(tmp_path):
    from mmintent.data.dataset import prepare

    out = tmp_path / "data"
    prepare(FIXTURE, out, progress=False)
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    prepare(FIXTURE, out, progress=False)  # its own output: rebuilt in place
    assert {p.name: p.read_bytes() for p in out.iterdir()}.keys() == first.keys()
    (out / "my_labels.csv").write_text("mine")
    with pytest.raises(MmintentError, match="my_labels.csv"):
        prepare(FIXTURE, out, progress=False)
    prepare(FIXTURE, out, progress=False, force=True)
    assert (out / "my_labels.csv").read_text() == "mine"
    assert (out / "train.parquet").read_bytes() == first["train.parquet"]


def test_evaluate_out_refuses_foreign_files(tiny_data_dir, tmp_path):
    from mmintent.evaluation.evaluate import evaluate

    model = train("majority", tiny_data_dir, tmp_path / "m", progress=False).model_dir
    out = tmp_path / "eval"
    evaluate(model, tiny_data_dir / "test.parquet", out)
    evaluate(model, tiny_data_dir / "test.parquet", out)  # its own output again
    (out / "summary.xlsx").write_text("mine")
    with pytest.raises(MmintentError, match="summary.xlsx"):
        evaluate(model, tiny_data_dir / "test.parquet", out)
    assert json.loads((out / "metrics.json").read_text())["n_rows"] > 0


def test_atomic_writes_leave_whole_files_and_folders(tmp_path):
    path = tmp_path / "record.json"
    write_text_atomic(path, "{}\n")
    assert path.read_text() == "{}\n" and oct(path.stat().st_mode & 0o777) == "0o644"
    assert [p.name for p in tmp_path.iterdir()] == ["record.json"]
    final = tmp_path / "folder"
    partial = partial_folder(final)
    (partial / "a.txt").write_text("new")
    assert not final.exists()  # nothing at the name until it is whole
    replace_folder(partial, final)
    assert (final / "a.txt").read_text() == "new" and not partial.exists()
    check_out_dir(final, ["a.txt"], "test")  # its own files only: accepted
    with pytest.raises(MmintentError, match="a.txt"):
        check_out_dir(final, [], "test")
