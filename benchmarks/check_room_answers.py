"""Whether a change of the answer path changed any answer in a room: the whole answer of
``interpret`` (decision, reason, intent, ranking, entities, grounding, plan, out-of-scope
score, features, notes) for test rows placed in their real ALFRED rooms, written by one
version of the code and compared with another's.

    python benchmarks/check_room_answers.py --model MODEL_DIR --data data/full \
        --write before.jsonl [--n 3000]
    (change the code)
    python benchmarks/check_room_answers.py --model MODEL_DIR --data data/full \
        --compare before.jsonl

Every field must be equal, except the numbers (confidences, scores, entity confidences,
features), which may differ by ``--tolerance`` (default 1e-5, the answer path's tolerance
against torch). Each text is answered twice in a row, in two different rooms where the data
has them, so that whatever is kept from one call to the next is exercised; the order is the
same in both runs. Prints the count of rows, of equal answers and the largest number change,
and the first differences; exits 1 where any answer differs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import pandas as pd

from mmintent.data.rooms import read_rooms, room_scene
from mmintent.models.classifier import IntentClassifier
from mmintent.serving.predict import interpret
from mmintent.serving.scene import parse_scene


def answers(model: Path, data: Path, n: int) -> list[dict[str, Any]]:
    """The answers of ``n`` test rows in their rooms, each text a second time right after."""
    rows = pd.read_parquet(data / "test.parquet").sample(frac=1.0, random_state=1)
    rooms = read_rooms(data / "rooms.parquet")
    by_text = {text: group for text, group in rows.groupby("text", sort=False)}
    classifier = IntentClassifier.load(model)
    found: list[dict[str, Any]] = []
    for row in rows.head(n // 2).itertuples(index=False):
        others = by_text[row.text]
        second = next((o for o in others.itertuples(index=False) if o.trial_id != row.trial_id),
                      row)
        for item in (row, second):
            scene = parse_scene(room_scene(
                rooms[item.trial_id], (item.agent_x, item.agent_z), item.agent_heading,
                bool(item.holding), (item.target_x, item.target_z)))
            answer = interpret(classifier, item.text, scene=scene).to_dict()
            found.append({"trial_id": item.trial_id, **answer})
    return found


def differences(old: Any, new: Any, tolerance: float, where: str = "") -> tuple[list[str], float]:
    """The places where ``new`` differs from ``old`` and the largest change of a number."""
    if isinstance(old, bool) or isinstance(new, bool) or old is None or new is None:
        return ([] if old == new else [f"{where}: {old!r} -> {new!r}"]), 0.0
    if isinstance(old, (int, float)) and isinstance(new, (int, float)):
        change = abs(float(old) - float(new))
        if math.isnan(change) or change > tolerance:
            return [f"{where}: {old!r} -> {new!r}"], change
        return [], change
    if isinstance(old, dict) and isinstance(new, dict):
        if old.keys() != new.keys():
            return [f"{where}: keys {sorted(old)} -> {sorted(new)}"], 0.0
        pairs = [(old[key], new[key], f"{where}.{key}") for key in old]
    elif isinstance(old, list) and isinstance(new, list):
        if len(old) != len(new):
            return [f"{where}: {len(old)} items -> {len(new)}"], 0.0
        pairs = [(a, b, f"{where}[{i}]") for i, (a, b) in enumerate(zip(old, new))]
    else:
        return ([] if old == new else [f"{where}: {old!r} -> {new!r}"]), 0.0
    found, worst = [], 0.0
    for a, b, place in pairs:
        more, change = differences(a, b, tolerance, place)
        found += more
        worst = max(worst, change)
    return found, worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True, help="model folder")
    parser.add_argument("--data", type=Path, required=True, help="a prepared dataset folder")
    parser.add_argument("--n", type=int, default=3000, help="number of answers")
    parser.add_argument("--tolerance", type=float, default=1e-5,
                        help="largest change of a number that counts as equal")
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--write", type=Path, help="write the answers to this JSON Lines file")
    action.add_argument("--compare", type=Path, help="compare with the answers of this file")
    args = parser.parse_args()

    found = answers(args.model, args.data, args.n)
    if args.write is not None:
        args.write.write_text("".join(json.dumps(answer) + "\n" for answer in found), "utf-8")
        print(f"{len(found)} answers written to {args.write}")
        return
    before = [json.loads(line) for line in args.compare.read_text("utf-8").splitlines()]
    if len(before) != len(found):
        sys.exit(f"{args.compare}: {len(before)} answers, this run gave {len(found)}")
    equal, worst, shown = 0, 0.0, []
    for i, (old, new) in enumerate(zip(before, found)):
        places, change = differences(old, new, args.tolerance)
        worst = max(worst, change)
        equal += not places
        shown += [f"answer {i} ({old['text']!r}): {place}" for place in places][:3]
    print(f"{len(found)} answers in rooms, {equal} equal (numbers within {args.tolerance:g}); "
          f"largest change of a number {worst:.3g}; decisions "
          f"{sum(a['decision'] == 'act' for a in found)} act of {len(found)}")
    for line in shown[:20]:
        print(line)
    if equal != len(found):
        sys.exit(1)


if __name__ == "__main__":
    main()
