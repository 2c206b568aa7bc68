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
    prediction: Prediction  # the model's intent, confidence and ranking (best first)
    plan: Plan  # the predicted intent's concrete steps

    def to_dict(self) -> dict[str, Any]:
        """The JSON answer: Rasa's ``text``/``intent``/``intent_ranking``/``entities`` plus
        the plan (``actions``, ``plan``), the ``features`` used and ``notes``."""
        return {
            "text": self.text,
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


def interpret_batch(
    classifier: IntentClassifier,
    texts: Sequence[str],
    scenes: Sequence[Scene | None],
    features: Sequence[Sequence[float] | None],
) -> list[Interpretation]:
    """Interpret N commands at once (one ``predict_batch`` call); item i has a scene or,
    when ``scenes[i]`` is None, its scene features ``features[i]``."""
    if not len(texts) == len(scenes) == len(features):
        raise ValueError("texts, scenes and features must have the same length")
    if not texts:
        return []
    contexts = [_context_features(s, f) for s, f in zip(scenes, features)]
    matrix = np.asarray(contexts, dtype=np.float64).reshape(len(texts), SCENE_DIM)  # (N, D)
    predictions = classifier.predict_batch(list(texts), matrix)
    return [
        Interpretation(
            text=text,
            features=context,
            prediction=prediction,
            plan=build_plan(prediction.intent, scene=scene, features=context),
        )
        for text, scene, context, prediction in zip(texts, scenes, contexts, predictions)
    ]


def interpret(
    classifier: IntentClassifier,
    text: str,
    scene: Scene | None = None,
    features: Sequence[float] | None = None,
) -> Interpretation:
    """Interpret one command in a scene, or with its scene features."""
    context = _context_features(scene, features)
    prediction = classifier.predict(text, context)
    plan = build_plan(prediction.intent, scene=scene, features=context)
    return Interpretation(text=text, features=context, prediction=prediction, plan=plan)
