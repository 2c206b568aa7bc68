"""The domain language model: Kneser-Ney probabilities, ARPA files pocketsphinx reads, the
pronunciation rules, and the model folder."""

import itertools
import json
import math

import pandas as pd
import pytest

from mmintent.core.errors import DataError, ModelError
from mmintent.speech.lm import (
    DICT_FILE,
    LM_FILE,
    META_FILE,
    LanguageModel,
    LanguageModelSettings,
    build_language_model,
)
from mmintent.speech.ngram import BOS, EOS, UNK, estimate_discounts, fit_kneser_ney
from mmintent.speech.pronunciation import Pronouncer, read_dictionary

SENTENCES = [s.split() for s in (
    "pick up the book", "pick up the red book", "put the book on the shelf",
    "walk to the garbage can", "put the apple in the garbage can", "pick the book up",
    "turn left and walk to the shelf", "pick up the apple")]


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_probabilities_sum_to_one_in_every_context(order):
    model = fit_kneser_ney(SENTENCES, order=order)
    words = [w for w in model.vocabulary]
    contexts = [(), (BOS,), ("the",), ("pick", "up"), ("garbage",), ("up", "the"),
                ("shelf", "zebra")]
    for context in contexts:
        context = tuple(w for w in context if w in words or w == BOS)
        total = sum(model.prob(word, context) for word in words)
        assert total == pytest.approx(1.0, abs=1e-9), (order, context)


def test_kneser_ney_prefers_seen_continuations():
    model = fit_kneser_ney(SENTENCES, order=3)
    assert model.prob("can", ("the", "garbage")) > 0.5
    assert model.prob("can", ("the", "garbage")) > model.prob("shelf", ("the", "garbage"))
    # "can" only ever follows "garbage": a low continuation probability elsewhere
    assert model.prob("can", ("on", "the")) < model.prob("book", ("on", "the"))
    assert model.prob(UNK) > 0


def test_fit_is_order_independent():
    one = fit_kneser_ney(SENTENCES, order=3)
    other = fit_kneser_ney(list(reversed(SENTENCES)), order=3)
    assert one.logprob == other.logprob and one.backoff == other.backoff


def test_discounts_fall_back_on_sparse_counts():
    assert estimate_discounts({1: 10, 2: 5, 3: 3, 4: 2}).one == pytest.approx(
        1 - 2 * (10 / 20) * 5 / 10)
    sparse = estimate_discounts({1: 3})
    assert 0.1 <= sparse.one <= 0.9 and sparse.one == sparse.three_plus


def test_arpa_file_reads_back_in_pocketsphinx(tmp_path):
    pocketsphinx = pytest.importorskip("pocketsphinx")
    model = fit_kneser_ney(SENTENCES, order=3)
    model.write_arpa(tmp_path / "x.lm")
    text = (tmp_path / "x.lm").read_text()
    assert text.startswith("\\data\\\nngram 1=") and text.rstrip().endswith("\\end\\")
    loaded = pocketsphinx.NGramModel.readfile(str(tmp_path / "x.lm"))
    assert loaded.size() == model.order
    # pocketsphinx's own backoff arithmetic (log base 1.0001, newest word first) agrees
    for words in (["pick", "up", "the"], ["the", "garbage", "can"], ["on", "the", "book"]):
        ours = math.log(model.prob(words[-1], words[:-1])) / math.log(1.0001)
        assert loaded.prob(words[::-1]) == pytest.approx(ours, abs=2)


DICTIONARY = {"pick": ["P IH K"], "up": ["AH P"], "the": ["DH AH", "DH IY"], "book": ["B UH K"],
              "trash": ["T R AE SH"], "can": ["K AE N"], "chair": ["CH EH R"],
              "vase": ["V EY S"], "cubbies": ["K AH B IY Z"], "pump": ["P AH M P"],
              "window": ["W IH N D OW"], "windows": ["W IH N D OW Z"], "sill": ["S IH L"],
              "ill": ["IH L"], "cat": ["K AE T"]}


