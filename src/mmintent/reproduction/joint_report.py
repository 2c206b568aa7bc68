"""The report's section on DIET-M with its defaults (``reproduce --joint``): the entity head
trained jointly with the intent, against the paper's intent-only DIET-M of the same seeds on
the same test split. These runs stand beside Tables 3 and 4, never in them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mmintent.data.mentions import ROLES
from mmintent.reproduction.runs import FULL_AUGMENT, RunSpec


def _mean(values: Sequence[float]) -> str:
    if not values:
        return "-"
    spread = f" ± {np.std(values, ddof=1):.4f}" if len(values) > 1 else ""
    return f"{np.mean(values):.4f}{spread}"


def joint_section(runs_dir: Path, joint: Sequence[RunSpec]) -> list[str]:
    """The section's Markdown lines; none without finished joint runs."""
    from mmintent.reproduction.reproduce import read_record

    figures = {"paper": [], "joint": []}
    for spec in joint:
        paper_run = RunSpec(spec.model, FULL_AUGMENT, spec.seed).run_id
        mine = read_record(runs_dir / spec.run_id / "eval" / "metrics.json")
        theirs = read_record(runs_dir / paper_run / "eval" / "metrics.json")
        if isinstance(mine, dict):
            figures["joint"].append(mine)
        if isinstance(theirs, dict):
            figures["paper"].append(theirs)
    if not figures["joint"]:
        return []

    def column(kind: str, key: str) -> str:
        return _mean([m[key] for m in figures[kind] if m.get(key) is not None])

    def entity_f1(source: str) -> str:
        runs = [m["entities"] for m in figures["joint"] if "entities" in m]
        if not runs:
            return "-"
        pick = (lambda e: e["names_table"]) if source == "rules" else (lambda e: e)
        return " / ".join(_mean([pick(e)["roles"][role]["f1"] for e in runs])
                          for role in ROLES)

    seeds = ", ".join(str(s.seed) for s in joint)
    return [
        "## The joint model against the intent-only one", "",
        f"DIET-M with its defaults (`mmintent train --model diet-m`: the entity head, BILOU "
        f"tags of the {', '.join(ROLES)} with a CRF, trained jointly with the intent; spoken "
        f"augmentation; unnamed receptacles) beside the paper's DIET-M above, seeds {seeds}, "
        "the same test split. Entity F1 is on exact character spans against the dataset's "
        "`entities` column; the paper's model has no entity half, so its row gives the names "
        "table's rules, which ground rooms for a model without one.", "",
        "| DIET-M | runs | test accuracy | multi-intent accuracy | entity F1 "
        f"({' / '.join(ROLES)}) |",
        "|---|---:|---:|---:|---|",
        f"| the paper's settings, intent only | {len(figures['paper'])} | "
        f"{column('paper', 'accuracy')} | {column('paper', 'multi_intent_accuracy')} | "
        f"names table's rules: {entity_f1('rules')} |",
        f"| the defaults, entities jointly | {len(figures['joint'])} | "
        f"{column('joint', 'accuracy')} | {column('joint', 'multi_intent_accuracy')} | "
        f"entity head: {entity_f1('model')} |", "",
        "Each run's figures are in runs/<run>/eval/metrics.json (`entities`); "
        "`mmintent evaluate --rooms` adds the grounding in real rooms (docs/grounding.md).", "",
    ]
