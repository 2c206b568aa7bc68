"""The detector's bigram vocabulary: bounded by ``bigram_min_count`` and, without
``bigrams_of_copies``, counted over the texts as they are, not their copies; detector folders
written before these settings still load and score as they did."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from mmintent.core.errors import ModelError
from mmintent.scope.detector import (
    DETECTOR_FILE, DetectorConfig, OutOfScopeDetector, word_bigrams,
)
from mmintent.scope.detector_training import fit_detector, select_bigrams

IN_SCOPE = ["put the book on the desk", "pick up the pen", "put the cd on the shelf",
            "place the pencil on the desk", "put the mug in the sink", "take the watch",
            "put the book on the shelf", "pick up the book"]
OUT = ["slice the tomato", "put two books on the desk", "heat the mug in the microwave",
       "slice the bread", "what time is it", "put two pens on the shelf"]
# copies, as object substitution and spoken copies add them: bigrams of their own ("the
# laptop", "the kettle") that no original text has
COPIES = ["put the laptop on the desk", "pick up the laptop", "put the laptop on the shelf",
          "slice the kettle", "heat the kettle in the microwave", "slice the kettle now"]


def _fit(config: DetectorConfig, with_copies: bool = True):
    texts = IN_SCOPE + OUT + (COPIES if with_copies else [])
    labels = np.r_[np.zeros(len(IN_SCOPE)), np.ones(len(OUT)),
                   [0, 0, 0, 1, 1, 1][:len(COPIES) if with_copies else 0]]
    copies = np.arange(len(texts)) >= len(IN_SCOPE) + len(OUT)
    groups = np.where(labels == 1, 0, -1)
    detector, _ = fit_detector(texts, labels, np.ones(len(texts)), None, texts, labels, groups,
                               None, config, copies=copies)
    return detector, texts


def _counted(texts: list[str]) -> Counter:
    counts: Counter = Counter()
    for text in set(texts):
        counts.update(word_bigrams(text))
    return counts


@pytest.mark.parametrize("bound", [1, 2, 3])
def test_only_bigrams_of_enough_texts_get_an_id(bound):
    config = DetectorConfig(hidden=4, epochs=1, min_count=1, bigram_min_count=bound,
                            bigrams_of_copies=True)
    detector, texts = _fit(config)
    counts = _counted(texts)
    assert detector.bigrams_ == sorted(b for b, n in counts.items() if n >= bound)
    assert all(counts[b] >= bound for b in detector.bigrams_)
    assert "put the" in detector.bigrams_
    assert ("the laptop" in detector.bigrams_) == (bound <= 3)  # in 3 of the copies
    assert detector.params["table"].shape[0] == detector.num_features


def test_bigrams_are_counted_over_the_texts_not_their_copies():
    config = DetectorConfig(hidden=4, epochs=1, min_count=1, bigram_min_count=2,
                            bigrams_of_copies=False)
    detector, texts = _fit(config)
    originals = IN_SCOPE + OUT
    counts = _counted(originals)
    assert detector.bigrams_ == sorted(b for b, n in counts.items() if n >= 2)
    assert "the laptop" not in detector.bigrams_ and "the kettle" not in detector.bigrams_
    assert "the laptop" in select_bigrams(texts, DetectorConfig(bigrams_of_copies=True),
                                          np.arange(len(texts)) >= len(originals))
    # a copy still reads the bigrams the texts gave ids ("on the", "put the")
    ids = detector._bigram_ids("put the laptop on the desk")
    assert len(ids) == 3  # "put the", "on the", "the desk"; not "the laptop", "laptop on"
    # the vocabulary (and so the table) is smaller than with the copies' bigrams
    with_copies, _ = _fit(DetectorConfig(hidden=4, epochs=1, min_count=1, bigram_min_count=2,
                                         bigrams_of_copies=True))
    assert len(detector.bigrams_) < len(with_copies.bigrams_)
    assert detector.params["table"].shape[0] < with_copies.params["table"].shape[0]


def test_the_defaults_count_over_the_texts_only():
    config = DetectorConfig()
    assert not config.bigrams_of_copies and config.bigram_min_count >= 2


def test_a_folder_from_before_the_settings_loads_as_it_was(tmp_path):
    """Detector files written before ``bigram_min_count`` and ``bigrams_of_copies`` existed
    counted bigrams like every n-gram (``min_count``, over all texts): they load with those
    values, with the bigram list they hold, and score as they did."""
    config = DetectorConfig(hidden=4, epochs=1, min_count=3, bigram_min_count=3,
                            bigrams_of_copies=True)
    detector, texts = _fit(config)
    detector.save(tmp_path)
    path = tmp_path / DETECTOR_FILE
    content = json.loads(path.read_text())
    del content["config"]["bigram_min_count"], content["config"]["bigrams_of_copies"]
    path.write_text(json.dumps(content))
    again = OutOfScopeDetector.load(tmp_path)
    assert again.config.bigram_min_count == 3 and again.config.bigrams_of_copies
    assert again.bigrams_ == detector.bigrams_
    np.testing.assert_array_equal(again.score(texts), detector.score(texts))


def test_bad_settings_are_refused(tmp_path):
    for value in (0, 1.5, True):
        with pytest.raises(ModelError, match="bigram_min_count must be a whole number"):
            DetectorConfig(bigram_min_count=value)
    detector, _ = _fit(DetectorConfig(hidden=4, epochs=1, min_count=1))
    detector.save(tmp_path)
    path = tmp_path / DETECTOR_FILE
    content = json.loads(path.read_text())
    content["config"] = ["not", "a", "mapping"]
    path.write_text(json.dumps(content))
    with pytest.raises(ModelError, match="out_of_scope.json: malformed"):
        OutOfScopeDetector.load(tmp_path)
