"""Commands as spoken words: the normal form shared by the language model, the references of
the word error rate and the recogniser's output, and the word error rate itself.

A recogniser hears words, not characters: no case, no punctuation, numbers as words. So the
written command "Turn right 180 degrees, then pick up the C++ book." is said as
``turn right one hundred and eighty degrees then pick up the c plus plus book``. The same
function turns the train split's commands into the language model's sentences and the test
commands into the references the transcripts are scored against, so the two never differ in
how they write a word.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

_ONES = ("zero one two three four five six seven eight nine ten eleven twelve thirteen "
         "fourteen fifteen sixteen seventeen eighteen nineteen").split()
_TENS = "_ _ twenty thirty forty fifty sixty seventy eighty ninety".split()
_ORDINALS = {"one": "first", "two": "second", "three": "third", "five": "fifth",
             "eight": "eighth", "nine": "ninth", "twelve": "twelfth"}

# a word: letters or digits, with inner apostrophes ("that's", "cd's"); an ordinal ("4th")
_TOKEN = re.compile(r"\d+(?:st|nd|rd|th)\b|[a-z0-9]+(?:'[a-z]+)*")
_SPLITTERS = re.compile(r"[-_/]")  # "coffee-table", "left/right" are two words when said


def number_words(number: int) -> list[str]:
    """A cardinal as said in English, 0 to 999,999: 180 -> one hundred and eighty."""
    if not 0 <= number < 1_000_000:
        raise ValueError(f"number_words covers 0..999999, got {number}")
    if number < 20:
        return [_ONES[number]]
    if number < 100:
        tens, ones = divmod(number, 10)
        return [_TENS[tens]] + ([_ONES[ones]] if ones else [])
    if number < 1000:
        hundreds, rest = divmod(number, 100)
        return [_ONES[hundreds], "hundred"] + (["and", *number_words(rest)] if rest else [])
    thousands, rest = divmod(number, 1000)
    tail = [] if not rest else (["and"] if rest < 100 else []) + number_words(rest)
    return [*number_words(thousands), "thousand", *tail]


def ordinal_words(number: int) -> list[str]:
    """An ordinal as said: 4 -> fourth, 21 -> twenty first."""
    words = number_words(number)
    last = words[-1]
    if last in _ORDINALS:
        words[-1] = _ORDINALS[last]
    elif last.endswith("y"):
        words[-1] = last[:-1] + "ieth"
    else:
        words[-1] = last + "th"
    return words


def _token_words(token: str) -> list[str]:
    if token[0].isdigit():
        digits = re.match(r"\d+", token).group()
        if len(digits) > 6:  # a serial number: said digit by digit
            return [_ONES[int(d)] for d in digits]
        return ordinal_words(int(digits)) if len(digits) < len(token) else number_words(
            int(digits))
    return [token]


def spoken_words(text: str) -> list[str]:
    """The words of ``text`` as a recogniser would write them: lower case, no punctuation,
    digits as number words ("4th" -> "fourth"), "+" as "plus", hyphenated and slashed words
    split."""
    text = _SPLITTERS.sub(" ", text.lower().replace("+", " plus ").replace("&", " and "))
    text = text.replace("\u2019", "'")
    words: list[str] = []
    for token in _TOKEN.findall(text):
        words.extend(_token_words(token))
    return words


def spoken_form(text: str) -> str:
    """``spoken_words`` joined by single spaces."""
    return " ".join(spoken_words(text))


@dataclass(frozen=True)
class WordErrors:
    """Word errors of hypotheses against references, summed (a corpus-level WER)."""

    substitutions: int
    deletions: int
    insertions: int
    reference_words: int

    @property
    def errors(self) -> int:
        return self.substitutions + self.deletions + self.insertions

    @property
    def rate(self) -> float:
        """(S + D + I) / N; 0 for an empty reference with no insertions."""
        if self.reference_words == 0:
            return 0.0 if self.errors == 0 else float("inf")
        return self.errors / self.reference_words

    def __add__(self, other: WordErrors) -> WordErrors:
        return WordErrors(self.substitutions + other.substitutions,
                          self.deletions + other.deletions,
                          self.insertions + other.insertions,
                          self.reference_words + other.reference_words)


NO_ERRORS = WordErrors(0, 0, 0, 0)


def word_errors(reference: Sequence[str], hypothesis: Sequence[str]) -> WordErrors:
    """The minimum-edit alignment (Levenshtein over words, all edits cost 1) of ``hypothesis``
    to ``reference``, counted as substitutions, deletions and insertions. Among alignments of
    equal cost, substitutions are preferred over a deletion plus an insertion, as in NIST's
    sclite."""
    n, m = len(reference), len(hypothesis)
    # cost[i][j]: (edits, substitutions, deletions, insertions) for reference[:i], hypothesis[:j]
    previous = [(j, 0, 0, j) for j in range(m + 1)]
    for i in range(1, n + 1):
        current = [(i, 0, i, 0)]
        for j in range(1, m + 1):
            if reference[i - 1] == hypothesis[j - 1]:
                best = previous[j - 1]
            else:
                e, s, d, ins = previous[j - 1]
                best = (e + 1, s + 1, d, ins)
            e, s, d, ins = previous[j]  # delete reference[i - 1]
            if e + 1 < best[0]:
                best = (e + 1, s, d + 1, ins)
            e, s, d, ins = current[j - 1]  # insert hypothesis[j - 1]
            if e + 1 < best[0]:
                best = (e + 1, s, d, ins + 1)
            current.append(best)
        previous = current
    _, s, d, ins = previous[m]
    return WordErrors(s, d, ins, n)
