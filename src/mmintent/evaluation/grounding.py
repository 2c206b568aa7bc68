"""Entities and grounding measured in real ALFRED rooms: each test row placed in its
trajectory's room (``rooms.parquet``), its command's entities and objects compared with the
truth the dataset carries (the ``entities`` column; ``target_id``, ``receptacle_id``).

- Entities: precision, recall and F1 per role on exact character spans (a span counts when
  its role, start and end all match).
- Grounding, for the target and the receptacle apart, over the rows whose command names the
  object (it has an entity of that role) or, for the target, where the agent holds it, and,
  for the target, whose placement left it where it lies in the room (some conditions move it
  next to or away from the receptacle, away from the place the words describe): the
  type right; the object right where the room holds one object of that type and where it
  holds several (the words' cues against the nearest-object baseline); ``ask`` answers are
  counted apart from wrong ones.
- With a model, the end-to-end plan: the predicted intent right and every action's argument
  of the right type; answers that ask (the model's doubt, or the grounding's about an object
  the plan acts on) are counted apart from plans acted on and wrong.
- The words' bound: the share of rows whose words name every object the true plan needs, in
  a type that plan accepts (``words_name_plan``). A row whose words name none of them ("walk
  to the sink" where the plan's object is the cabinet below it) cannot be planned right by
  any reading of its words, so this share bounds the plan accuracy of every grounding that
  goes by the words.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mmintent.core.errors import DataError
from mmintent.data.rooms import RealRoom, read_rooms, room_scene
from mmintent.evaluation.entities import SpanCounts, entity_spans
from mmintent.serving.grounding import find_entities, ground, grounded_features, typed_entities
from mmintent.core.intents import PICK_UP, PUT, intent_actions
from mmintent.data.object_names import default_names
from mmintent.serving.plans import TARGET_ROLE, object_role, room_decision
from mmintent.serving.scene import parse_scene

ROLES = ("target", "receptacle", "origin")


@dataclass
class GroundingCounts:
    """One role's grounding outcomes."""

    rows: int = 0
    type_right: int = 0
    outcomes: dict[str, Counter] = field(default_factory=lambda: defaultdict(Counter))

    def add(self, several: bool, method: str, outcome: str) -> None:
        self.outcomes[(("several" if several else "one"), method)][outcome] += 1

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"rows": self.rows,
                               "type_accuracy": self.type_right / self.rows if self.rows else 0.0}
        for (kind, method), counts in sorted(self.outcomes.items()):
            n = sum(counts.values())
            out[f"{kind}_of_type_{method}"] = {
                "rows": n, "right": counts["right"], "wrong": counts["wrong"],
                "ask": counts["ask"], "accuracy": counts["right"] / n if n else 0.0}
        return out


