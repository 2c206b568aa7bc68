"""The spoken-forms lexicon: read and validated with errors naming the file and the field,
and every form it lists produced by the augmentation."""

from __future__ import annotations

import copy
import json
import re

import numpy as np
import pytest

from mmintent.core.errors import DataError
from mmintent.core.geometry import COMMANDS, command_segments
from mmintent.data.perturbations import recogniser_form
from mmintent.training.augmentation import RowContext, short_variant, spoken_variant
from mmintent.training.spoken_forms import (
    SEGMENTS, parse_spoken_forms, read_spoken_forms, spoken_forms,
)

TEXT = ("Turn right and walk to the stove. Pick up the tea pot on the left side of the stove. "
        "Turn left and walk to the shelf. Put the tea pot on the shelf.")
WORDS = {"t": "tea kettle", "r": "shelf", "p": "stove"}


def _packaged() -> dict:
    from importlib import resources
    return json.loads((resources.files("mmintent.data") / "resources" / "spoken_forms.json")
                      .read_text("utf-8"))


def _said(form: str) -> list[str]:
    """The ways ``form`` comes out: with each determiner in place of "the" before the target."""
    return sorted({form.replace("the {t}", f"{d} {{t}}").format(**WORDS)
                   for d in spoken_forms().target_determiners}, key=len, reverse=True)


def test_the_packaged_lexicon_has_the_ways_people_speak():
    lexicon = spoken_forms()
    everything = " | ".join(p for forms in lexicon.short_forms.values() for p in forms)
    for phrase in ("bring me", "hand me", "pass me", "fetch", "toss", "drop", "stick", "pop",
                   "throw", "chuck", "stash", "hang", "lift", "take it", "put them",
                   "over there", "i need"):
        assert phrase in everything, phrase
    assert "could you please" in lexicon.openings and "i need you to" in lexicon.openings
    assert {"and", "then", ""} <= set(lexicon.connectors)
    assert read_spoken_forms(_write(_packaged())) == lexicon  # a file reads the same


def _write(content, name="forms.json"):
    import tempfile
    from pathlib import Path
    path = Path(tempfile.mkdtemp(prefix="spoken-forms-")) / name
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


@pytest.mark.parametrize("change, message", [
    (lambda c: c.pop("openings"), r"missing field\(s\) openings"),
    (lambda c: c.update(extra=1), r"unknown field\(s\) extra"),
    (lambda c: c["short_forms"].pop("H"), "expected the instruction types G1, P, G2, U, H"),
    (lambda c: c["short_forms"]["P"]["more"].append("grab the {r}"),
     r"short_forms.P.more\[\d+\]: 'grab the \{r\}' names r; expected \{t\}"),
    (lambda c: c["short_forms"]["U"]["common"].append("Put it down."),
     r"short_forms.U.common\[\d+\]: 'Put it down.' is not in recogniser form"),
    (lambda c: c["short_forms"]["G1"]["more"].append("go to the {p"), "unbalanced braces"),
    (lambda c: c["short_forms"]["G2"]["more"].append(c["short_forms"]["G2"]["more"][0]),
     "listed twice"),
    (lambda c: c["short_forms"]["G2"]["more"].append(c["short_forms"]["G2"]["common"][0]),
     "is both a common and a more form"),
    (lambda c: c["short_forms"].update(H=["put the {t} in the {r}"]),
     "short_forms.H: expected an object with the fields common and more"),
    (lambda c: c.update(common_share=-0.1), "common_share: expected a number from 0 to 1"),
    (lambda c: c.update(openings=[]), "openings: expected a non-empty list"),
    (lambda c: c.update(closings=["please", 3]), r"closings\[1\]: expected a phrase"),
    (lambda c: c.update(connectors=["", ""]), "at least one word besides ''"),
    (lambda c: c.update(unsaid_carry_share=1.5), "unsaid_carry_share: expected a number from 0 "
                                                 "to 1, got 1.5"),
    (lambda c: c.update(opening_share=True), "opening_share: expected a number"),
    (lambda c: c["verb_alternatives"].append({"verbs": ["put"]}),
     r"verb_alternatives\[4\]: expected an object with the fields verbs and say"),
    (lambda c: c.pop("requests"), r"missing field\(s\) requests"),
    (lambda c: c["requests"].append("give me the {t} from the {r}"),
     r"requests\[\d+\]: 'give me the \{t\} from the \{r\}' names r; expected \{t\}"),
])
def test_a_bad_lexicon_names_the_field(change, message):
    content = copy.deepcopy(_packaged())
    change(content)
    path = _write(content)
    with pytest.raises(DataError, match=message) as caught:
        read_spoken_forms(path)
    assert str(path) in str(caught.value)


