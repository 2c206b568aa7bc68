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
from mmintent.serving.plans import Plan, build_plan
from mmintent.serving.scene import Scene, parse_features

if TYPE_CHECKING:
    from mmintent.models.classifier import IntentClassifier, Prediction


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

    def to_dict(self) -> dict[str, Any]:
        """The JSON answer: the ``decision`` (act / ask / refuse / stop) and its ``reason``,
        Rasa's ``text``/``intent``/``intent_ranking``/``entities``, the plan (``actions``,
        ``plan``), the ``out_of_scope_score``, the ``features`` used and ``notes``."""
        score = self.prediction.out_of_scope_score
        return {
            "text": self.text,
            "decision": self.prediction.decision,
            "reason": self.prediction.reason,
            "intent": {"name": self.prediction.intent,
                       "confidence": float(self.prediction.confidence)},
            "intent_ranking": [
                {"name": name, "confidence": float(confidence)}
                for name, confidence in self.prediction.ranking
            ],
            "entities": [],
            "actions": [step.to_dict() for step in self.plan.actions],
            "plan": self.plan.text(),
            "grounded": self.plan.grounded,
            "out_of_scope_score": None if score is None else float(score),
            "features": [float(value) for value in self.features],
            "notes": list(self.plan.notes),
        }


def _context_features(scene: Scene | None, features: Sequence[float] | None
                      ) -> SceneFeatureValues:
    """The scene features of one item: computed from its scene, or its given features
    validated (features validated where they entered pass through unchanged)."""
    if (scene is None) == (features is None):
        raise DataError("give exactly one of a scene or the scene features")
    return scene.features() if scene is not None else parse_features(features)


def _plan(prediction: Prediction, scene: Scene | None, context: tuple[float, ...]) -> Plan:
    """The plan of an ``act``; no steps for the other decisions."""
    if prediction.decision == ACT:
        return build_plan(prediction.intent, scene=scene, features=context)
    return Plan(intent=prediction.intent, actions=(), grounded=scene is not None)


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
    contexts = [_context_features(s, f) for s, f in zip(scenes, features)]
    matrix = np.asarray(contexts, dtype=np.float64).reshape(len(texts), SCENE_DIM)  # (N, D)
    groups: dict[tuple[float | None, float | None], list[int]] = {}
    for i, pair in enumerate(thresholds):
        groups.setdefault(tuple(pair), []).append(i)
    predictions: list[Prediction | None] = [None] * len(texts)
    for (ask, refuse), members in groups.items():
        batch = classifier.predict_batch([texts[i] for i in members], matrix[members],
                                         ask_threshold=ask, refuse_threshold=refuse)
        for i, prediction in zip(members, batch):
            predictions[i] = prediction
    return [
        Interpretation(text=text, features=context, prediction=prediction,
                       plan=_plan(prediction, scene, context))
        for text, scene, context, prediction in zip(texts, scenes, contexts, predictions)
    ]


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
    context = _context_features(scene, features)
    prediction = classifier.predict(text, context, ask_threshold=ask_threshold,
                                    refuse_threshold=refuse_threshold)
    return Interpretation(text=text, features=context, prediction=prediction,
                          plan=_plan(prediction, scene, context))

