"""The names people give ALFRED's object types, and a finder of their mentions in a text.

The table (``object_names.json`` beside this module, curated by hand against ALFRED's
instructions; see ``docs/object-names.md``) lists, for each object type, its everyday names:
``GarbageCan``: "trash can", "bin", "wastebasket", ... A name may belong to several types
("table": ``DiningTable``, ``SideTable``, ``CoffeeTable``, ``Desk``); which one a person means
is for the scene to decide, not the table.

A type may list some of its names as ``loosely`` its: "towel" names a hand towel and, loosely,
the ALFRED cloth; "pan" a pan and, loosely, a pot. ``Mention.in_room`` takes a loose
type only where the room holds none of the types the name names in its own sense, so that
"the towel" is the hand towel where there are both, and the cloth where it is the only
towel-like thing.

``ObjectNames.find`` reads a text as tokens (the models' tokens: runs of letters and digits,
each punctuation mark on its own) and takes, left to right, the longest run of tokens that is a
name, returning its character span. A multi-word name also matches hyphenated and closed up
("counter top", "counter-top", "countertop").
"""

from __future__ import annotations

import json
import re
from collections import OrderedDict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from functools import lru_cache
from importlib import resources
from pathlib import Path

from mmintent.core.errors import DataError
from mmintent.core.jsonfiles import read_json

TABLE_FILE = "object_names.json"
# The models' tokens (``features.tokenize``): letters/digits runs, each punctuation mark alone.
_TOKEN = re.compile(r"[^\W_]+|[^\w\s]|_")
_TYPE_NAME = re.compile(r"^[A-Z][A-Za-z]*$")  # ALFRED's type format: ``GarbageCan``, ``CD``
FOUND_CACHE = 4096  # texts whose mentions ``find`` keeps (a room's answer asks two or three times)


# ALFRED's (AI2-THOR's) object types a hand can pick up, and among them the receptacles.
PICKUPABLE = frozenset((
    "AlarmClock", "Apple", "AppleSliced", "BaseballBat", "BasketBall", "Book", "Bowl", "Box",
    "Bread", "BreadSliced", "ButterKnife", "CD", "Candle", "CellPhone", "Cloth", "CreditCard",
    "Cup", "DishSponge", "Egg", "Fork", "Glassbottle", "HandTowel", "Kettle", "KeyChain",
    "Knife", "Ladle", "Laptop", "Lettuce", "LettuceSliced", "Mug", "Newspaper", "Pan",
    "PaperTowel", "PaperTowelRoll", "Pen", "Pencil", "PepperShaker", "Pillow", "Plate",
    "Plunger", "Pot", "Potato", "PotatoSliced", "RemoteControl", "SaltShaker", "SoapBar",
    "SoapBottle", "Spatula", "Spoon", "SprayBottle", "Statue", "TeddyBear", "TennisRacket",
    "TissueBox", "ToiletPaper", "ToiletPaperRoll", "Tomato", "TomatoSliced", "Towel", "Vase",
    "Watch", "WateringCan", "WineBottle"))
MOVABLE_RECEPTACLES = frozenset(("Bowl", "Box", "Cup", "Mug", "Pan", "Plate", "Pot"))


@lru_cache(maxsize=64)
def token_spans(text: str) -> tuple[tuple[str, int, int], ...]:
    """The tokens of ``text`` as (lower-cased token, start, end) character spans, kept for the
    last texts (one room's answer reads them four times: its entities, their roles, the
    grounding and the plan).

    >>> token_spans("Put the Mug down.")
    (('put', 0, 3), ('the', 4, 7), ('mug', 8, 11), ('down', 12, 16), ('.', 16, 17))
    """
    return tuple((m.group().lower(), m.start(), m.end()) for m in _TOKEN.finditer(text))


