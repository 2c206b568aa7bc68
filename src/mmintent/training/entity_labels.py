"""Entity labels of the train texts that augmentation re-words, so that the entity head learns
from spoken text too.

The dataset labels each command's mentions of its target, receptacle and origin
(``mmintent.data.mentions``: the plan's object types found by the names table, roles by the
instruction they stand in). A variant of the text (``mmintent.training.augmentation``) keeps
most of its names in their order: the recogniser form and the spoken re-wordings change case,
punctuation, verbs and connectors, not the objects. Its labels are carried over:

- **in order**: the names table finds the mentions of the row's object types in the original
  and in the variant; where both give the same sequence of types, the i-th mention of the
  variant takes the label of the i-th of the original (a landmark left unlabelled in the
  original stays unlabelled);
- **by type**, for a short spoken form ("grab the mug and put it in the sink"), which names
  nothing but the row's own objects: each mention takes the role whose type it names, where
  that type is one role's only;
- otherwise (a name misheard by the simulated recogniser, a dropped word) the variant's labels
  are unknown, and the CRF's loss leaves that text out rather than learn a wrong "outside".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from mmintent.data.object_names import ObjectNames, default_names

Entities = list[dict[str, Any]]


def project_entities(original: str, entities: Sequence[Mapping[str, Any]], variant: str,
                     role_types: Mapping[str, str | None], short: bool = False,
                     names: ObjectNames | None = None) -> Entities | None:
    """The entities of ``variant``, a re-wording of ``original`` whose entities are
    ``entities``; ``role_types`` the row's type of each role (None: unknown), ``short``
    whether the variant is a short spoken form. None where they cannot be told."""
    names = names or default_names()
    types = {str(e["object_type"]) for e in entities} | {t for t in role_types.values() if t}
    if not types:
        return []
    after = names.find(variant, types=types)
    before = names.find(original, types=types)
    label_at = {(int(e["start"]), int(e["end"])): e for e in entities}
    labels = [label_at.get((m.start, m.end)) for m in before]
    if sum(label is not None for label in labels) == len(entities) \
            and [m.types for m in before] == [m.types for m in after]:
        return [_entity(label["entity"], mention, label["object_type"])
                for label, mention in zip(labels, after) if label is not None]
    if not short:
        return None
    roles_of: dict[str, list[str]] = {}
    for role, object_type in role_types.items():
        if object_type:
            roles_of.setdefault(object_type, []).append(role)
    projected = []
    for mention in after:
        fitting = {(role, t) for t in mention.types for role in roles_of.get(t, ())}
        if len(fitting) != 1:
            return None
        role, object_type = fitting.pop()
        projected.append(_entity(role, mention, object_type))
    return projected


def _entity(role: str, mention: Any, object_type: str) -> dict[str, Any]:
    return {"entity": role, "start": mention.start, "end": mention.end, "value": mention.value,
            "object_type": object_type}
