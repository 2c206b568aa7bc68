"""The spoken-forms lexicon that training-time augmentation draws from: how people say each
instruction to a robot at home, what joins and opens a command, and the verbs a spoken
re-wording of an ALFRED text may use (``data/resources/spoken_forms.json``, documented in
its ``about`` field and in docs/robustness.md).

``spoken_forms()`` reads the packaged file once; ``read_spoken_forms(path)`` reads and
validates any file of the same shape, with a DataError naming the file, the field and what
was expected.
"""

from __future__ import annotations

import re
import string
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from mmintent.core.errors import DataError
from mmintent.core.jsonfiles import parse_json, read_json

FORMS_FILE = "spoken_forms.json"
SEGMENTS = ("G1", "P", "G2", "U", "H")
# The object words each instruction's forms may name: {t} target, {r} receptacle, {p} the
# place the agent goes to first.
PLACEHOLDERS = {"G1": {"p"}, "P": {"t"}, "G2": {"t", "r"}, "U": {"t", "r"}, "H": {"t", "r"}}
_FIELDS = ("about", "short_forms", "common_share", "connectors", "first_step_openings", "openings",
           "closings", "opening_share", "closing_share", "target_determiners",
           "unsaid_carry_share", "verb_alternatives", "requests")
_SPOKEN = re.compile(r"^[a-z0-9]+(?:'[a-z]+)?(?: [a-z0-9]+(?:'[a-z]+)?)*$")  # recogniser form


@dataclass(frozen=True)
class SpokenForms:
    """The lexicon's content (see the file's ``about``)."""

    common_forms: dict[str, tuple[str, ...]]  # segment -> the plain forms, with {t} / {r} / {p}
    more_forms: dict[str, tuple[str, ...]]  # segment -> the other everyday forms
    common_share: float  # how often a form is drawn from the common ones
    connectors: tuple[str, ...]  # "" joins two instructions with nothing
    first_step_openings: tuple[str, ...]
    openings: tuple[str, ...]
    closings: tuple[str, ...]
    opening_share: float
    closing_share: float
    target_determiners: tuple[str, ...]
    unsaid_carry_share: float
    # (regular expression of the verbs, alternatives), whole words
    verb_alternatives: tuple[tuple[str, tuple[str, ...]], ...]
    # whole tasks said as a request for the target ("give me the {t}"): read by the
    # out-of-scope detector's spoken copies only (mmintent.scope.spoken_copies), not by
    # DIET-M's augmentation, whose training they leave as it is
    requests: tuple[str, ...]

    @property
    def short_forms(self) -> dict[str, tuple[str, ...]]:
        """Every form of each segment, the common ones first."""
        return {s: self.common_forms[s] + self.more_forms[s] for s in self.common_forms}


def _phrases(value: Any, field: str, name: str, empty_ok: bool = False,
             placeholders: set[str] | None = None) -> tuple[str, ...]:
    """A non-empty list of distinct phrases in recogniser form (lower case, words separated
    by single spaces, no punctuation but apostrophes inside words); ``placeholders``: the
    {names} a phrase may hold."""
    if not isinstance(value, list) or not value:
        raise DataError(f"{name}: {field}: expected a non-empty list of phrases")
    for index, phrase in enumerate(value):
        where = f"{name}: {field}[{index}]"
        if not isinstance(phrase, str):
            raise DataError(f"{where}: expected a phrase (a string), got {phrase!r}")
        if phrase == "" and empty_ok:
            continue
        try:
            named = {n for _, n, _, _ in string.Formatter().parse(phrase) if n is not None}
        except ValueError:
            raise DataError(f"{where}: unbalanced braces in {phrase!r}") from None
        allowed = placeholders or set()
        if named - allowed:
            expected = ", ".join(f"{{{p}}}" for p in sorted(allowed)) or "no placeholders"
            raise DataError(f"{where}: {phrase!r} names {', '.join(sorted(named - allowed))}; "
                            f"expected {expected}")
        if not _SPOKEN.match(phrase.format(**{p: "x" for p in named})):
            raise DataError(f"{where}: {phrase!r} is not in recogniser form (lower-case words "
                            f"separated by single spaces, no punctuation but apostrophes "
                            f"inside words)")
    if len(set(value)) != len(value) and field not in ("connectors", "target_determiners"):
        repeated = next(p for p in value if value.count(p) > 1)
        raise DataError(f"{name}: {field}: {repeated!r} is listed twice")
    return tuple(value)


