"""``mmintent robustness``: a model's accuracy under the input it will really get.

For each model and each perturbation at each strength (``PERTURBATIONS``): accuracy, the
multi-intent rows' accuracy, and where the model makes decisions (predictions with a
``decision``), their shares. For scene noise also what the label rule itself gets right when
it is given the noisy features and the true command type (``rule_accuracy``): the part of
the loss that is the labels' own sensitivity to a few centimetres, which no model reading
those features can avoid; the rest is the model's. Then accuracy against the distance of
the true scene to the nearest reach (0.5 m) or angle (60 degrees) boundary, for each
position noise. The everyday-phrasing set (``mmintent.data.everyday``) is scored beside the data
file. Outputs: a printed table, ``robustness.json`` and ``robustness.png``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mmintent.core import geometry
from mmintent.core.errors import DataError
from mmintent.core.intents import intent_name
from mmintent.data.rows import read_labelled_rows
from mmintent.data.perturbations import (
    SceneRows, perceived_features, recogniser_errors, recogniser_form,
)
from mmintent.evaluation.robustness_report import (
    BOUNDARY_BINS_M, RobustnessReport, Scores, plot_robustness,
)


@dataclass(frozen=True)
class Perturbation:
    """One perturbation at one strength."""

    family: str  # "typed", "recogniser form", "recogniser errors", "filler", "repeat",
    # "drop", "sound_alike", "position noise", "heading noise"
    strength: float  # word rate (errors), sigma in metres (position), degrees (heading)

    @property
    def kind(self) -> str:
        if self.family in ("position noise", "heading noise"):
            return "scene"
        return "none" if self.family == "typed" else "text"

    @property
    def label(self) -> str:
        if self.family in ("typed", "recogniser form"):
            return self.family
        if self.family == "position noise":
            return f"position noise {self.strength:g} m"
        if self.family == "heading noise":
            return f"heading noise {self.strength:g} deg"
        return f"{self.family.replace('_', '-')} {100 * self.strength:g} %"


ERROR_RATES = (0.05, 0.1, 0.2)
POSITION_SIGMAS_M = (0.05, 0.1, 0.2)
HEADING_SIGMAS_DEG = (5.0, 10.0)
PERTURBATIONS: tuple[Perturbation, ...] = (
    Perturbation("typed", 0.0),
    Perturbation("recogniser form", 0.0),
    *(Perturbation("recogniser errors", r) for r in ERROR_RATES),
    *(Perturbation(kind, 0.1) for kind in ("filler", "repeat", "drop", "sound_alike")),
    *(Perturbation("position noise", s) for s in POSITION_SIGMAS_M),
    *(Perturbation("heading noise", s) for s in HEADING_SIGMAS_DEG),
)
EVERYDAY_PERTURBATIONS: tuple[Perturbation, ...] = (
    Perturbation("typed", 0.0), Perturbation("recogniser form", 0.0),
    Perturbation("recogniser errors", 0.1), Perturbation("position noise", 0.05),
)


@dataclass
class RobustnessData:
    """The rows a robustness run perturbs: texts, true scenes, commands, labels."""

    name: str  # "test.parquet", "everyday"
    frame: pd.DataFrame
    texts: list[str]
    features: np.ndarray  # (N, 4) of the true scenes
    intents: list[str]
    commands: list[str]
    multi_intent: np.ndarray  # (N,) bool
    scenes: SceneRows

    @classmethod
    def from_file(cls, path: Path) -> RobustnessData:
        data = read_labelled_rows(path)  # validates text, features, intent
        frame = pd.read_parquet(path).reset_index(drop=True)
        return cls.from_frame(frame, str(path), data.features, Path(path).name)

    @classmethod
    def from_frame(cls, frame: pd.DataFrame, source: str, features: np.ndarray | None = None,
                   name: str = "rows") -> RobustnessData:
        if "command" not in frame.columns:
            raise DataError(f"{source}: missing column 'command' (the command type, which the "
                            "label rule needs to score noisy scenes)")
        bad = [c for c in frame["command"] if c not in geometry.COMMANDS]
        if bad:
            raise DataError(f"{source}: column 'command': {bad[0]!r} is not one of "
                            f"{', '.join(geometry.COMMANDS)}")
        scenes = SceneRows.from_frame(frame, source)
        if features is None:
            features = np.stack(frame["features"].to_numpy()).astype(np.float64)
        multi = (frame["multi_intent"].to_numpy(bool) if "multi_intent" in frame.columns
                 else np.array([len(geometry.command_segments(c)) > 1 for c in frame["command"]]))
        return cls(name, frame, list(frame["text"]), features, list(frame["intent"]),
                   list(frame["command"]), multi, scenes)


def perturbed_inputs(data: RobustnessData, perturbation: Perturbation, seed: int
                     ) -> tuple[list[str], np.ndarray]:
    """The texts and scene features of ``data`` under ``perturbation``."""
    family, strength = perturbation.family, perturbation.strength
    if family == "typed":
        return data.texts, data.features
    if family == "recogniser form":
        return [recogniser_form(t) for t in data.texts], data.features
    if perturbation.kind == "text":
        kinds = ("filler", "repeat", "drop", "sound_alike") if family == "recogniser errors" \
            else (family,)
        cache: dict[str, str] = {}
        texts = []
        for text in data.texts:
            if text not in cache:
                cache[text] = recogniser_errors(text, strength, seed, kinds).text or text
            texts.append(cache[text])
        return texts, data.features
    if family == "position noise":
        return data.texts, perceived_features(data.scenes, strength, 0.0, seed)
    if family == "heading noise":
        return data.texts, perceived_features(data.scenes, 0.0, strength, seed)
    raise ValueError(f"unknown perturbation {family!r}")


def rule_intents(commands: Sequence[str], features: np.ndarray) -> list[str]:
    """The label rule applied to ``features`` with the true command types."""
    return [intent_name(geometry.command_actions(c, tuple(f))) for c, f in zip(commands, features)]


def boundary_distance_m(commands: Sequence[str], features: np.ndarray) -> np.ndarray:
    """(N,) how far (metres) each true scene is from the nearest place where its label
    changes: the next object's distance from the 0.5 m reach; within reach, the sideways
    move (arc length at its distance) that takes its bearing across 60 degrees; for H also
    the target's distance from the reach of its receptacle. Infinite for commands whose
    label does not depend on the scene (those that start by going somewhere)."""
    out = np.full(len(commands), math.inf)
    for i, (command, f) in enumerate(zip(commands, features)):
        if command.startswith("G"):
            continue
        holding = geometry.command_holding(command)
        next_distance, bearing = (f[1] if holding else f[0]), f[3]
        margins = [abs(next_distance - geometry.REACH_M)]
        if next_distance <= geometry.REACH_M:
            margins.append(next_distance * math.radians(abs(bearing
                                                            - geometry.FIELD_OF_ACTION_DEG)))
        if command == "H":
            margins.append(abs(f[2] - geometry.REACH_M))
        out[i] = min(margins)
    return out


def _decisions(predictions: list, correct: np.ndarray) -> dict[str, dict[str, float]] | None:
    values = [getattr(p, "decision", None) for p in predictions]
    if all(v is None for v in values):
        return None
    names = [str(getattr(v, "value", v)) for v in values]
    out = {}
    for name, count in sorted(Counter(names).items()):
        rows = np.array([n == name for n in names])
        out[name] = {"share": count / len(names), "accuracy": float(correct[rows].mean())}
    return out


def _by_boundary(distance: np.ndarray, correct: np.ndarray, rule_correct: np.ndarray | None
                 ) -> list[dict[str, Any]]:
    bins = []
    edges = BOUNDARY_BINS_M
    for low, high in zip(edges[:-1], edges[1:]):
        rows = (distance >= low) & (distance < high)
        bins.append({"low_m": low, "high_m": high if math.isfinite(high) else None,
                     "n_rows": int(rows.sum()),
                     "accuracy": float(correct[rows].mean()) if rows.any() else None,
                     "rule_accuracy": (float(rule_correct[rows].mean())
                                       if rule_correct is not None and rows.any() else None)})
    rows = ~np.isfinite(distance)
    bins.append({"low_m": None, "high_m": None, "scene_independent": True,
                 "n_rows": int(rows.sum()),
                 "accuracy": float(correct[rows].mean()) if rows.any() else None,
                 "rule_accuracy": (float(rule_correct[rows].mean())
                                   if rule_correct is not None and rows.any() else None)})
    return bins


def score(classifier, model: str, data: RobustnessData, perturbation: Perturbation, seed: int,
          distance: np.ndarray) -> Scores:
    """``classifier`` (named ``model`` in the scores) on ``data`` under ``perturbation``;
    ``distance`` is ``boundary_distance_m`` of the data's true scenes."""
    texts, features = perturbed_inputs(data, perturbation, seed)
    predictions = []
    for start in range(0, len(texts), 2048):
        predictions += classifier.predict_batch(texts[start:start + 2048],
                                                features[start:start + 2048])
    truth = np.asarray(data.intents, dtype=object)
    # the best of the 16 intents, whatever the decision (act / ask / refuse) made of it
    intents = np.asarray([getattr(p, "top_intent", p.intent) for p in predictions], dtype=object)
    correct = intents == truth
    rule_correct = None
    rule_acc = matches = None
    if perturbation.kind == "scene":
        rule = np.asarray(rule_intents(data.commands, features), dtype=object)
        rule_correct = rule == truth
        rule_acc = float(rule_correct.mean())
        matches = float((intents == rule).mean())
    multi = float(correct[data.multi_intent].mean()) if data.multi_intent.any() else None
    return Scores(model, data.name, perturbation.label, perturbation.family,
                  perturbation.strength, len(texts), float(correct.mean()), multi, rule_acc,
                  matches, _decisions(predictions, correct),
                  _by_boundary(distance, correct, rule_correct)
                  if perturbation.kind != "text" else [])


