"""How many of the entity head's "false positives" are right by the words: a hand audit.

The dataset's entity labels name only places of the types the plan acts on (the target's, the
receptacle's, the origin's: ``mmintent.data.mentions``). A place of another type is never
labelled, whatever its role in the words: "put the spray bottle on the dresser" where the plan's
receptacle is a counter top, "pick up the statue from the desk" where ALFRED's object is a side
table. The exact-span figures count a mention of such a place as wrong even where the words
say it is where the object goes or lies; where it is a landmark ("walk past the couch", "the
desk near the chair") it is wrong indeed. Only reading tells them apart.

``--sample OUT`` draws, from the rows of a split placed in their real rooms, the entity head's
receptacle and origin mentions that overlap no label and name no type of their role's plan
object, ``--per-role`` of each role (one per text, seeded), and writes them as JSON lines for a
person to judge: each with the row id, the span, the role, the held state, and an empty
``verdict`` to set to ``right`` (the words give the mention that role) or ``wrong`` (a
landmark, another role, a verb such as "stand"). The texts are not written: they are read back
from the split by row id, so the file holds judgements only.

``--verdicts FILE`` reads such a judged file and prints, per role, the exact-span figures, the
share of those mentions that are right by the words, and the figures with them counted right
(each such mention a true positive, and a label the dataset lacks), the estimate of the spans'
F1 against the words. The model and split must be those the sample was drawn with (the
script checks that each judged mention is still the head's).

    python benchmarks/audit_entity_errors.py --data data/full --sample audit.jsonl
    python benchmarks/audit_entity_errors.py --data data/full \
        --verdicts docs/audits/entity-fp-valid.jsonl
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from pathlib import Path

import pandas as pd

ROLES = ("receptacle", "origin")


def head_mentions(data: Path, model: Path, split: str, rows_n: int, seed: int):
    """Per sampled row: (row, the answers' entities, the gold spans)."""
    from mmintent.data.rooms import read_rooms, room_scene
    from mmintent.evaluation.entities import entity_spans
    from mmintent.models.classifier import IntentClassifier
    from mmintent.serving.grounding import typed_entities
    from mmintent.serving.scene import parse_scene

    rows = pd.read_parquet(data / f"{split}.parquet")
    rows = rows.sample(n=min(rows_n, len(rows)), random_state=seed)
    rooms = read_rooms(data / "rooms.parquet")
    classifier = IntentClassifier.load(model)
    tagged = classifier.extract_entities(list(rows["text"]))
    for k, row in enumerate(rows.itertuples(index=False)):
        scene = parse_scene(room_scene(rooms[row.trial_id], (row.agent_x, row.agent_z),
                                       row.agent_heading, bool(row.holding),
                                       (row.target_x, row.target_z)))
        yield row, typed_entities(row.text, tagged[k], scene), entity_spans(row.entities)


def other_type(row, entity, gold, names) -> bool:
    """A mention overlapping no label whose words name no type of its role's plan object."""
    if any(g[1] < entity.end and g[2] > entity.start for g in gold):
        return False
    wanted = {"receptacle": row.receptacle_type, "origin": row.origin_type}[entity.entity]
    found = [m for m in names.find(row.text) if m.start < entity.end and m.end > entity.start]
    types = {t for m in found for t in m.types}
    return bool(found) and not (isinstance(wanted, str) and wanted in types)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="a prepared dataset folder")
    parser.add_argument("--model", type=Path, default=Path("src/mmintent/bundled/diet-m"))
    parser.add_argument("--split", default="valid")
    parser.add_argument("--rows", type=int, default=6000, help="rows sampled (default 6000)")
    parser.add_argument("--seed", type=int, default=1)
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--sample", type=Path, metavar="OUT")
    action.add_argument("--verdicts", type=Path, metavar="FILE")
    parser.add_argument("--per-role", type=int, default=50)
    args = parser.parse_args(argv)
    from mmintent.data.object_names import default_names

    names = default_names()
    counts = {role: {"tp": 0, "predicted": 0, "gold": 0} for role in ROLES}
    pool: dict[str, list[dict]] = {role: [] for role in ROLES}
    predicted: set[tuple[str, str, int, int]] = set()
    texts: dict[str, str] = {}
    for row, entities, gold in head_mentions(args.data, args.model, args.split, args.rows,
                                             args.seed):
        texts[row.id] = row.text
        for role in ROLES:
            counts[role]["gold"] += sum(1 for g in gold if g[0] == role)
        for entity in entities:
            if entity.entity not in ROLES:
                continue
            counts[entity.entity]["predicted"] += 1
            predicted.add((row.id, entity.entity, entity.start, entity.end))
            if (entity.entity, entity.start, entity.end) in gold:
                counts[entity.entity]["tp"] += 1
            elif other_type(row, entity, gold, names):
                pool[entity.entity].append({
                    "id": row.id, "role": entity.entity, "start": entity.start,
                    "end": entity.end, "value": entity.value, "holding": bool(row.holding),
                    "verdict": ""})
    if args.sample is not None:
        rng = random.Random(args.seed)
        drawn = []
        for role in ROLES:
            one_per_text = list({texts[item["id"]]: item for item in pool[role]}.values())
            drawn += rng.sample(one_per_text, min(args.per_role, len(one_per_text)))
        with args.sample.open("w", encoding="utf-8") as out:
            for item in drawn:
                out.write(json.dumps(item) + "\n")
        for i, item in enumerate(drawn):
            text = texts[item["id"]]
            marked = (text[:item["start"]] + "[[" + text[item["start"]:item["end"]] + "]]"
                      + text[item["end"]:])
            print(i, item["role"], "holding" if item["holding"] else "free", "|", marked)
        print(f"{len(drawn)} mentions written to {args.sample}: set each verdict to right or "
              "wrong")
        return 0
    judged = [json.loads(line) for line in args.verdicts.read_text(encoding="utf-8").splitlines()
              if line.strip()]
    for item in judged:
        if item.get("verdict") not in ("right", "wrong"):
            print(f"{args.verdicts}: mention {item.get('id')} {item.get('value')!r}: verdict "
                  f"{item.get('verdict')!r}, expected right or wrong", file=sys.stderr)
            return 2
        if (item["id"], item["role"], item["start"], item["end"]) not in predicted:
            print(f"{args.verdicts}: mention {item['id']} {item['value']!r} is not the head's "
                  "with this model and split: draw a new sample", file=sys.stderr)
            return 2
    for role in ROLES:
        c = counts[role]
        mine = [item for item in judged if item["role"] == role]
        share = sum(item["verdict"] == "right" for item in mine) / len(mine) if mine else 0.0
        others = len(pool[role])
        right = share * others
        p, r = c["tp"] / c["predicted"], c["tp"] / c["gold"]
        p2, r2 = (c["tp"] + right) / c["predicted"], (c["tp"] + right) / (c["gold"] + right)
        print(f"{role:10s} exact spans P {p:.3f} R {r:.3f} F1 {2 * p * r / (p + r):.3f}; "
              f"{others} of {c['predicted'] - c['tp']} wrong mentions name another type, "
              f"{share:.0%} of {len(mine)} judged right by the words; counted right: "
              f"P {p2:.3f} R {r2:.3f} F1 {2 * p2 * r2 / (p2 + r2):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
