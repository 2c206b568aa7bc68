"""The stop rule: every held-out variant stops, route descriptions and near misses do not."""

from __future__ import annotations

from pathlib import Path

import pytest

from mmintent.scope.stop import default_rule, normalize, parse_lexicon

DATA = Path(__file__).parent / "data"


def _lines(name: str) -> list[str]:
    text = (DATA / name).read_text(encoding="utf-8")
    return [line for line in text.splitlines() if line.strip() and not line.startswith("#")]


def test_held_out_variants_all_stop():
    variants = _lines("stop_variants.txt")
    assert len(variants) >= 50
    missed = [text for text in variants if not default_rule().is_stop(text)]
    assert missed == []


def test_near_misses_do_not_stop():
    stopped = [(t, default_rule().match(t)) for t in _lines("stop_near_misses.txt")
               if default_rule().is_stop(t)]
    assert stopped == []


@pytest.mark.parametrize("text", ["STOP!!", "stop", "Stop.", "s t o p".replace(" ", ""),
                                  "Don't move!", "dont move", "WAIT..."])
def test_typed_and_recognised_forms_agree(text):
    assert default_rule().is_stop(text)
    assert default_rule().match(text) == default_rule().match(normalize(text))


def test_stop_wins_whatever_else_the_command_holds():
    rule = default_rule()
    assert rule.match("pick up the book and put it on the shelf, no wait") == "wait"
    # a route stop does not hide a later real one
    assert rule.match("walk forward, stop to face the sink. stop!") == "stop"
    # without a word of motion before it, "stop at ..." is a stop
    assert rule.match("stop at once") == "stop"


def test_word_boundaries():
    rule = default_rule()
    assert not rule.is_stop("put the apple on the stove top")
    assert not rule.is_stop("waiter")  # a word containing "wait"
    assert rule.is_stop("Stooooop")
    assert not rule.is_stop("is it warm enough for a walk")
    assert rule.is_stop("enough!")  # '=' entries match the whole command only


def test_normalize():
    assert normalize("STOP!!  Don\u2019t   mooove...") == "stop dont move"
    assert normalize("Hold-on") == "hold on"


def test_lexicon_lines_must_be_normalized():
    with pytest.raises(ValueError, match=r"lex.txt, line 2: \"don't\""):
        parse_lexicon(["# comment", "don't"], "lex.txt")
    rule = parse_lexicon(["halt", "=enough"], "lex.txt")
    assert rule.is_stop("HALT") and rule.is_stop("enough") and not rule.is_stop("enough room")
