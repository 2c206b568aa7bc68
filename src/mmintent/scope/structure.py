"""What a command does with objects, as a few sentence-level tokens for the out-of-scope detector.

The 16 intents move one object at a time into or onto a fixed place. Two task shapes break
that while reading like an in-scope command, one word apart from one: two objects moved ("put
two keys on the table", "move both candles to the shelf", "put the salt and the pepper on the
rack") and an object carried in a receptacle that is itself carried ("put a pencil in a mug and
put the mug on the desk", "place a bowl holding a knife on the counter"). Words and bigrams
carry them only for the names seen beside them in training; these tokens carry the shape
whatever the objects are called, from the object names table (``mmintent.data.object_names``):

- ``objects:2`` / ``objects:3+``: distinct pickupable objects named (types, not words: "mug"
  said twice is one object);
- ``carried-receptacle``: a pickupable receptacle (bowl, mug, cup, plate, pan, pot, box) named
  after another pickupable object, or a pickupable object named after "with", "holding",
  "containing" that follows a pickupable receptacle;
- ``count-object``: a count ("two", "both", "pair", "2", "couple", "all", "three", ...)
  within two tokens before a pickupable object, or "both" / "pair" anywhere;
- ``objects-and``: two pickupable objects joined by "and" or "," ("the salt and pepper").

Each is present or not (weight 1 in the detector's bag, not 1 / tokens). Finding the mentions
costs about 65 microseconds a command.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import pairwise

from mmintent.data.object_names import (
    MOVABLE_RECEPTACLES, PICKUPABLE, ObjectNames, default_names, token_spans,
)

STRUCTURE_TOKENS = ("objects:2", "objects:3+", "carried-receptacle", "count-object",
                    "objects-and")

COUNTS = frozenset(("two", "2", "both", "pair", "pairs", "couple", "three", "3", "four", "4",
                    "several", "all", "multiple"))
ANYWHERE = frozenset(("both", "pair", "pairs"))
HOLDING = frozenset(("with", "holding", "containing"))
JOINS = frozenset(("and", ",", "&"))


def structure_tokens(text: str, names: ObjectNames | None = None) -> list[str]:
    """The tokens of ``STRUCTURE_TOKENS`` that ``text`` has, in that order."""
    names = names or default_names()
    tokens = [t for t, _, _ in token_spans(text)]
    mentions = [m for m in names.find(text) if _pickupable(m.types)]
    found = set()
    distinct = {m.types for m in mentions}
    if len(distinct) == 2:
        found.add("objects:2")
    elif len(distinct) > 2:
        found.add("objects:3+")
    for before, after in pairwise(mentions):
        if before.types == after.types:
            continue
        if _receptacle(after.types) or (
                _receptacle(before.types)
                and HOLDING & set(tokens[before.token_end:after.token_start])):
            found.add("carried-receptacle")
        between = tokens[before.token_end:after.token_start]
        if between and between[0] in JOINS and len(between) <= 3:
            found.add("objects-and")
    if ANYWHERE & set(tokens) or any(
            COUNTS & set(tokens[max(m.token_start - 2, 0):m.token_start]) for m in mentions):
        found.add("count-object")
    return [token for token in STRUCTURE_TOKENS if token in found]


@lru_cache(maxsize=4096)
def _pickupable(types: tuple[str, ...]) -> bool:
    return any(t in PICKUPABLE for t in types)


@lru_cache(maxsize=4096)
def _receptacle(types: tuple[str, ...]) -> bool:
    return any(t in MOVABLE_RECEPTACLES for t in types)
