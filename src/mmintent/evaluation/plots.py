"""Figures of the evaluation and the reproduction report: the confusion matrix and the
accuracy against the augmentation ratio. matplotlib is imported where used (Agg backend, no
display needed)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mmintent.core.intents import INTENTS

_SHORT_ACTIONS = {
    "GoToLocation": "Go",
    "RotateAgent": "Rot",
    "PickUpObject": "Pick",
    "PutObject": "Put",
}


def short_intent(intent: str) -> str:
    """A compact name for axis labels: ``GoToLocation+PickUpObject`` -> ``Go+Pick``."""
    return "+".join(_SHORT_ACTIONS.get(action, action) for action in intent.split("+"))


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_confusion(
    matrix: np.ndarray, path: Path, title: str, labels: Sequence[str] = INTENTS
) -> Path:
    """Write a (K, K) confusion matrix (rows true, columns predicted) as a PNG heat map.

    Colours are row-normalised (recall per true intent) so that rare intents show as clearly
    as frequent ones; every non-zero cell carries its count.
    """
    plt = _pyplot()
    matrix = np.asarray(matrix, dtype=np.int64)
    support = matrix.sum(axis=1, keepdims=True)  # (K, 1)
    share = np.divide(matrix, support, out=np.zeros(matrix.shape), where=support > 0)
    names = [short_intent(label) for label in labels]
    fig, ax = plt.subplots(figsize=(11, 9.5))
    image = ax.imshow(share, cmap="Blues", vmin=0.0, vmax=1.0)
    for i in range(matrix.shape[0]):
        for j in range(matrix.shape[1]):
            if matrix[i, j]:
                color = "white" if share[i, j] > 0.6 else "black"
                ax.text(j, i, str(matrix[i, j]), ha="center", va="center", fontsize=7,
                        color=color)
    ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_xlabel("predicted intent")
    ax.set_ylabel("true intent")
    ax.set_title(title, fontsize=10)
    fig.colorbar(image, ax=ax, fraction=0.04, label="share of the true intent's rows")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_augmentation(
    ratios_pct: Sequence[float],
    accuracy_mean: Sequence[float],
    accuracy_std: Sequence[float],
    paper_accuracy: Sequence[float],
    path: Path,
    title: str,
) -> Path:
    """Write DIET-M test accuracy against the share of augmented train annotations, ours
    (mean with a bar of one standard deviation over seeds) beside the paper's Table 4."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.errorbar(ratios_pct, accuracy_mean, yerr=accuracy_std, marker="o", capsize=4,
                label="this reproduction (mean ± std over seeds)")
    ax.plot(ratios_pct, paper_accuracy, marker="s", linestyle="--", color="gray",
            label="paper, Table 4")
    ax.set_xlabel("augmented train annotations (%)")
    ax.set_ylabel("test accuracy")
    ax.set_xticks(list(ratios_pct))
    low = min(min(accuracy_mean), min(paper_accuracy))
    ax.set_ylim(max(0.0, low - 0.05), 1.0)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_reliability(curves: dict[str, list[dict]], path: Path, title: str) -> Path:
    """Write a reliability diagram: per confidence bin (``calibration.reliability_bins``),
    accuracy against mean confidence, one line per curve (e.g. before and after
    calibration), the diagonal for perfect calibration, and the rows per bin below."""
    plt = _pyplot()
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(5.5, 6.5), sharex=True,
                                         gridspec_kw={"height_ratios": [3, 1]})
    top.plot([0, 1], [0, 1], color="grey", linestyle=":", linewidth=1, label="calibrated")
    for (name, bins), marker in zip(curves.items(), "osd^"):
        used = [b for b in bins if b["count"]]
        top.plot([b["confidence"] for b in used], [b["accuracy"] for b in used],
                 marker=marker, label=name)
    top.set_ylabel("accuracy")
    top.set_xlim(0, 1)
    top.set_ylim(0, 1.02)
    top.legend(loc="upper left", fontsize=8)
    top.set_title(title, fontsize=9)
    first = next(iter(curves.values()))
    centres = [(b["low"] + b["high"]) / 2 for b in first]
    width = first[0]["high"] - first[0]["low"]
    for offset, (name, bins) in zip((-0.25, 0.25), curves.items()):
        bottom.bar([c + offset * width for c in centres], [max(b["count"], 0) for b in bins],
                   width=width / 2, label=name)
    bottom.set_yscale("symlog")
    bottom.set_xlabel("confidence")
    bottom.set_ylabel("rows")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