@pytest.mark.parametrize(("word", "source", "phones"), [
    ("the", "dictionary", "DH AH"),
    ("chair's", "possessive", "CH EH R Z"),
    ("vase's", "possessive", "V EY S IH Z"),
    ("cat's", "possessive", "K AE T S"),
    ("books", "plural", "B UH K S"),
    ("cubby", "singular", "K AH B IY"),
    ("pumper", "agent noun", "P AH M P ER"),
    ("trashcan", "compound", "T R AE SH K AE N"),
    ("windowsill", "compound", "W IH N D OW S IH L"),  # window + sill, not windows + ill
])
def test_pronunciation_rules(word, source, phones):
    found = Pronouncer(DICTIONARY).pronounce(word)
    assert found is not None and found.source == source and found.phones[0] == phones


def test_words_no_rule_covers_are_left_out():
    found, missing = Pronouncer(DICTIONARY).pronounce_all(["shefl", "book", "bokk", "up"])
    assert missing == ["bokk", "shefl"] and set(found) == {"book", "up"}


def test_dictionary_file_errors_name_the_line(tmp_path):
    path = tmp_path / "bad.dict"
    path.write_text("book B UH K\nlonely\n")
    with pytest.raises(DataError, match=r"bad.dict line 2"):
        read_dictionary(path)


def test_build_writes_a_loadable_folder(tmp_path):
    pytest.importorskip("pocketsphinx")
    frame = pd.DataFrame({"text": ["Pick up the book.", "Pick up the book.",
                                   "Put it in the trashcan, then turn 180 degrees.",
                                   "Walk to the shefl."]})
    frame.to_parquet(tmp_path / "train.parquet")
    report = build_language_model(tmp_path, tmp_path / "lm")
    meta = json.loads((tmp_path / "lm" / META_FILE).read_text())
    assert meta["source"]["sentences"] == 3  # distinct commands
    assert meta["dropped_words"] == {"shefl": 1}
    assert meta["spelled_by_rule"]["trashcan"]["source"] == "compound"
    dictionary = (tmp_path / "lm" / DICT_FILE).read_text()
    assert "\nhundred " in dictionary and "shefl" not in dictionary
    assert "shefl" in report.summary() and "order 3" in report.summary()
    first = (tmp_path / "lm" / LM_FILE).read_bytes()
    build_language_model(tmp_path / "train.parquet", tmp_path / "lm2",
                         LanguageModelSettings(order=3))
    assert (tmp_path / "lm2" / LM_FILE).read_bytes() == first  # deterministic
    loaded = LanguageModel.load(tmp_path / "lm")
    assert loaded.name == "domain" and loaded.meta["settings"]["order"] == 3


def test_bad_folders_and_sources(tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        LanguageModel.load(tmp_path / "nowhere")
    (tmp_path / "lm").mkdir()
    (tmp_path / "lm" / META_FILE).write_text('{"format": "other"}')
    with pytest.raises(ModelError, match="not a mmintent language model"):
        LanguageModel.load(tmp_path / "lm")
    with pytest.raises(DataError, match="file not found"):
        build_language_model(tmp_path / "none", tmp_path / "out")
    pd.DataFrame({"text": ["...", "!"]}).to_parquet(tmp_path / "empty.parquet")
    with pytest.raises(DataError, match="no command with words"):
        build_language_model(tmp_path / "empty.parquet", tmp_path / "out")
    with pytest.raises(DataError, match="order must be"):
        build_language_model(tmp_path / "empty.parquet", tmp_path / "out",
                             LanguageModelSettings(order=0))


def test_a_damaged_model_file_is_a_model_error(tmp_path):
    pytest.importorskip("pocketsphinx")
    from mmintent.speech.recognizer import Recognizer

    pd.DataFrame({"text": ["pick up the book", "put the book down"]}).to_parquet(
        tmp_path / "train.parquet")
    build_language_model(tmp_path, tmp_path / "lm")
    (tmp_path / "lm" / LM_FILE).write_text("not an ARPA file\n")
    with pytest.raises(ModelError, match="cannot be loaded by pocketsphinx"):
        Recognizer(LanguageModel.load(tmp_path / "lm"))
