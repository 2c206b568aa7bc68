"""Whether an out-of-scope text's words show why it is out of scope.

An ALFRED row is out of scope by where it comes from: the instruction of a Heat/Cool/Clean/
Slice/Toggle step, the task description of a task that needs one or that the intents cannot
express. Most say so ("microwave the potato", "put two pens on the desk"). Some do not: the
description "Put the cup in the sink." of a task that cools the cup first, the step "Walk
closer to the dishwasher." aligned to a slicing step. Their words are an in-scope command, and
acting on them is what the person asked; teaching the detector to refuse them teaches it to
refuse in-scope commands, and counting them as missed refusals scores a right answer wrong.

``cues`` lists what a text shows, from three kinds of evidence:

- the skill words of ``resources/out_of_scope/cues.json`` (heat, cool, clean, slice, toggle,
  and words of several things: "two", "both", "another", "them"), written from what each skill
  is, not from the rows;
- a pickupable object named in a plural form ("pens", "cell phones");
- two pickupable objects of different types named ("the salt and the pepper"), and among them
  a pickupable receptacle (bowl, box, cup, mug, pan, plate, pot) in any order ("put the cell
  phone in the box": a carried receptacle).

A text with none ``reads_in_scope``. The rule leans to keeping rows out of scope: any cue of
any kind keeps any row (a cooling task described with "microwave" stays out of scope).
"""

from __future__ import annotations

import json
import re
from functools import lru_cache
from importlib import resources

from mmintent.data.object_names import (
    MOVABLE_RECEPTACLES, PICKUPABLE, ObjectNames, default_names, token_spans,
)

CUE_FILE = ("resources", "out_of_scope", "cues.json")
PLURAL = "plural-object"
TWO_OBJECTS = "two-objects"
RECEPTACLE_AND_OBJECT = "receptacle-and-object"


@lru_cache(maxsize=1)
def cue_words() -> dict[str, tuple[re.Pattern, ...]]:
    """Each kind of ``cues.json``: one pattern a word or phrase, over lower-cased tokens
    joined by single spaces."""
    table = json.loads(resources.files("mmintent").joinpath(*CUE_FILE).read_text("utf-8"))
    return {kind: tuple(_pattern(entry) for entry in entries)
            for kind, entries in table["kinds"].items()}


def _pattern(entry: str) -> re.Pattern:
    words = entry.lower().split()
    last = re.escape(words[-1].rstrip("*")) + (r"\S*" if words[-1].endswith("*") else "")
    body = " ".join([re.escape(w) for w in words[:-1]] + [last])
    return re.compile(rf"(?:^| ){body}(?= |$)")


def cues(text: str, names: ObjectNames | None = None) -> list[str]:
    """The kinds of evidence ``text`` shows for being out of scope (module docstring), in a
    fixed order; empty where its words read as an in-scope command."""
    names = names or default_names()
    joined = " ".join(token for token, _, _ in token_spans(text))
    found = [kind for kind, patterns in cue_words().items()
             if any(p.search(joined) for p in patterns)]
    mentions = [m for m in names.find(text) if any(t in PICKUPABLE for t in m.types)]
    if any(_plural(m.value) for m in mentions):
        found.append(PLURAL)
    if len({m.types for m in mentions}) >= 2:
        found.append(TWO_OBJECTS)
        if any(t in MOVABLE_RECEPTACLES for m in mentions for t in m.types):
            found.append(RECEPTACLE_AND_OBJECT)
    return found


def reads_in_scope(text: str, names: ObjectNames | None = None) -> bool:
    """Whether ``text`` shows no cue at all."""
    return not cues(text, names)


def _plural(value: str) -> bool:
    """A name in a plural form: its last word ends in s but not ss ("pens", "bars of soap" is
    caught by its first word, "keys")."""
    words = value.lower().split()
    return any(w.endswith("s") and not w.endswith("ss") for w in (words[0], words[-1]))
