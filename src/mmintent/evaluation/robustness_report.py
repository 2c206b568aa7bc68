"""What ``mmintent robustness`` finds, and its outputs: the scores of each model under each
perturbation (``Scores``), the run's report with its printed tables and ``robustness.json``,
the Markdown section of the reproduction report, and ``robustness.png``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

# Bins of the distance (metres) from the true scene to the nearest label boundary.
BOUNDARY_BINS_M = (0.0, 0.02, 0.05, 0.1, 0.2, 0.5, math.inf)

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
