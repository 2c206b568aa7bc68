"""Predicting on a live scene: a command plus a scene (or its scene features) in, the intent,
its confidence, the ranking and the concrete plan out.

``interpret`` / ``interpret_batch`` are the one path from input to answer; both the
``mmintent predict`` command and the HTTP service (``mmintent.serving.server``) call them, so the
two always answer alike. ``Interpretation.to_dict`` is the answer's JSON shape, with
``intent`` and ``intent_ranking`` shaped as in Rasa's ``/model/parse``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from mmintent.core.errors import DataError
from mmintent.core.inputs import command_problem
from mmintent.core.scene_features import SCENE_DIM, SceneFeatureValues
from mmintent.scope.decisions import ACT
from mmintent.serving.grounding import (
    Entity, Grounding, find_entities, ground, grounded_features, typed_entities,
)
from mmintent.serving.plans import Plan, build_plan, room_decision
from mmintent.serving.scene import Scene, parse_features

if TYPE_CHECKING:
    from mmintent.models.bilou import TaggedEntity
    from mmintent.models.classifier import IntentClassifier, Prediction

# interpret_batch answers groups of up to this many commands one by one on the model's answer
# path (NumPy) where it has one, larger ones with torch's batched forward: the service's
# batches are at most 64 (serving.server.DEFAULT_MAX_BATCH), and at those sizes one command on
# the answer path costs less CPU than its share of a torch batch (benchmarks/bench_serve.py)
ANSWER_PATH_MAX_BATCH = 64


def check_text(text: Any, max_chars: int | None = None, field: str = "text") -> str:
    """Refuse a command that is not a string, empty, whitespace only or too long."""
    problem = command_problem(text, max_chars)
    if problem is not None:
        raise DataError(f"{field}: {problem}")
    return text


@dataclass(frozen=True)
class Interpretation:
    """The answer for one command in one scene."""

    text: str  # the command as given
    features: SceneFeatureValues  # the scene features the model saw
    prediction: Prediction  # the decision, intent, confidence and ranking (best first)
    plan: Plan  # the predicted intent's concrete steps (none unless the decision is act)
    entities: tuple[Entity, ...] = ()  # the objects the words name (a room only)
    grounding: Grounding | None = None  # which of the room's objects they are (a room only)
    # ask when the room does not say which object is meant (or, for speech, when another
    # reading of the recording would do otherwise: ``mmintent.serving.listen``)
    grounding_decision: str = ACT
    grounding_reason: str = ""  # why, ready to be said to the person ('' for act)
    notes: tuple[str, ...] = ()  # what the grounding had to stand in for

    @property
    def decision(self) -> str:
        """The model's decision (act, ask, refuse, stop), or ask where it would act but the
        room does not say which object the command means."""
        if self.prediction.decision != ACT:
            return self.prediction.decision
        return self.grounding_decision

    @property
    def reason(self) -> str:
        if self.prediction.decision != ACT:
            return self.prediction.reason
        return self.grounding_reason

    def to_dict(self) -> dict[str, Any]:
        """The JSON answer: the ``decision`` (act / ask / refuse / stop) and its ``reason``,
        Rasa's ``text``/``intent``/``intent_ranking``/``entities``, the plan (``actions``,
        ``plan``), the ``out_of_scope_score``, the ``features`` used and ``notes``."""
        score = self.prediction.out_of_scope_score
        return {
            "text": self.text,
            "decision": self.decision,
            "reason": self.reason,
            "intent": {"name": self.prediction.intent,
                       "confidence": float(self.prediction.confidence)},
            "intent_ranking": [
                {"name": name, "confidence": float(confidence)}
                for name, confidence in self.prediction.ranking
            ],
            "entities": [entity.to_dict() for entity in self.entities],
            "actions": [step.to_dict() for step in self.plan.actions],
            "plan": self.plan.text(),
            "grounded": self.plan.grounded,
            "grounding": None if self.grounding is None else self.grounding.to_dict(),
            "out_of_scope_score": None if score is None else float(score),
            "features": [float(value) for value in self.features],
            "notes": list(self.notes) + list(self.plan.notes),
        }


@dataclass(frozen=True)
class _Context:
    """What one item gives the model, and, for a room, how its objects were found."""

    features: SceneFeatureValues
    entities: tuple[Entity, ...] = ()
    grounding: Grounding | None = None
    notes: tuple[str, ...] = ()


def _context(text: str, scene: Scene | None, features: Sequence[float] | None,
             tagged: Sequence[TaggedEntity] | None = None) -> _Context:
    """The scene features of one item: computed from its scene (a room once its objects are
    grounded: from the entities the model's entity head found, ``tagged``, or without one by
    the names table's rules), or its given features validated (features validated where they
    entered pass through unchanged)."""
    if (scene is None) == (features is None):
        raise DataError("give exactly one of a scene or the scene features")
    if scene is None:
        return _Context(parse_features(features))
    if not scene.is_room:
        return _Context(scene.features())
    entities = tuple(find_entities(text, scene) if tagged is None
                     else typed_entities(text, tagged, scene))
    grounding = ground(text, scene, entities)
    values, notes = grounded_features(scene, grounding)
    return _Context(values, entities, grounding, tuple(notes))


def _answer(text: str, scene: Scene | None, context: _Context,
            prediction: Prediction) -> Interpretation:
    """The answer: the plan of an ``act`` (on the room's ids for a room), no steps for the
    other decisions; in a room, ``ask`` where the grounding cannot say which object is meant or
    a step of the plan needs an object the words do not name."""
    if context.grounding is None:
        if prediction.decision == ACT:
            plan = build_plan(prediction.intent, scene=scene, features=context.features)
        else:
            plan = Plan(intent=prediction.intent, actions=(), grounded=scene is not None)
        return Interpretation(text, context.features, prediction, plan,
                              tuple(typed_entities(text, prediction.entities)))
    if prediction.decision != ACT:  # stop, refuse or ask: no plan, whatever the room holds
        plan = Plan(intent=prediction.intent, actions=(), grounded=False)
        return Interpretation(text, context.features, prediction, plan, context.entities,
                              context.grounding, ACT, "", context.notes)
    plan, decision, reason = room_decision(prediction.intent, scene, context.grounding)
    if decision != ACT:
        plan = Plan(intent=prediction.intent, actions=(), grounded=False, notes=plan.notes)
    return Interpretation(text, context.features, prediction, plan, context.entities,
                          context.grounding, decision, reason, context.notes)


def interpret_batch(
    classifier: IntentClassifier,
    texts: Sequence[str],
    scenes: Sequence[Scene | None],
    features: Sequence[Sequence[float] | None],
    thresholds: Sequence[tuple[float | None, float | None]] | None = None,
) -> list[Interpretation]:
    """Interpret N commands at once; item i has a scene or, when ``scenes[i]`` is None, its
    scene features ``features[i]``, and optionally its own (ask, refuse) thresholds. Items with
    the same thresholds share one ``predict_batch`` call."""
    if not len(texts) == len(scenes) == len(features):
        raise ValueError("texts, scenes and features must have the same length")
    if not texts:
        return []
    thresholds = list(thresholds) if thresholds is not None else [(None, None)] * len(texts)
    if len(thresholds) != len(texts):
        raise ValueError("thresholds must have one entry per text")
    if classifier.answer is not None and len(texts) <= ANSWER_PATH_MAX_BATCH:
        # one by one on the answer path, each command's entities and intent in turn: its
        # text is encoded once (the encoding its entities made is kept for its intent), and
        # at the service's batch sizes one command there costs less than its share of a
        # torch batch
        return [interpret(classifier, text, scene, feature, ask, refuse)
                for text, scene, feature, (ask, refuse)
                in zip(texts, scenes, features, thresholds)]
    rooms = [i for i, s in enumerate(scenes) if s is not None and s.is_room]
    tagged: list[Sequence[TaggedEntity] | None] = [None] * len(texts)
    if rooms and classifier.tag_set is not None:
        for i, found in zip(rooms, classifier.extract_entities([texts[i] for i in rooms])):
            tagged[i] = found
    contexts = [_context(t, s, f, e) for t, s, f, e in zip(texts, scenes, features, tagged)]
    matrix = np.asarray([c.features for c in contexts], dtype=np.float64).reshape(
        len(texts), SCENE_DIM)  # (N, D)
    groups: dict[tuple[float | None, float | None], list[int]] = {}
    for i, pair in enumerate(thresholds):
        groups.setdefault(tuple(pair), []).append(i)
    predictions: list[Prediction | None] = [None] * len(texts)
    for (ask, refuse), members in groups.items():
        batch = classifier.predict_batch([texts[i] for i in members], matrix[members],
                                         ask_threshold=ask, refuse_threshold=refuse)
        for i, prediction in zip(members, batch):
            predictions[i] = prediction
    return [_answer(text, scene, context, prediction)
            for text, scene, context, prediction in zip(texts, scenes, contexts, predictions)]


def interpret(
    classifier: IntentClassifier,
    text: str,
    scene: Scene | None = None,
    features: Sequence[float] | None = None,
    ask_threshold: float | None = None,
    refuse_threshold: float | None = None,
) -> Interpretation:
    """Interpret one command in a scene, or with its scene features (thresholds given
    here replace the model folder's)."""
    tagged = None
    if scene is not None and scene.is_room and classifier.tag_set is not None:
        tagged = classifier.extract_entities([text])[0]
    context = _context(text, scene, features, tagged)
    prediction = classifier.predict(text, context.features, ask_threshold=ask_threshold,
                                    refuse_threshold=refuse_threshold)
    return _answer(text, scene, context, prediction)

