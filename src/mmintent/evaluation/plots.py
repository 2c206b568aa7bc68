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
