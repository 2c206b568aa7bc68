"""BILOU tags over tokens, and back to entity spans.

DIET tags each token with its entity (Rasa's ``BILOU_flag``): ``B-role`` begins a mention of
several tokens, ``I-role`` continues it, ``L-role`` ends it, ``U-role`` is a mention of one
token, ``O`` is outside any. The tag set of roles ``R`` is ``O`` then, per role, B, I, L, U:
``1 + 4 * len(R)`` tags, index 0 being ``O``.

Tokens are the models' tokens (``mmintent.data.object_names.token_spans``, the same as
``models.features.tokenize``), so a character span of the dataset's ``entities`` column maps to
whole tokens. ``spans_from_tags`` accepts any tag sequence, also an ill-formed one (a
``B`` without an ``L``), and reads it as Rasa does: a mention runs from a B (or an I after O)
to the next L, or to the token before the next O, B or U.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

OUTSIDE = "O"
PREFIXES = ("B", "I", "L", "U")


@dataclass(frozen=True)
class TagSet:
    """The BILOU tags of some roles, and their indices."""

    roles: tuple[str, ...]

    @property
    def tags(self) -> tuple[str, ...]:
        return (OUTSIDE, *(f"{p}-{role}" for role in self.roles for p in PREFIXES))

    def index(self, tag: str) -> int:
        return self.tags.index(tag)

    def __len__(self) -> int:
        return 1 + 4 * len(self.roles)


def tags_from_spans(token_spans: Sequence[tuple[int, int]],
                    entities: Iterable[Mapping[str, object]], tag_set: TagSet) -> list[int]:
    """The tag index of each token (``token_spans``: (start, end) characters) for the entities
    (``entity``, ``start``, ``end``); a token is inside a mention when it overlaps it, and an
    entity of a role outside ``tag_set`` is left out. Overlapping mentions keep the first."""
    tags = [0] * len(token_spans)
    for entity in entities:
        role = str(entity["entity"])
        if role not in tag_set.roles:
            continue
        start, end = int(entity["start"]), int(entity["end"])
        inside = [i for i, (a, b) in enumerate(token_spans) if a < end and b > start]
        if not inside or any(tags[i] for i in inside):
            continue
        if len(inside) == 1:
            tags[inside[0]] = tag_set.index(f"U-{role}")
            continue
        tags[inside[0]] = tag_set.index(f"B-{role}")
        for i in inside[1:-1]:
            tags[i] = tag_set.index(f"I-{role}")
        tags[inside[-1]] = tag_set.index(f"L-{role}")
    return tags


def spans_from_tags(tags: Sequence[int], tag_set: TagSet) -> list[tuple[str, int, int]]:
    """The mentions in a tag sequence as (role, first token, token after the last)."""
    names = tag_set.tags
    found: list[tuple[str, int, int]] = []
    open_role, open_start = None, 0

    def close(end: int) -> None:
        nonlocal open_role
        if open_role is not None:
            found.append((open_role, open_start, end))
        open_role = None

    for i, index in enumerate(tags):
        tag = names[index]
        if tag == OUTSIDE:
            close(i)
            continue
        prefix, role = tag.split("-", 1)
        if prefix == "U":
            close(i)
            found.append((role, i, i + 1))
        elif prefix == "B" or open_role != role:
            close(i)
            open_role, open_start = role, i
            if prefix == "L":
                close(i + 1)
        elif prefix == "L":
            close(i + 1)
    close(len(tags))
    return found


@dataclass(frozen=True)
class TaggedEntity:
    """A mention the entity head found: its role, character span and confidence (the
    smallest of its tokens' marginal probabilities of their tags: a mention is as sure as its
    least sure token)."""

    entity: str
    start: int
    end: int
    value: str
    confidence: float


def entities_from_path(text: str, token_spans: Sequence[tuple[int, int]], path: Sequence[int],
                       confidences: Sequence[float], tag_set: TagSet) -> list[TaggedEntity]:
    """The mentions of a tag path over ``text``'s tokens (``token_spans``: their characters)."""
    found = []
    for role, first, after in spans_from_tags(path, tag_set):
        start, end = token_spans[first][0], token_spans[after - 1][1]
        found.append(TaggedEntity(role, start, end, text[start:end],
                                  float(min(confidences[first:after]))))
    return found