def _share(value: Any, field: str, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value <= 1:
        raise DataError(f"{name}: {field}: expected a number from 0 to 1, got {value!r}")
    return float(value)


def parse_spoken_forms(content: Any, name: str) -> SpokenForms:
    """The lexicon of the parsed JSON ``content`` of file ``name``; DataError otherwise."""
    if not isinstance(content, dict):
        raise DataError(f"{name}: expected a JSON object with the fields {', '.join(_FIELDS)}")
    missing = [f for f in _FIELDS if f not in content]
    unknown = sorted(set(content) - set(_FIELDS))
    if missing or unknown:
        raise DataError(f"{name}: " + "; ".join(
            ([f"missing field(s) {', '.join(missing)}"] if missing else [])
            + ([f"unknown field(s) {', '.join(unknown)}"] if unknown else []))
            + f" (expected {', '.join(_FIELDS)})")
    forms = content["short_forms"]
    if not isinstance(forms, dict) or set(forms) != set(SEGMENTS):
        got = sorted(forms) if isinstance(forms, dict) else type(forms).__name__
        raise DataError(f"{name}: short_forms: expected the instruction types "
                        f"{', '.join(SEGMENTS)} as keys, got {got}")
    tiers: dict[str, dict[str, tuple[str, ...]]] = {"common": {}, "more": {}}
    for segment in SEGMENTS:
        entry = forms[segment]
        if not isinstance(entry, dict) or set(entry) != set(tiers):
            raise DataError(f"{name}: short_forms.{segment}: expected an object with the "
                            "fields common and more (lists of forms)")
        for tier in tiers:
            tiers[tier][segment] = _phrases(entry[tier], f"short_forms.{segment}.{tier}", name,
                                            placeholders=PLACEHOLDERS[segment])
        both = set(tiers["common"][segment]) & set(tiers["more"][segment])
        if both:
            raise DataError(f"{name}: short_forms.{segment}: {sorted(both)[0]!r} is both a "
                            "common and a more form")
    alternatives = content["verb_alternatives"]
    if not isinstance(alternatives, list) or not alternatives:
        raise DataError(f"{name}: verb_alternatives: expected a non-empty list of "
                        "{\"verbs\": [...], \"say\": [...]} objects")
    verbs = []
    for index, entry in enumerate(alternatives):
        field = f"verb_alternatives[{index}]"
        if not isinstance(entry, dict) or set(entry) != {"verbs", "say"}:
            raise DataError(f"{name}: {field}: expected an object with the fields verbs and say")
        matched = _phrases(entry["verbs"], f"{field}.verbs", name)
        longest_first = sorted(matched, key=len, reverse=True)  # "pick up" before "pick"
        verbs.append(("|".join(re.escape(v) for v in longest_first),
                      _phrases(entry["say"], f"{field}.say", name)))
    connectors = _phrases(content["connectors"], "connectors", name, empty_ok=True)
    if not any(connectors):
        raise DataError(f"{name}: connectors: expected at least one word besides ''")
    return SpokenForms(
        tiers["common"], tiers["more"], _share(content["common_share"], "common_share", name),
        connectors,
        _phrases(content["first_step_openings"], "first_step_openings", name),
        _phrases(content["openings"], "openings", name),
        _phrases(content["closings"], "closings", name),
        _share(content["opening_share"], "opening_share", name),
        _share(content["closing_share"], "closing_share", name),
        _phrases(content["target_determiners"], "target_determiners", name),
        _share(content["unsaid_carry_share"], "unsaid_carry_share", name), tuple(verbs),
        _phrases(content["requests"], "requests", name, placeholders={"t"}))


def read_spoken_forms(path: Path) -> SpokenForms:
    """The lexicon of the JSON file ``path``; DataError naming the file and the field."""
    return parse_spoken_forms(read_json(path, "spoken forms"), str(path))


@lru_cache(maxsize=1)
def spoken_forms() -> SpokenForms:
    """The packaged lexicon (read once)."""
    source = resources.files("mmintent.data") / "resources" / FORMS_FILE
    return parse_spoken_forms(parse_json(source.read_text("utf-8")),
                              f"mmintent/data/resources/{FORMS_FILE}")