@dataclass(frozen=True)
class Mention:
    """A run of tokens in a text that is a name of one or more object types."""

    start: int  # character offset of the first character
    end: int  # character offset after the last character
    value: str  # the text's own characters, text[start:end]
    name: str  # the table's name it matched, e.g. "trash can" for "Trash-can"
    types: tuple[str, ...]  # every type the name names, in table order
    token_start: int  # index of the first token
    token_end: int  # index after the last token
    loose: tuple[str, ...] = ()  # those of ``types`` the name names only loosely

    def in_room(self, room_types: Iterable[str]) -> tuple[str, ...]:
        """The types this mention names in a room holding objects of ``room_types``: its own
        types the room holds, else its loose ones the room holds, else every type it names
        (a room without any, or no room)."""
        present = frozenset(room_types)
        own = tuple(t for t in self.types if t in present and t not in self.loose)
        return own or tuple(t for t in self.loose if t in present) or self.types


class ObjectNames:
    """The names table: object type -> its names, and name -> the types it names."""

    def __init__(self, names: Mapping[str, Iterable[str]], source: str = "object names",
                 loosely: Mapping[str, Iterable[str]] | None = None):
        self.source = source
        self.names_: dict[str, tuple[str, ...]] = {}
        self._types_of: dict[str, list[str]] = {}
        self._loose_types_of: dict[str, list[str]] = {}
        for object_type, type_names in names.items():
            where = f"{source}: type {object_type!r}"
            if not isinstance(object_type, str) or not _TYPE_NAME.match(object_type):
                raise DataError(f"{source}: type {object_type!r} is not an ALFRED type name "
                                "(letters, starting upper-case, e.g. 'GarbageCan')")
            if isinstance(type_names, str) or not isinstance(type_names, Iterable):
                raise DataError(f"{where}: names must be a list of strings")
            cleaned: list[str] = []
            for name in type_names:
                if not isinstance(name, str) or not name.strip():
                    raise DataError(f"{where}: name {name!r} is not a non-empty string")
                key = normalise(name)
                if not any(ch.isalnum() for ch in key):
                    raise DataError(f"{where}: name {name!r} has no letters or digits")
                if key in cleaned:
                    raise DataError(f"{where}: name {name!r} is listed twice")
                cleaned.append(key)
                self._types_of.setdefault(key, []).append(object_type)
            if not cleaned:
                raise DataError(f"{where}: no names")
            self.names_[object_type] = tuple(cleaned)
        for object_type, loose_names in (loosely or {}).items():
            where = f"{source}: type {object_type!r}"
            if isinstance(loose_names, str) or not isinstance(loose_names, Iterable):
                raise DataError(f"{where}: 'loosely' must be a list of strings")
            for name in loose_names:
                key = normalise(name) if isinstance(name, str) else None
                if key is None or key not in self.names_.get(object_type, ()):
                    raise DataError(f"{where}: 'loosely' name {name!r} is not one of its "
                                    "'names'")
                if len(self._types_of[key]) < 2:
                    raise DataError(f"{where}: 'loosely' name {name!r} names no other type: "
                                    "it would be loose beside nothing")
                self._loose_types_of.setdefault(key, []).append(object_type)
        for key, loose in self._loose_types_of.items():
            if set(loose) == set(self._types_of[key]):
                raise DataError(f"{source}: name {key!r} is loosely every type it names "
                                f"({', '.join(loose)}): it must name one of them in its own "
                                "sense")
        self._patterns = self._build_patterns()
        # the longest pattern that starts with each word: ``find`` passes over the other words
        self._longest_from: dict[str, int] = {}
        for pattern in self._patterns:
            self._longest_from[pattern[0]] = max(self._longest_from.get(pattern[0], 0),
                                                 len(pattern))
        # text -> its mentions (all types), the most recently asked last: the grounding, the
        # entities' types and the detector's structure tokens all look for the same text's
        self._found: OrderedDict[str, tuple[Mention, ...]] = OrderedDict()

    @classmethod
    def load(cls, path: str | Path | None = None) -> ObjectNames:
        """The table in ``path``, or the package's own table; DataError naming the file and
        the entry at fault if it is malformed."""
        if path is None:
            return default_names()
        raw = read_json(path, "object names table")
        return cls._from_json(raw, str(path))

    @classmethod
    def _from_json(cls, raw: object, source: str) -> ObjectNames:
        if not isinstance(raw, dict) or not isinstance(raw.get("types"), dict):
            raise DataError(f"{source}: expected an object with a 'types' object")
        names, loosely = {}, {}
        for object_type, entry in raw["types"].items():
            if not isinstance(entry, dict) or "names" not in entry:
                raise DataError(f"{source}: type {object_type!r} needs a 'names' list")
            names[object_type] = entry["names"]
            if "loosely" in entry:
                loosely[object_type] = entry["loosely"]
        return cls(names, source, loosely)

    @property
    def types(self) -> tuple[str, ...]:
        """Every type in the table, in table order."""
        return tuple(self.names_)

    def names_of(self, object_type: str) -> tuple[str, ...]:
        """The names of ``object_type`` (normalised); () for a type not in the table."""
        return self.names_.get(object_type, ())

    def types_of(self, name: str) -> tuple[str, ...]:
        """The types that ``name`` names, in table order; () if it names none."""
        return tuple(self._types_of.get(normalise(name), ()))

    def find(self, text: str, types: Iterable[str] | None = None) -> list[Mention]:
        """The mentions in ``text``, left to right: at each token the longest name of the
        table that starts there, not overlapping. With ``types``, only the mentions that name
        one of those types, each mention's ``types`` narrowed to them. A name is a unit: in
        "the soap bottle" a search for ``SoapBar`` finds nothing, not "soap". The mentions of
        the last FOUND_CACHE texts are kept (they are frozen; each call gets its own list)."""
        cached = self._found.get(text)
        if cached is None:
            cached = tuple(self._mentions(text))
            self._found[text] = cached
            if len(self._found) > FOUND_CACHE:
                self._found.popitem(last=False)
        else:
            self._found.move_to_end(text)
        if types is None:
            return list(cached)
        wanted = frozenset(types)
        narrowed = []
        for mention in cached:
            named = tuple(t for t in mention.types if t in wanted)
            if named:
                narrowed.append(replace(mention, types=named,
                                        loose=tuple(t for t in mention.loose if t in named)))
        return narrowed

    def _mentions(self, text: str) -> list[Mention]:
        """Every mention in ``text``, left to right (``find`` without ``types``)."""
        tokens = token_spans(text)
        words = [token for token, _, _ in tokens]
        found: list[Mention] = []
        i = 0
        while i < len(words):
            longest = self._longest_from.get(words[i], 0)
            for length in range(min(longest, len(words) - i), 0, -1):
                name = self._patterns.get(tuple(words[i:i + length]))
                if name is not None:
                    break
            else:
                i += 1
                continue
            start, end = tokens[i][1], tokens[i + length - 1][2]
            found.append(Mention(start, end, text[start:end], name,
                                 tuple(self._types_of[name]), i, i + length,
                                 tuple(self._loose_types_of.get(name, ()))))
            i += length
        return found

    def _build_patterns(self) -> dict[tuple[str, ...], str]:
        """Token sequences that match each name: the name's own tokens, and for a name of
        several words, the words joined by hyphens and closed up."""
        patterns: dict[tuple[str, ...], str] = {}
        for name in self._types_of:
            words = tuple(name.split())
            patterns[words] = name
        for name in self._types_of:
            words = tuple(name.split())
            if len(words) > 1 and all(w.isalnum() for w in words):
                hyphenated = tuple(t for w in words for t in (w, "-"))[:-1]
                patterns.setdefault(hyphenated, name)
                patterns.setdefault(("".join(words),), name)
        return patterns


def normalise(name: str) -> str:
    """A name as the table keeps it: its tokens, lower-cased, joined by single spaces."""
    return " ".join(token for token, _, _ in token_spans(name))


@lru_cache(maxsize=1)
def default_names() -> ObjectNames:
    """The package's own names table, read once."""
    source = f"mmintent/data/{TABLE_FILE}"
    try:
        text = resources.files("mmintent.data").joinpath(TABLE_FILE).read_text(encoding="utf-8")
    except OSError as error:
        raise DataError(f"{source}: cannot read the object names table ({error})") from None
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as error:
        raise DataError(f"{source}: invalid JSON at line {error.lineno} ({error.msg})") from None
    return ObjectNames._from_json(raw, source)