def evaluate_grounding(rows: pd.DataFrame, rooms: Mapping[str, RealRoom],
                       classifier: Any = None, model_entities: bool = True) -> dict[str, Any]:
    """The figures of the module docstring over ``rows`` (dataset rows with the entity and
    room columns) in ``rooms``; the entities from the classifier's entity head where it has
    one (and ``model_entities``), else by the names table's rules."""
    tagged = None
    if classifier is not None and model_entities and classifier.tag_set is not None:
        tagged = classifier.extract_entities(list(rows["text"]))
    spans = {role: SpanCounts() for role in ROLES}
    counts = {role: GroundingCounts() for role in ("target", "receptacle")}
    texts, features, plan_truth = [], [], []
    nameable = 0
    names = default_names()
    for k, row in enumerate(rows.itertuples(index=False)):
        room = rooms[row.trial_id]
        scene = parse_scene(room_scene(room, (row.agent_x, row.agent_z), row.agent_heading,
                                       bool(row.holding), (row.target_x, row.target_z)))
        entities = find_entities(row.text, scene) if tagged is None \
            else typed_entities(row.text, tagged[k], scene)
        predicted = {(e.entity, e.start, e.end) for e in entities}
        gold = entity_spans(row.entities)
        for role in ROLES:
            p = {s for s in predicted if s[0] == role}
            g = {s for s in gold if s[0] == role}
            spans[role].true_positive += len(p & g)
            spans[role].predicted += len(p)
            spans[role].gold += len(g)
        gold_roles = {e["entity"] for e in row.entities}
        results = {method: ground(row.text, scene, entities, cues=(method == "cues"))
                   for method in ("cues", "nearest")}
        truth = {"target": row.target_id, "receptacle": row.receptacle_id}
        for role in ("target", "receptacle"):
            named = role in gold_roles or (role == "target" and row.holding)
            if not named or pd.isna(truth[role]):
                continue
            if role == "target" and not row.holding:
                real = room.get(truth[role])
                if abs(real.x - row.target_x) > 0.01 or abs(real.z - row.target_z) > 0.01:
                    continue  # the placement moved it
            true_type = room.get(truth[role]).type
            several = len(room.of_type(true_type)) > 1
            counts[role].rows += 1
            chosen = getattr(results["cues"], role)
            counts[role].type_right += chosen is not None and chosen.type == true_type
            for method, result in results.items():
                chosen = getattr(result, role)
                if result.candidates.get(role) is not None:
                    outcome = "ask"
                else:
                    outcome = "right" if chosen is not None and chosen.id == truth[role] else "wrong"
                counts[role].add(several, method, outcome)
        if classifier is not None:
            values, _ = grounded_features(scene, results["cues"])
            texts.append(row.text)
            features.append(list(values))
            origin = getattr(row, "origin_id", None)
            origin_type = room.get(origin).type if isinstance(origin, str) else None
            plan_truth.append((row.intent, results["cues"], scene,
                               (row.target_type, row.receptacle_type, origin_type)))
            named_types = {t for mention in names.find(row.text) for t in mention.types}
            nameable += words_name_plan(row.intent, bool(row.holding), named_types,
                                        row.target_type, row.receptacle_type, origin_type)
    report: dict[str, Any] = {
        "rows": len(rows),
        "entities": {role: spans[role].scores() for role in ROLES},
        "grounding": {role: c.to_dict() for role, c in counts.items()},
        "extractor": ("NamesTable rules (mmintent.serving.grounding)" if tagged is None
                      else "DIETClassifier (the model's entity head)"),
    }
    if classifier is not None and texts:
        predictions = classifier.predict_batch(texts, np.asarray(features, dtype=np.float64))
        right = intent_right = asked = 0
        for prediction, (intent, grounding, scene, types) in zip(predictions, plan_truth):
            ok_intent = prediction.intent == intent
            intent_right += ok_intent
            if getattr(prediction, "decision", "act") != "act":
                asked += 1
                continue
            plan, decision, _ = room_decision(prediction.intent, scene, grounding)
            if decision != "act":
                asked += 1
                continue
            right += ok_intent and plan_arguments_right(plan, scene, *types)
        n = len(texts)
        report["end_to_end"] = {"rows": n, "intent_accuracy": intent_right / n,
                                "plan_accuracy": right / n, "plan_ask": asked / n,
                                "plan_wrong": (n - right - asked) / n,
                                "words_name_plan": nameable / n}
    return report


def words_name_plan(intent: str, holding: bool, named_types: set[str], target_type: str,
                    receptacle_type: str, origin_type: str | None) -> bool:
    """Whether words naming ``named_types`` name every object the true plan of ``intent``
    acts on, in a type ``plan_arguments_right`` accepts for it: the target's type for picking
    it up and for putting it (unless it is held from the start), the receptacle's for putting
    and for going to it, the target's or its origin's for going to the target."""
    steps = list(intent_actions(intent))
    carrying = holding
    for index, step in enumerate(steps):
        if step == PICK_UP:
            needed = {target_type}
            carrying = True
        elif step == PUT:
            if not holding and target_type not in named_types:
                return False
            needed = {receptacle_type}
            carrying = False
        elif object_role(steps, index, carrying) == TARGET_ROLE:
            needed = {target_type, origin_type}
        else:
            needed = {receptacle_type}
        if not needed & named_types:
            return False
    return True