def robustness(model_dirs: Sequence[Path], data_file: Path, out_dir: Path | None = None,
               seed: int = 0, everyday: bool = True,
               perturbations: Sequence[Perturbation] = PERTURBATIONS,
               progress: bool = False, everyday_set: str = "test") -> RobustnessReport:
    """Score each model in ``model_dirs`` on ``data_file`` under ``perturbations`` (and on
    the everyday set ``everyday_set`` under ``EVERYDAY_PERTURBATIONS``: "test", "dev" or a
    commands file, ``everyday.resolve_set``); with ``out_dir``, write robustness.json and
    robustness.png there."""
    from mmintent.data.everyday import everyday_frame, resolve_set
    from mmintent.models.classifier import IntentClassifier

    started = time.perf_counter()
    sets = [(RobustnessData.from_file(Path(data_file)), tuple(perturbations))]
    if everyday:
        commands, name = resolve_set(everyday_set)
        sets.append((RobustnessData.from_frame(everyday_frame(commands, seed=seed),
                                               f"{name} set", name=name),
                     EVERYDAY_PERTURBATIONS))
    classifiers = [IntentClassifier.load(d) for d in model_dirs]
    scores = []
    for data, chosen in sets:
        distance = boundary_distance_m(data.commands, data.features)
        for classifier, folder in zip(classifiers, model_dirs):
            model = f"{classifier.name} ({Path(folder).name})"
            for perturbation in chosen:
                if progress:
                    print(f"{folder}: {data.name}: {perturbation.label}", file=sys.stderr,
                          flush=True)
                scores.append(score(classifier, model, data, perturbation, seed, distance))
    report = RobustnessReport([str(d) for d in model_dirs], str(data_file), seed, scores,
                              time.perf_counter() - started)
    if out_dir is not None:
        out_dir = Path(out_dir)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise DataError(f"cannot create output folder {out_dir}: {error}") from None
        json_path = out_dir / "robustness.json"
        json_path.write_text(json.dumps(report.to_json(), indent=1, allow_nan=False) + "\n")
        report.out_dir, report.files = out_dir, [json_path,
                                                 plot_robustness(report, out_dir / "robustness.png")]
    return report
