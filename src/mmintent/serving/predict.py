"""Predicting on a live scene: a command plus a scene (or its 4 features) in, the intent,
its confidence, the ranking and the concrete plan out.

``interpret`` / ``interpret_batch`` are the one path from input to answer; both the
``mmintent predict`` command and the HTTP service (``mmintent.serving.server``) call them, so the
two always answer alike. ``Interpretation.to_dict`` is the answer's JSON shape, with
``intent`` and ``intent_ranking`` shaped as in Rasa's ``/model/parse``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mmintent.core.errors import DataError
from mmintent.core.inputs import MAX_TEXT_CHARS, command_problem
from mmintent.serving.plans import Plan, build_plan
from mmintent.serving.scene import FEATURE_NAMES, Scene, load_scene, parse_features, parse_features_text

if TYPE_CHECKING:
    from mmintent.models.classifier import IntentClassifier, Prediction

RANKING_SHOWN = 5  # ranking entries printed by ``mmintent predict`` (JSON carries all)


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
    features: tuple[float, ...]  # the 4 scene features the model saw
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

    def render(self, ranking_shown: int = RANKING_SHOWN) -> str:
        """A readable report for the terminal."""
        named = "  ".join(f"{name}={value:.3f}" for name, value in zip(FEATURE_NAMES,
                                                                        self.features))
        lines = [
            f"text:       {self.text}",
            f"features:   {named}",
            f"intent:     {self.prediction.intent} (confidence {self.prediction.confidence:.3f})",
            "ranking:",
        ]
        for rank, (name, confidence) in enumerate(self.prediction.ranking[:ranking_shown], 1):
            lines.append(f"  {rank:2d}. {name:<48s} {confidence:.3f}")
        lines.append("plan:")
        for number, step in enumerate(self.plan.actions, 1):
            lines.append(f"  {number}. {step.text()}")
        for note in self.plan.notes:
            lines.append(f"note: {note}")
        return "\n".join(lines)


def _context_features(scene: Scene | None, features: Sequence[float] | None) -> tuple[float, ...]:
    if (scene is None) == (features is None):
        raise DataError("give exactly one of a scene or the 4 scene features")
    return tuple(scene.features()) if scene is not None else parse_features(features)


def interpret_batch(
    classifier: IntentClassifier,
    texts: Sequence[str],
    scenes: Sequence[Scene | None],
    features: Sequence[Sequence[float] | None],
) -> list[Interpretation]:
    """Interpret N commands at once (one ``predict_batch`` call); item i has a scene or,
    when ``scenes[i]`` is None, its 4 features ``features[i]``."""
    if not len(texts) == len(scenes) == len(features):
        raise ValueError("texts, scenes and features must have the same length")
    if not texts:
        return []
    contexts = [_context_features(s, f) for s, f in zip(scenes, features)]
    matrix = np.asarray(contexts, dtype=np.float64).reshape(len(texts), 4)  # (N, 4)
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
    """Interpret one command in a scene, or with its 4 scene features."""
    context = _context_features(scene, features)
    prediction = classifier.predict(text, context)
    plan = build_plan(prediction.intent, scene=scene, features=context)
    return Interpretation(text=text, features=context, prediction=prediction, plan=plan)


def predict_command(
    model_dir: str | Path,
    text: str,
    scene_file: str | Path | None,
    features: str | None,
    as_json: bool = False,
) -> int:
    """``mmintent predict``: print the intent, confidence, ranking and plan of ``text`` in
    the scene of ``scene_file`` (or with ``features``, "a,b,c,d"). Bad input raises a
    MmintentError naming what is wrong (the CLI prints it and exits 2); returns 0."""
    from mmintent.models.classifier import IntentClassifier

    text = check_text(text, MAX_TEXT_CHARS, field="the command")
    if (scene_file is None) == (features is None):
        raise DataError("give exactly one of --scene FILE or --features a,b,c,d")
    scene = load_scene(scene_file) if scene_file is not None else None
    values = parse_features_text(features) if features is not None else None
    classifier = IntentClassifier.load(model_dir)
    answer = interpret(classifier, text, scene=scene, features=values)
    if as_json:
        print(json.dumps(answer.to_dict(), indent=2))
    else:
        print(answer.render())
        print(f"model:      {classifier.name} ({model_dir})")
    return 0