def plan_arguments_right(plan: Any, scene: Any, target_type: str, receptacle_type: str,
                         origin_type: str | None) -> bool:
    """Whether every step of a room's ``plan`` acts on an object of the right type: picking up
    and putting the target (of ``target_type``), putting into the receptacle; a GoToLocation or
    RotateAgent for the target goes to it or, where the words name only its place, to its
    origin (``origin_type``); one for the receptacle goes to the receptacle."""
    types = {o.id: o.type for o in scene.objects}
    holding = scene.held is not None
    steps = [step.action for step in plan.actions]
    for index, step in enumerate(plan.actions):
        args = step.args
        if step.action == PICK_UP:
            ok, holding = types.get(args["object"]) == target_type, True
        elif step.action == PUT:
            ok = (types.get(args["object"]) == target_type
                  and types.get(args["receptacle"]) == receptacle_type)
            holding = False
        else:
            for_target = object_role(steps, index, holding) == TARGET_ROLE
            place = types.get(args.get("destination", args.get("toward")))
            ok = (place in (target_type, origin_type) if for_target
                  else place == receptacle_type)
        if not ok:
            return False
    return True


REQUIRED_COLUMNS = ("trial_id", "text", "features", "intent", "holding", "agent_x", "agent_z",
                    "agent_heading", "target_type", "target_x", "target_z", "receptacle_type",
                    "entities", "target_id", "receptacle_id")


def evaluate_in_rooms(classifier: Any, data_file: Path, rooms_file: Path,
                      out_dir: Path | None = None) -> dict[str, Any]:
    """``evaluate_grounding`` of the rows of ``data_file`` in the rooms of ``rooms_file``
    (``mmintent prepare`` writes both); with ``out_dir``, also ``grounding.json`` there.
    DataError naming the file and what is missing if they do not fit together."""
    data_file, rooms_file = Path(data_file), Path(rooms_file)
    try:
        rows = pd.read_parquet(data_file)
    except Exception as error:  # pyarrow raises several types for damaged files
        raise DataError(f"{data_file}: not a readable Parquet file ({error})") from None
    missing = [c for c in REQUIRED_COLUMNS if c not in rows.columns]
    if missing:
        raise DataError(f"{data_file}: missing column(s) {', '.join(missing)} needed to place "
                        "rows in their rooms (build the data with mmintent prepare)")
    rooms = read_rooms(rooms_file)
    absent = sorted(set(rows["trial_id"]) - set(rooms))
    if absent:
        raise DataError(f"{rooms_file}: no room for trial {absent[0]!r} of {data_file} "
                        f"({len(absent)} trial(s) missing): use the rooms.parquet of the same "
                        "build")
    figures = evaluate_grounding(rows, rooms, classifier)
    if classifier is not None and classifier.tag_set is not None:  # the rules, for comparison
        figures["names_table"] = evaluate_grounding(rows, rooms, classifier,
                                                    model_entities=False)
    figures["data_file"], figures["rooms_file"] = str(data_file), str(rooms_file)
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "grounding.json").write_text(json.dumps(figures, indent=2) + "\n",
                                                      encoding="utf-8")
    return figures


def grounding_summary(figures: dict[str, Any]) -> str:
    """A few lines for the terminal (and those of the names table's rules beside a model's
    entity head)."""
    lines = [f"in real rooms ({figures['rows']:,} rows, entities by {figures['extractor']}):"]
    for role, scores in figures["entities"].items():
        lines.append(f"  entities {role:<11s}P {scores['precision']:.3f}  R "
                     f"{scores['recall']:.3f}  F1 {scores['f1']:.3f}  ({scores['support']:,})")
    for role, counts in figures["grounding"].items():
        parts = [f"type right {counts['type_accuracy']:.3f}"]
        for kind in ("one", "several"):
            for method in ("cues", "nearest"):
                entry = counts.get(f"{kind}_of_type_{method}")
                if entry and (method == "cues" or kind == "several"):
                    parts.append(f"{kind} of type ({method}) {entry['accuracy']:.3f}, "
                                 f"{entry['ask']} ask of {entry['rows']:,}")
        lines.append(f"  grounding {role:<11s}" + "; ".join(parts))
    if "end_to_end" in figures:
        end = figures["end_to_end"]
        lines.append(f"  end to end: intent {end['intent_accuracy']:.3f}; plan right "
                     f"{end['plan_accuracy']:.3f}, ask {end['plan_ask']:.3f}, wrong "
                     f"{end['plan_wrong']:.3f}; the words name every object of the plan in "
                     f"{end['words_name_plan']:.3f} of the rows (the bound of any reading of "
                     "the words)")
    if "names_table" in figures:
        lines.append(grounding_summary(figures["names_table"]))
    return "\n".join(lines)
