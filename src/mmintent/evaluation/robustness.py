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
from dataclasses import asdict, dataclass, field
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
# Bins of the distance (metres) from the true scene to the nearest label boundary.
BOUNDARY_BINS_M = (0.0, 0.02, 0.05, 0.1, 0.2, 0.5, math.inf)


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


@dataclass
class Scores:
    """One model on one perturbation of one data set."""

    model: str
    data: str
    perturbation: str
    family: str
    strength: float
    n_rows: int
    accuracy: float
    multi_intent_accuracy: float | None
    rule_accuracy: float | None = None  # the label rule on the perturbed features (scene noise)
    model_matches_rule: float | None = None  # share of rows where model and that rule agree
    decisions: dict[str, dict[str, float]] | None = None  # decision -> share, accuracy
    by_boundary: list[dict[str, Any]] = field(default_factory=list)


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


@dataclass
class RobustnessReport:
    """Every score of a run, and the files written."""

    models: list[str]  # model folders
    data_file: str
    seed: int
    scores: list[Scores]
    seconds: float
    out_dir: Path | None = None
    files: list[Path] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"models": self.models, "data_file": self.data_file, "seed": self.seed,
                "seconds": round(self.seconds, 1),
                "boundary_bins_m": [b if math.isfinite(b) else None for b in BOUNDARY_BINS_M],
                "scores": [asdict(s) for s in self.scores]}

    def summary(self) -> str:
        """The table: one line per data set and perturbation, one column per model, with the
        drop from typed text and, for scene noise, the label rule's own accuracy."""
        lines = []
        for data in dict.fromkeys(s.data for s in self.scores):
            rows = [s for s in self.scores if s.data == data]
            models = list(dict.fromkeys(s.model for s in rows))
            header = f"{data:38}" + "".join(f"{m[-22:]:>24}" for m in models) + f"{'rule':>8}"
            lines += [header, "-" * len(header)]
            typed = {s.model: s.accuracy for s in rows if s.family == "typed"}
            for label in dict.fromkeys(s.perturbation for s in rows):
                line = f"{label:38}"
                rule = None
                for model in models:
                    s = next(x for x in rows if x.model == model and x.perturbation == label)
                    drop = "" if s.family == "typed" or model not in typed else \
                        f" ({100 * (s.accuracy - typed[model]):+.1f})"
                    line += f"{s.accuracy:>16.4f}{drop:>8}"
                    rule = s.rule_accuracy if s.rule_accuracy is not None else rule
                line += f"{rule:>8.4f}" if rule is not None else f"{'':>8}"
                lines.append(line)
            lines.append("")
        lines.append("(+/-: points against typed text; rule: the label rule itself on the noisy "
                     "features with the true command type)")
        lines += ["", *self.boundary_table()]
        if self.out_dir is not None:
            lines.append(f"files written to {self.out_dir}: "
                         + ", ".join(p.name for p in self.files))
        return "\n".join(lines)


    def boundary_table(self) -> list[str]:
        """Accuracy (and the label rule's) by the true scene's distance to the nearest
        boundary, under each position noise, for each model on the first data set."""
        data = self.scores[0].data
        rows = [s for s in self.scores if s.data == data
                and s.family in ("typed", "position noise") and s.by_boundary]
        if not rows:
            return []
        lines = [f"accuracy by distance to the nearest reach/angle boundary ({data}); "
                 "in brackets the label rule on the noisy features"]
        for model in dict.fromkeys(s.model for s in rows):
            mine = [s for s in rows if s.model == model]
            lines.append(f"{model:24}" + "".join(f"{s.perturbation[:22]:>24}" for s in mine))
            for index, first in enumerate(mine[0].by_boundary):
                if first.get("scene_independent"):
                    name = "scene-independent"
                else:
                    high = "inf" if first["high_m"] is None else f"{first['high_m']:g}"
                    name = f"{first['low_m']:g}-{high} m"
                line = f"{name + ' (' + str(first['n_rows']) + ')':24}"
                for s in mine:
                    b = s.by_boundary[index]
                    cell = "-" if b["accuracy"] is None else f"{b['accuracy']:.4f}"
                    if b["rule_accuracy"] is not None:
                        cell += f" ({b['rule_accuracy']:.4f})"
                    line += f"{cell:>24}"
                lines.append(line)
        return lines


