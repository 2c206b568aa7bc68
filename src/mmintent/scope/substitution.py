"""Object-name substitution for training the out-of-scope detector: the same sentence about
other objects.

In ALFRED the objects of the out-of-scope tasks are not those of the in-scope ones: lettuce
and tomatoes are mostly sliced, cooled or heated, cups mostly cleaned, so a detector trained on
ALFRED's texts alone learns "lettuce" as a reason to refuse, and refuses "place the lettuce on
the counter" (an in-scope command) with more confidence than "put two keys on the table" (out
of scope). What makes a command out of scope is what it asks done (slice, heat, two objects, a
carried receptacle), not the objects named. So each training text also appears with every
pickupable object it names (``mmintent.data.object_names`` and its ``PICKUPABLE``)
renamed as another pickupable type drawn at random, a receptacle that can be carried (bowl,
mug, ...) as another such receptacle, plural as plural; fixed places (tables, the fridge, the
sink) stay as they are, since "in the fridge" is part of what a cooling asks. "Put the pencil
in the bowl" -> "put the watch in the pot"; "slice the tomato" -> "slice the remote control".
The draw is seeded by a SHA-256 of the seed and the text: the same text gets the same copy.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from functools import lru_cache

import numpy as np

from mmintent.data.object_names import (
    MOVABLE_RECEPTACLES, PICKUPABLE, ObjectNames, default_names,
)


def substitute_objects(text: str, seed: int = 0, names: ObjectNames | None = None
                       ) -> str | None:
    """``text`` with each pickupable object named as another, or None if it names none."""
    names = names or default_names()
    mentions = [m for m in names.find(text) if any(t in PICKUPABLE for t in m.types)]
    if not mentions:
        return None
    digest = hashlib.sha256(f"{seed}:{text}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    receptacles, others = _pools(names)
    chosen: dict[tuple[str, ...], str] = {}  # one object named twice is renamed the same
    named: dict[tuple[tuple[str, ...], bool], str] = {}
    parts, last = [], 0
    for mention in mentions:
        if mention.types not in chosen:
            pool = receptacles if _is_receptacle(mention.types) else others
            chosen[mention.types] = pool[int(rng.integers(len(pool)))]
        new_type = chosen[mention.types]
        plural = _plural(names, mention.name, mention.types[0])
        key = (mention.types, plural)
        if key not in named:
            options = [n for n in names.names_of(new_type)
                       if _plural(names, n, new_type) == plural] or list(names.names_of(new_type))
            # mostly the type's first name of that number, sometimes another of its names
            named[key] = (options[0] if rng.random() < 0.6
                          else options[int(rng.integers(len(options)))])
        name = named[key]
        parts += [text[last:mention.start], name]
        last = mention.end
    parts.append(text[last:])
    return "".join(parts)


@lru_cache(maxsize=4)
def _pools(names: ObjectNames) -> tuple[list[str], list[str]]:
    types = [t for t in names.types if t in PICKUPABLE and not t.endswith("Sliced")]
    return ([t for t in types if t in MOVABLE_RECEPTACLES],
            [t for t in types if t not in MOVABLE_RECEPTACLES])


def _is_receptacle(types: tuple[str, ...]) -> bool:
    return any(t in MOVABLE_RECEPTACLES for t in types)


def _plural(names: ObjectNames, name: str, object_type: str) -> bool:
    """Whether ``name`` is a plural of a singular name of ``object_type`` ("keys", "boxes")."""
    own = names.names_of(object_type)
    return (name.endswith("s") and name[:-1] in own) or (name.endswith("es") and name[:-2] in own)


def with_copies(texts: list[str], labels: np.ndarray, weights: np.ndarray, share: float,
                copy_of: Callable[[int], str | None]) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The texts, then ``copy_of(i)`` of each text i where it gives one that is not a text
    already there, with text i's label; the copy takes ``share`` of the text's weight (the text
    keeps 1 - share), so the weights' sum stays."""
    seen = set(texts)
    copies, extra_labels, extra_weights = [], [], []
    weights = weights.copy()
    for i in range(len(texts)):
        copy = copy_of(i)
        if not copy or copy in seen:
            continue
        seen.add(copy)
        copies.append(copy)
        extra_labels.append(labels[i])
        extra_weights.append(weights[i] * share)
        weights[i] *= 1.0 - share
    return texts + copies, np.r_[labels, extra_labels], np.r_[weights, extra_weights]
