"""Entity figures on a data file: the entity head's mentions against the dataset's
``entities`` column (``mmintent.data.mentions``), precision, recall and F1 per role on exact
character spans (role, start and end all match), as the issue and Rasa's evaluation count
them; beside them the same figures of the names table's rules (``serving.grounding``), the
extractor a model without an entity head grounds rooms with. Each unique text counts once.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from mmintent.data.mentions import ROLES


@dataclass
class SpanCounts:
    """Exact-span matches of one role."""

    true_positive: int = 0
    predicted: int = 0
    gold: int = 0

    def add(self, predicted: set, gold: set) -> None:
        self.true_positive += len(predicted & gold)
        self.predicted += len(predicted)
        self.gold += len(gold)

    def scores(self) -> dict[str, float]:
        p = self.true_positive / self.predicted if self.predicted else 0.0
        r = self.true_positive / self.gold if self.gold else 0.0
        f = 2 * p * r / (p + r) if p + r else 0.0
        return {"precision": p, "recall": r, "f1": f, "support": self.gold}


def entity_spans(entities: Iterable[Mapping[str, Any]]) -> set[tuple[str, int, int]]:
    """(role, start, end) of each entity (dataset rows' or answers' entities)."""
    return {(str(e["entity"]), int(e["start"]), int(e["end"])) for e in entities}


def span_scores(predicted: Sequence[set], gold: Sequence[set]) -> dict[str, Any]:
    """Per role and over all roles (micro), the scores of predicted against gold span sets."""
    counts = {role: SpanCounts() for role in ROLES}
    overall = SpanCounts()
    for p, g in zip(predicted, gold, strict=True):
        for role in ROLES:
            counts[role].add({s for s in p if s[0] == role}, {s for s in g if s[0] == role})
        overall.add(p, g)
    return {"roles": {role: c.scores() for role, c in counts.items()},
            "micro": overall.scores()}


def entity_figures(classifier: Any, data_file: Path) -> dict[str, Any] | None:
    """The figures of the module docstring for ``classifier`` on ``data_file``; None where the
    model has no entity head or the file has no ``entities`` column."""
    from mmintent.serving.grounding import find_entities, typed_entities

    if getattr(classifier, "tag_set", None) is None:
        return None
    try:
        frame = pd.read_parquet(data_file, columns=["text", "entities"])
    except (KeyError, ValueError):
        return None
    frame = frame[frame["entities"].notna()].drop_duplicates("text")
    texts = list(frame["text"])
    gold = [entity_spans(e) for e in frame["entities"]]
    found = classifier.extract_entities(texts)
    # the spans the answers give: the head's, each on the name it tagged (typed_entities)
    model = [{(e.entity, e.start, e.end) for e in typed_entities(text, entities)}
             for text, entities in zip(texts, found)]
    rules = [{(e.entity, e.start, e.end) for e in find_entities(text)} for text in texts]
    return {"texts": len(texts), "extractor": "DIETClassifier",
            **span_scores(model, gold), "names_table": span_scores(rules, gold)}


def summary_lines(figures: dict[str, Any]) -> list[str]:
    """The entity figures as a few lines for the terminal."""
    lines = [f"entities (exact spans, {figures['texts']:,} texts): entity head, and the names "
             "table's rules in brackets"]
    for role in (*ROLES, "micro"):
        ours = figures["micro"] if role == "micro" else figures["roles"][role]
        rules = figures["names_table"]["micro"] if role == "micro" \
            else figures["names_table"]["roles"][role]
        lines.append(f"  {'all roles' if role == 'micro' else role:<11s}P {ours['precision']:.3f}"
                     f"  R {ours['recall']:.3f}  F1 {ours['f1']:.3f} ({rules['f1']:.3f})"
                     f"  ({ours['support']:,} spans)")
    return lines
