"""The ``stop`` rule: "stop", "wait" and every way of saying them, before any model runs.

A stop is the one answer that must never be missed, so it is a rule, not a learned class: a
lexicon of phrases (``resources/stop_phrases.txt``) matched as whole words anywhere in the
command. A rule cannot be talked out of a stop by the rest of the sentence ("put the cup on
the table, no wait"), needs no confidence threshold, does not depend on which model is loaded
or how it was trained, and its misses and false stops can be read off the lexicon and fixed
one line at a time. Its cost is false stops on commands that use a stop word in another
sense; those are measured on the in-scope test split (``mmintent evaluate``) and the lexicon
keeps out bare words that are everyday parts of commands.

Matching runs on ``normalize(text)``, the form a speech recogniser gives (lower case, no
punctuation), so a typed "STOP!", "Wait..." or "don't move" and a recognised "stop",
"wait", "dont move" are the same command.
"""

from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

LEXICON_FILE = "stop_phrases.txt"
_APOSTROPHES = re.compile(r"['\u2018\u2019\u02bc`\u00b4]")
_NOT_WORD = re.compile(r"[^\w]+|_")
_ELONGATED = re.compile(r"([a-z])\1{2,}")  # "stooop" -> "stop", "waaait" -> "wait"
# A "stop" in a route ("walk forward, stop to face the table", "go straight and stop at the
# oven"; ALFRED's navigation instructions say it so in 0.4 % of commands) names where a walk
# ends, not a halt: a stop word followed by one of ROUTE_AFTER, with a word of motion before it
# in the command, is not a stop. Any other stop phrase in the same command still is.
ROUTE_WORDS = frozenset({"stop", "stopping"})
ROUTE_BEFORE = re.compile(
    r"(?<!\w)(?:walk\w*|go|goes|going|went|move\w*|head\w*|turn\w*|step\w*|continu\w*|"
    r"proceed\w*|cross\w*|forward|straight|ahead)(?!\w)")
ROUTE_AFTER = re.compile(
    r"(?:to face|to turn|to look|to the left|to the right|at the|at a|at your|in front|"
    r"in the|in between|between|and face|and turn|and look|by the|by a|next to|near|beside|"
    r"just before|just in front|before|after|when|once you|facing|directly|halfway|"
    r"right in front|right at|right by|right next|\w+ steps?)(?!\w)")


def normalize(text: str) -> str:
    """``text`` as a recogniser would give it: NFKC, lower case, apostrophes dropped
    ("don't" -> "dont"), every other non-word character a space, a letter repeated three or
    more times written once, single spaces.

    >>> normalize("STOP!!  Don't   mooove...")
    'stop dont move'
    """
    text = unicodedata.normalize("NFKC", text).lower()
    text = _APOSTROPHES.sub("", text)
    text = _NOT_WORD.sub(" ", text)
    text = _ELONGATED.sub(r"\1", text)
    return " ".join(text.split())


@dataclass(frozen=True)
class StopRule:
    """A compiled stop lexicon: ``match(text)`` is the first stop phrase in ``text`` or None."""

    phrases: tuple[str, ...]  # matched as whole words anywhere
    whole: tuple[str, ...]  # matched only as the whole (normalized) command

    def __post_init__(self) -> None:
        words = "|".join(re.escape(p) for p in sorted(self.phrases, key=len, reverse=True))
        object.__setattr__(self, "_pattern",
                           re.compile(rf"(?<!\w)(?:{words})(?!\w)") if words else None)

    def match(self, text: str) -> str | None:
        """The first stop phrase in ``text`` (normalized first) that is not part of a route,
        or None."""
        normal = normalize(text)
        if normal in self.whole:
            return normal
        if self._pattern is None:
            return None
        for found in self._pattern.finditer(normal):
            if not _in_route(normal, found):
                return found.group(0)
        return None

    def is_stop(self, text: str) -> bool:
        return self.match(text) is not None


def _in_route(normal: str, found: re.Match) -> bool:
    """Whether the stop word at ``found`` ends a walk: motion before it, a place after it."""
    if found.group(0) not in ROUTE_WORDS:
        return False
    after = normal[found.end():].lstrip()
    return (ROUTE_AFTER.match(after) is not None
            and ROUTE_BEFORE.search(normal, 0, found.start()) is not None)


def parse_lexicon(lines: list[str], source: str) -> StopRule:
    """A ``StopRule`` from lexicon lines ('#' comments, '=' whole-command entries); ValueError
    naming ``source`` and the line for an entry that normalizes to nothing or changes."""
    phrases, whole = [], []
    for number, line in enumerate(lines, 1):
        entry = line.strip()
        if not entry or entry.startswith("#"):
            continue
        exact = entry.startswith("=")
        phrase = entry[1:].strip() if exact else entry
        if not phrase or normalize(phrase) != phrase:
            raise ValueError(f"{source}, line {number}: {entry!r} must be a phrase in "
                             f"normalized form ({normalize(phrase)!r})")
        (whole if exact else phrases).append(phrase)
    return StopRule(tuple(phrases), tuple(whole))


@lru_cache(maxsize=1)
def default_rule() -> StopRule:
    """The rule of the lexicon shipped with the package."""
    text = resources.files("mmintent").joinpath("resources", LEXICON_FILE).read_text("utf-8")
    return parse_lexicon(text.splitlines(), LEXICON_FILE)
