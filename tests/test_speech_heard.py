"""Training on what the recogniser hears: train commands spoken and decoded (hear-train), and
their transcripts replacing the texts in training (training.augment_heard)."""

import json

import numpy as np
import pandas as pd
import pytest
from speech_model import needs_speech

from mmintent.cli import main
from mmintent.core.errors import DataError
from mmintent.speech.heard import (HEARD_FILE, TRAIN_RATES, TRAIN_VOICES, HearSettings,
                                   hear_train, plan, read_heard)
from mmintent.speech.testset import RATES as TEST_RATES
from mmintent.speech.testset import VOICES as TEST_VOICES
from mmintent.speech.text import spoken_form
from mmintent.training.augmentation import augment_rows
from mmintent.training.config import TrainConfig
from mmintent.training.training import train


def test_the_plan_is_seeded_by_content_and_uses_no_test_voice(tiny_frames):
    texts = list(dict.fromkeys(tiny_frames["train"]["text"]))
    settings = HearSettings(commands=10, seed=3)
    items = plan(texts, settings)
    assert len(items) == 10 and len({i["text"] for i in items}) == 10
    assert plan(texts[::-1], settings) == items  # by the hash, not the file's order
    assert plan(texts, HearSettings(commands=10, seed=4)) != items
    assert {i["voice"] for i in items} <= set(TRAIN_VOICES)
    assert not set(TRAIN_VOICES) & set(TEST_VOICES)
    assert not set(TRAIN_RATES) & set(TEST_RATES)
    assert {i["fold"] for i in items} <= {0, 1}
    with pytest.raises(DataError, match="distinct train commands"):
        plan(texts, HearSettings(commands=10_000))


@needs_speech
def test_hear_train_writes_transcripts_resumes_and_never_overwrites(tiny_data_dir, tmp_path):
    out = tmp_path / HEARD_FILE
    settings = HearSettings(commands=3, seed=0)
    report = hear_train(tiny_data_dir, settings, out=out)
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert report.commands == 3 and len(lines) == 3 and report.resumed == 0
    for line in lines:
        assert line["voice"] in TRAIN_VOICES
        # a synthetic command is short and plain: the recogniser hears most of its words
        heard, said = set(line["heard"].split()), set(spoken_form(line["text"]).split())
        assert len(heard & said) >= len(said) / 2, line
    meta = json.loads((tmp_path / "heard.json").read_text())
    assert meta["settings"]["commands"] == 3 and meta["settings"]["decoder"]["warps"] == [1.0]
    assert not (tmp_path / "heard.jsonl.partial").exists()

    with pytest.raises(DataError, match="exists; pass --force"):
        hear_train(tiny_data_dir, settings, out=out)

    # a run stopped half way: what it finished is kept and not decoded again
    partial = tmp_path / "again" / "heard.jsonl.partial"
    partial.parent.mkdir()
    partial.write_text(json.dumps(lines[0]) + "\n" + '{"text": "torn')
    again = hear_train(tiny_data_dir, settings, out=partial.parent / HEARD_FILE)
    assert again.resumed == 1
    assert (partial.parent / HEARD_FILE).read_text() == out.read_text()  # deterministic


def test_cli_errors_name_the_problem(tmp_path, capsys):
    assert main(["hear-train", "--data", str(tmp_path / "none"), "--quiet"]) == 2
    assert "train.parquet: file not found" in capsys.readouterr().err


def test_read_heard_checks_every_line(tmp_path):
    path = tmp_path / HEARD_FILE
    path.write_text('{"text": "Pick up the mug.", "heard": "pick up the mud"}\n'
                    '{"text": "Go left.", "heard": ""}\n')
    assert read_heard(path) == {"Pick up the mug.": "pick up the mud"}  # no word: not used
    path.write_text('{"text": "Pick up the mug."}\n')
    with pytest.raises(DataError, match="line 1: expected a JSON object with text and heard"):
        read_heard(path)
    with pytest.raises(DataError, match="hear-train --data"):
        read_heard(tmp_path / "missing.jsonl")


def test_heard_transcripts_replace_their_texts_and_take_no_other_variant(tiny_frames):
    frame = tiny_frames["train"]
    texts, features = list(frame["text"]), np.stack(frame["features"])
    unique = list(dict.fromkeys(texts))
    heard = {text: f"heard {i}" for i, text in enumerate(unique[:6])}
    config = TrainConfig(augment_heard=1.0, augment_text_share=1.0)
    result = augment_rows(texts, features, None, config, seed=0, heard=heard)
    assert result.texts_heard == 6
    for before, after in zip(texts, result.texts):
        if before in heard:
            assert after == heard[before]
        else:
            assert after != before and not after.startswith("heard ")
    # without heard transcripts, every other text gets the variant it had before
    plain = augment_rows(texts, features, None, TrainConfig(augment_text_share=1.0), seed=0)
    assert [a for t, a in zip(texts, result.texts) if t not in heard] == \
        [a for t, a in zip(texts, plain.texts) if t not in heard]
    half = augment_rows(texts, features, None, TrainConfig(augment_heard=0.5), seed=0,
                        heard=heard)
    assert 0 < half.texts_heard < 6


def test_training_with_heard_needs_the_file_and_records_it(tiny_data_dir, tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    for split in ("train", "valid", "test"):
        (data / f"{split}.parquet").write_bytes((tiny_data_dir / f"{split}.parquet").read_bytes())
    with pytest.raises(DataError, match="heard.jsonl: cannot read.*hear-train"):
        train("mlp", data, tmp_path / "m0", epochs=1, progress=False,
              overrides={"training": {"augment_heard": 1.0}})
    texts = list(dict.fromkeys(pd.read_parquet(data / "train.parquet")["text"]))
    (data / HEARD_FILE).write_text("".join(
        json.dumps({"text": t, "heard": spoken_form(t)}) + "\n" for t in texts[:4]))
    train("mlp", data, tmp_path / "m1", epochs=1, progress=False,
          overrides={"training": {"augment_heard": 1.0}})
    training = json.loads((tmp_path / "m1" / "config.json").read_text())["training"]
    assert training["augment_heard"] == 1.0 and training["heard_texts"] == 4
    assert len(training["heard_file_sha256"]) == 64
