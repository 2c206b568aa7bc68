"""The spoken-word normal form and the word error rate."""

import pytest

from mmintent.speech.text import (
    NO_ERRORS,
    WordErrors,
    number_words,
    ordinal_words,
    spoken_form,
    word_errors,
)


@pytest.mark.parametrize(("text", "spoken"), [
    ("Pick up the book.", "pick up the book"),
    ("Turn right 180 degrees, then go to the counter!", "turn right one hundred and eighty "
                                                        "degrees then go to the counter"),
    ("Walk to the 4th shelf; it's on the left.", "walk to the fourth shelf it's on the left"),
    ("Pick up the book titled C++ Data Structures.", "pick up the book titled c plus plus data "
                                                     "structures"),
    ("Go to the coffee-table / desk", "go to the coffee table desk"),
    ("Put the book entitled \"Deep Learning\" down", "put the book entitled deep learning down"),
    ("  ", ""),
])
def test_spoken_form(text, spoken):
    assert spoken_form(text) == spoken


def test_numbers():
    assert number_words(0) == ["zero"]
    assert number_words(21) == ["twenty", "one"]
    assert number_words(360) == ["three", "hundred", "and", "sixty"]
    assert number_words(2005) == ["two", "thousand", "and", "five"]
    assert ordinal_words(2) == ["second"]
    assert ordinal_words(20) == ["twentieth"]
    assert ordinal_words(23) == ["twenty", "third"]
    assert ordinal_words(11) == ["eleventh"]
    with pytest.raises(ValueError):
        number_words(-1)


def test_word_errors_counts_each_kind():
    ref = "pick up the red apple".split()
    assert word_errors(ref, ref) == WordErrors(0, 0, 0, 5)
    assert word_errors(ref, "pick up the bed apple".split()) == WordErrors(1, 0, 0, 5)
    assert word_errors(ref, "pick the red apple".split()) == WordErrors(0, 1, 0, 5)
    assert word_errors(ref, "pick up up the red apple".split()) == WordErrors(0, 0, 1, 5)
    assert word_errors(ref, []) == WordErrors(0, 5, 0, 5)
    assert word_errors([], ["up"]) == WordErrors(0, 0, 1, 0)
    # substitution preferred to a deletion plus an insertion
    assert word_errors(["a", "b"], ["a", "c"]).substitutions == 1


def test_word_error_rate_is_corpus_level():
    total = NO_ERRORS + word_errors(["a"], ["b"]) + word_errors(["a", "b", "c"], ["a", "b", "c"])
    assert total.rate == pytest.approx(1 / 4)
    assert NO_ERRORS.rate == 0.0