def test_a_file_that_is_not_json_names_its_line():
    with pytest.raises(DataError, match=r"forms.json: invalid JSON at line 2"):
        read_spoken_forms(_write('{"about": "x",\n oops}'))
    with pytest.raises(DataError, match="expected a JSON object"):
        parse_spoken_forms([], "forms.json")


@pytest.mark.parametrize("segment", SEGMENTS)
def test_every_short_form_is_produced(segment):
    lexicon = spoken_forms()
    text = "Walk to the stove." if segment == "G1" else TEXT
    variants = [short_variant(text, RowContext(segment, "tea kettle", "shelf"),
                              np.random.default_rng(seed)) for seed in range(1500)]
    for variant in variants:
        assert variant == recogniser_form(variant)
    for form in lexicon.short_forms[segment]:
        assert any(s in v for v in variants for s in _said(form)), form
    for opening in lexicon.openings:
        assert any(v.startswith(opening + " ") for v in variants), opening
    for closing in lexicon.closings:
        assert any(v.endswith(" " + closing) for v in variants), closing


def test_the_instructions_in_order_and_the_carry_sometimes_unsaid():
    lexicon = spoken_forms()
    for command in COMMANDS:
        segments = command_segments(command)
        unsaid = 0
        for seed in range(300):
            variant = short_variant(TEXT, RowContext(command, "tea kettle", "shelf"),
                                    np.random.default_rng(seed))
            position, found = 0, []
            for segment in segments:
                said = [(variant.find(s, position), s) for form in lexicon.short_forms[segment]
                        for s in _said(form) if variant.find(s, position) >= 0]
                if not said:
                    found.append(None)
                    continue
                start, phrase = min(said, key=lambda x: (x[0], -len(x[1])))
                found.append(segment)
                position = start + len(phrase)
            missing = [s for s, f in zip(segments, found) if f is None]
            assert missing in ([], ["G2"]), (command, variant)
            if missing:
                assert "P" in segments and "U" in segments  # only between a pick-up and a put
                unsaid += 1
        if "PG2U" in command:
            assert unsaid / 300 == pytest.approx(lexicon.unsaid_carry_share, abs=0.1)
        else:
            assert unsaid == 0, command
    first = [short_variant(TEXT, RowContext("PG2U", "mug", "sink"), np.random.default_rng(s))
             for s in range(300)]
    assert any(v.split()[0] == "first" for v in first)
    assert not any(short_variant(TEXT, RowContext("P", "mug", "sink"),
                                 np.random.default_rng(s)).startswith("first ")
                   for s in range(300))


def test_spoken_re_wordings_use_every_verb_alternative():
    lexicon = spoken_forms()
    text = TEXT + " Carry the tea pot to the table."
    variants = [spoken_variant(text, np.random.default_rng(seed)) for seed in range(1500)]
    for pattern, alternatives in lexicon.verb_alternatives:
        assert pattern.split("|")[0] == max(pattern.split("|"), key=len)  # longest first
        for word in alternatives:
            assert any(re.search(rf"\b{word}\b", v) for v in variants), word
