"""Pronunciations for the domain language model's words, without a grapheme-to-phoneme model.

The recogniser can only hear words its pronunciation dictionary spells in phones. The CMU
dictionary that pocketsphinx ships covers almost every word of the commands; the rest are
compounds written as one word ("trashcan", "windowsill", "leftmost"), possessives of known
words ("chair's") and typos ("shefl", "bathtu"). The first two are spelled from their known
parts by exact rules; typos, and anything else no rule covers, are left out of the language
model (counted as ``<unk>``) rather than given a guessed pronunciation: a guess would teach
the recogniser to write a misspelling, and a statistical g2p model is one more download for a
few dozen rare words. The rules: a possessive or plural -s of a known word (said IH Z, S or
Z by its last phone), the singular of a known plural ("cubby" from "cubbies"), an agent noun
in -er of a known verb ("pumper"), and a compound of two known words of 3+ letters each,
split as evenly as possible ("window sill", not "windows ill").
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from mmintent.core.errors import DataError

# phones after which the English -s suffix is said "IH Z" (bus's), "S" (cat's), else "Z"
_SIBILANTS = {"S", "Z", "SH", "ZH", "CH", "JH"}
_VOICELESS = {"P", "T", "K", "F", "TH", "HH"}
MIN_PART_LETTERS = 3  # each part of a compound has 3+ letters, so no "er"/"a"-style splits
_VARIANT = re.compile(r"\(\d+\)$")


def cmu_dictionary_path() -> Path:
    """The CMU pronouncing dictionary in pocketsphinx's wheel (no download)."""
    from pocketsphinx import get_model_path

    return Path(get_model_path("en-us")) / "cmudict-en-us.dict"


def read_dictionary(path: str | Path) -> dict[str, list[str]]:
    """A Sphinx dictionary file (``word PH ON ES``, variants as ``word(2) ...``) as word ->
    its pronunciations in file order."""
    path = Path(path)
    entries: dict[str, list[str]] = {}
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as fault:
        raise DataError(f"pronunciation dictionary {path}: cannot read ({fault})") from None
    for number, line in enumerate(lines, 1):
        parts = line.split()
        if not parts or line.startswith(";;;"):
            continue
        if len(parts) < 2:
            raise DataError(f"pronunciation dictionary {path} line {number}: a word without "
                            f"phones ({line!r})")
        word = _VARIANT.sub("", parts[0])
        phones = " ".join(p for p in parts[1:] if not p.startswith("#"))
        entries.setdefault(word, []).append(phones)
    return entries


def _suffix_s(phones: str) -> str:
    last = phones.split()[-1]
    if last in _SIBILANTS:
        return f"{phones} IH Z"
    return f"{phones} {'S' if last in _VOICELESS else 'Z'}"


@dataclass(frozen=True)
class Pronunciation:
    """How one word is said, and where that came from."""

    word: str
    phones: tuple[str, ...]  # one or more pronunciations, each "PH ON ES"
    source: str  # "dictionary", "possessive", "plural", "singular", "agent noun", "compound"
    parts: tuple[str, ...] = ()  # the known words it was built from (not for "dictionary")


class Pronouncer:
    """Finds pronunciations in a dictionary, with the exact fallbacks of the module doc."""

    def __init__(self, dictionary: dict[str, list[str]]) -> None:
        self.dictionary = dictionary

    def _simple(self, word: str) -> Pronunciation | None:
        """The word from the dictionary, or from one dictionary word and a suffix rule."""
        known = self.dictionary
        if word in known:
            return Pronunciation(word, tuple(known[word]), "dictionary")
        for suffix, source, shortest in (("'s", "possessive", 1), ("s'", "possessive", 1),
                                         ("s", "plural", MIN_PART_LETTERS)):
            base = word[: -len(suffix)]
            if word.endswith(suffix) and len(base) >= shortest and base in known:
                return Pronunciation(word, (_suffix_s(known[base][0]),), source, (base,))
        # the singular of a listed plural ("cubbies" -> "cubby"): its phones without the -s
        for plural in (word + "s", word[:-1] + "ies" if word.endswith("y") else ""):
            phones = known.get(plural, [""])[0].split()
            if len(word) >= MIN_PART_LETTERS and len(phones) > 1 and phones[-1] in ("S", "Z"):
                return Pronunciation(word, (" ".join(phones[:-1]),), "singular", (plural,))
        # the agent noun of a listed verb ("pumper" -> "pump" + ER)
        base = word[:-2]
        if word.endswith("er") and len(base) >= MIN_PART_LETTERS and base in known:
            return Pronunciation(word, (f"{known[base][0]} ER",), "agent noun", (base,))
        return None

    def pronounce(self, word: str) -> Pronunciation | None:
        """The word's pronunciation, or None when no rule covers it."""
        found = self._simple(word)
        if found is not None:
            return found
        splits = []
        for cut in range(MIN_PART_LETTERS, len(word) - MIN_PART_LETTERS + 1):
            head, tail = word[:cut], word[cut:]
            if "'" in head:
                continue
            first, second = self._simple(head), self._simple(tail)
            if first is not None and second is not None:
                splits.append((min(cut, len(word) - cut), first, second))
        if not splits:
            return None
        # the most even split: "window sill" rather than "windows ill"
        _, first, second = max(splits, key=lambda split: split[0])
        return Pronunciation(word, (f"{first.phones[0]} {second.phones[0]}",), "compound",
                             (first.word, second.word))

    def pronounce_all(self, words: Iterable[str]
                      ) -> tuple[dict[str, Pronunciation], list[str]]:
        """(word -> pronunciation for the words some rule covers, the others sorted)."""
        found: dict[str, Pronunciation] = {}
        missing: list[str] = []
        for word in sorted(set(words)):
            pronunciation = self.pronounce(word)
            if pronunciation is None:
                missing.append(word)
            else:
                found[word] = pronunciation
        return found, missing


def write_dictionary(pronunciations: dict[str, Pronunciation], path: str | Path) -> None:
    """A Sphinx dictionary file of these words, sorted, variants as ``word(2)``."""
    lines = []
    for word in sorted(pronunciations):
        for index, phones in enumerate(pronunciations[word].phones):
            lines.append(f"{word if index == 0 else f'{word}({index + 1})'} {phones}")
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
