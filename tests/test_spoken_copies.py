"""The out-of-scope detector's spoken copies: in-scope texts as DIET-M's augmentation speaks
them, out-of-scope texts in recogniser form, each copy with its share of the weight."""

import re

import numpy as np
import pandas as pd
import pytest

from mmintent.core.errors import ModelError
from mmintent.data.perturbations import recogniser_form
from mmintent.scope.detector import DetectorConfig
from mmintent.scope.spoken_copies import REQUEST_SHARE, with_spoken_copies
from mmintent.training.augmentation import object_words
from mmintent.training.spoken_forms import spoken_forms

IN_SCOPE = ["Pick up the book on the table.", "Walk to the desk. Put the pen in the drawer."]
OUT_OF_SCOPE = ["Heat the apple in the microwave.", "what time is it"]


def _copies(share=0.5, seed=0):
    texts = IN_SCOPE + OUT_OF_SCOPE
    labels = np.array([0, 0, 1, 1])
    weights = np.array([0.25, 0.25, 0.3, 0.2])
    train = pd.DataFrame({"text": IN_SCOPE, "command": ["P", "G2U"],
                          "target_type": ["Book", "Pen"], "receptacle_type": ["Desk", "Drawer"]})
    return texts, weights, with_spoken_copies(texts, labels, weights, train, share, seed)


def test_copies_are_spoken_forms_with_their_label_and_share_of_the_weight():
    texts, weights, (out, labels, out_weights) = _copies()
    assert out[:4] == texts
    copies = out[4:]
    assert len(copies) >= 3 and len(set(out)) == len(out)  # new texts only
    for copy in copies:
        assert copy == copy.lower() and "." not in copy  # no capitals, no full stops
    assert recogniser_form(OUT_OF_SCOPE[0]) in copies or any(
        "microwave" in c for c in copies)
    assert abs(out_weights.sum() - weights.sum()) < 1e-12  # the weight is shared, not added
    for i, text in enumerate(texts):
        copied = [j for j in range(4, len(out)) if labels[j] == labels[i]]
        assert copied  # each label keeps copies
    assert list(labels[:4]) == [0, 0, 1, 1]


def test_copies_are_seeded():
    assert _copies(seed=3)[2][0] == _copies(seed=3)[2][0]


@pytest.mark.parametrize("share", [-0.1, 1.0, True, "half"])
def test_the_share_is_checked(share):
    with pytest.raises(ModelError, match="spoken_copies"):
        DetectorConfig(spoken_copies=share)


def test_some_whole_task_copies_are_requests_for_the_target():
    types = ["KeyChain", "RemoteControl", "Book", "CellPhone", "Pen"] * 8
    texts = [f"Put the {t.lower()} number {i} on the table." for i, t in enumerate(types)]
    train = pd.DataFrame({"text": texts, "command": ["H"] * len(texts), "target_type": types,
                          "receptacle_type": ["SideTable"] * len(texts)})
    out, labels, _ = with_spoken_copies(texts, np.zeros(len(texts)), np.ones(len(texts)),
                                        train, 0.5, seed=0)
    copies = out[len(texts):]
    assert len(copies) == len(texts) and not labels.any()
    forms = [r.replace("{t}", "(.+)") for r in spoken_forms().requests]
    requests = [c for c in copies if any(re.fullmatch(f, c) for f in forms)]
    assert 0.5 * REQUEST_SHARE * len(texts) <= len(requests) <= 2 * REQUEST_SHARE * len(texts)
    assert any("give me" in c for c in requests)
    said = [object_words(t) in c for t, c in zip(types, copies) if c in requests]
    assert sum(said) >= len(said) / 2  # a request names its text's target (some words misheard)