def robustness_markdown(saved: dict[str, Any], image: str | None = None) -> list[str]:
    """The figures of a saved ``robustness.json`` as Markdown tables (one per data set:
    perturbations down, models across, with the label rule's accuracy for scene noise), for
    the reproduction report."""
    scores = saved.get("scores", [])
    lines = [f"`mmintent robustness` on {saved.get('data_file')} (seed {saved.get('seed')}); "
             "labels of the true scene; *rule*: the label rule itself on the noisy features "
             "with the true command type (the labels' own sensitivity).", ""]
    for data in dict.fromkeys(s["data"] for s in scores):
        rows = [s for s in scores if s["data"] == data]
        models = list(dict.fromkeys(s["model"] for s in rows))
        lines += [f"| {data} | " + " | ".join(models) + " | rule |",
                  "|---|" + "---:|" * (len(models) + 1)]
        for label in dict.fromkeys(s["perturbation"] for s in rows):
            cells, rule = [], None
            for model in models:
                found = [s for s in rows if s["model"] == model and s["perturbation"] == label]
                cells.append(f"{found[0]['accuracy']:.4f}" if found else "-")
                if found and found[0].get("rule_accuracy") is not None:
                    rule = found[0]["rule_accuracy"]
            lines.append(f"| {label} | " + " | ".join(cells)
                         + f" | {'' if rule is None else f'{rule:.4f}'} |")
        lines.append("")
    if image:
        lines += [f"![accuracy under the perturbations]({image})", ""]
    return lines


def plot_robustness(report: RobustnessReport, path: Path) -> Path:
    """Three panels: accuracy against the word error rate, against the position noise (with
    the label rule's), and against the distance to the nearest boundary at each noise."""
    from mmintent.evaluation.plots import _pyplot

    plt = _pyplot()
    data = report.scores[0].data
    rows = [s for s in report.scores if s.data == data]
    models = list(dict.fromkeys(s.model for s in rows))
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8))
    for index, model in enumerate(models):
        name = model
        mine = {s.perturbation: s for s in rows if s.model == model}
        typed, form = mine.get("typed"), mine.get("recogniser form")
        errors = sorted((s.strength, s.accuracy) for s in mine.values()
                        if s.family == "recogniser errors")
        if form is not None:
            xs, ys = [0.0, *[100 * r for r, _ in errors]], [form.accuracy, *[a for _, a in errors]]
            axes[0].plot(xs, ys, marker="o", label=f"{name}: recogniser form + errors")
        if typed is not None:
            axes[0].scatter([0.0], [typed.accuracy], marker="s", label=f"{name}: typed")
        noise = sorted((s.strength, s.accuracy, s.rule_accuracy) for s in mine.values()
                       if s.family == "position noise")
        if typed is not None and noise:
            xs = [0.0, *[n for n, _, _ in noise]]
            axes[1].plot(xs, [typed.accuracy, *[a for _, a, _ in noise]], marker="o",
                         label=f"{name}")
            if index == 0:
                axes[1].plot(xs, [1.0, *[r for _, _, r in noise]], linestyle="--",
                             color="grey", label="label rule on noisy features")
        if index == len(models) - 1:
            for s in [typed, *[m for m in mine.values() if m.family == "position noise"]]:
                if s is None:
                    continue
                bins = [b for b in s.by_boundary if b.get("low_m") is not None and b["n_rows"]]
                centres = [math.sqrt(max(b["low_m"], 0.005) * (b["high_m"] or 1.0))
                           for b in bins]
                axes[2].plot(centres, [b["accuracy"] for b in bins], marker="o",
                             label=f"{name}: {s.perturbation}")
    axes[0].set(xlabel="recogniser errors, % of words", ylabel="accuracy",
                title=f"speech recogniser text ({data})")
    axes[1].set(xlabel="position noise sigma, m", ylabel="accuracy",
                title="perception noise (labels of the true scene)")
    axes[2].set(xscale="log", xlabel="true scene's distance to the nearest boundary, m",
                ylabel="accuracy", title="accuracy near the reach/angle boundaries")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def robustness(model_dirs: Sequence[Path], data_file: Path, out_dir: Path | None = None,
               seed: int = 0, everyday: bool = True,
               perturbations: Sequence[Perturbation] = PERTURBATIONS,
               progress: bool = False) -> RobustnessReport:
    """Score each model in ``model_dirs`` on ``data_file`` under ``perturbations`` (and on
    the everyday set under ``EVERYDAY_PERTURBATIONS``); with ``out_dir``, write
    robustness.json and robustness.png there."""
    from mmintent.data.everyday import everyday_frame
    from mmintent.models.classifier import IntentClassifier

    started = time.perf_counter()
    sets = [(RobustnessData.from_file(Path(data_file)), tuple(perturbations))]
    if everyday:
        sets.append((RobustnessData.from_frame(everyday_frame(seed=seed), "everyday set",
                                               name="everyday"), EVERYDAY_PERTURBATIONS))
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
