"""The paper's findings checked one by one against the runs of a sweep. Each finding is a
statement of what the runs measured, worded by the numbers: a finding that does not hold says
so, with the measured reasons (seed spread, early stopping, distance to the text-only
ceiling), never with a fixed explanation."""

from __future__ import annotations

import numpy as np
import pandas as pd

from mmintent.models.registry import MODELS
from mmintent.reproduction.paper import FINDING_ORDER, PAPER_DIET_M_ACCURACY, PAPER_TABLE4

NEAR_CEILING = 0.02  # a text-only model this close to the ceiling has little left to win
ON_PAR = 0.01  # multi-intent accuracy this close to overall accuracy counts as on par


def model_label(model: str) -> str:
    """The registry's label of ``model`` (its name, for a model no longer registered)."""
    return MODELS[model].label if model in MODELS else model


def is_text_only(model: str) -> bool:
    return model in MODELS and MODELS[model].text_only


def run_mean(results: pd.DataFrame, model: str, pct: float, column: str = "accuracy") -> float:
    rows = results[(results["model"] == model) & (results["augment_pct"] == pct)]
    return float(rows[column].mean()) if len(rows) else float("nan")


def run_std(results: pd.DataFrame, model: str, pct: float, column: str = "accuracy") -> float:
    rows = results[(results["model"] == model) & (results["augment_pct"] == pct)]
    return float(rows[column].std(ddof=1)) if len(rows) > 1 else 0.0


def _verdict(better: str, worse: str, results: pd.DataFrame, quick: bool,
             ceiling: float | None) -> str:
    a, b = run_mean(results, better, 100.0), run_mean(results, worse, 100.0)
    spread = max(run_std(results, better, 100.0), run_std(results, worse, 100.0))
    text = f"{model_label(better)} {a:.4f} vs {model_label(worse)} {b:.4f} ({a - b:+.4f})"
    if np.isnan(a) or np.isnan(b):
        return f"{model_label(better)} > {model_label(worse)}: not measured (runs missing)"
    if a > b and (a - b) > 2 * spread:
        return f"{model_label(better)} > {model_label(worse)}: **holds**, {text}."
    if a > b:
        return (f"{model_label(better)} > {model_label(worse)}: holds on the means, {text}, "
                f"but within "
                f"twice the seed-to-seed spread ({spread:.4f}), so not a clear difference.")
    reasons = [_evidence(results, [(better, 100.0), (worse, 100.0)])]
    if is_text_only(better) and is_text_only(worse) and ceiling is not None:
        reasons.append(ceiling_distance(results, (better, worse), ceiling))
    if quick:
        reasons.append("this is a quick run (fewer epochs, less data)")
    return (f"{model_label(better)} > {model_label(worse)}: **does not hold**, {text}. Why: "
            f"{'; '.join(r for r in reasons if r)}.")


def _evidence(results: pd.DataFrame, settings: list[tuple[str, float]]) -> str:
    """What the runs say about a failed comparison: seed spread and early stopping."""
    parts = []
    seeds = results.groupby(["model", "augment_pct"]).size()
    spread = max(run_std(results, model, pct) for model, pct in settings)
    if min(seeds.get((m, p), 0) for m, p in settings) > 1:
        parts.append(f"the largest seed-to-seed standard deviation of these settings is "
                     f"{spread:.4f}")
    else:
        parts.append("with a single seed, noise between runs cannot be told apart")
    for model, pct in settings:
        rows = results[(results["model"] == model) & (results["augment_pct"] == pct)]
        if model == "majority" or rows.empty:
            continue
        best = ", ".join(f"{int(b)}/{int(e)}" for b, e in zip(rows["best_epoch"],
                                                              rows["epochs_run"]))
        parts.append(f"{model_label(model)} at {pct:g} %: best epoch / epochs run {best}")
    return "; ".join(parts)


def ceiling_distance(results: pd.DataFrame, models: tuple[str, ...], ceiling: float) -> str:
    """How far text-only ``models`` are from the text-only ceiling, in words and numbers."""
    gaps = {m: ceiling - run_mean(results, m, 100.0) for m in models}
    shown = ", ".join(f"{model_label(m)} {gap:+.4f}" for m, gap in gaps.items())
    if all(gap <= NEAR_CEILING for gap in gaps.values()):
        return (f"both are within {NEAR_CEILING} of the text-only ceiling of {ceiling:.4f} "
                f"measured on this test split (below it by: {shown}), so the words leave "
                f"neither much to win")
    return (f"the text-only ceiling of this test split is {ceiling:.4f} and they are below it "
            f"by: {shown}, so the text still leaves room that {model_label(models[0])} did "
            f"not take")


def findings(results: pd.DataFrame, quick: bool, ceiling: float | None = None) -> list[str]:
    """The findings section: ``ceiling`` is the text-only ceiling of the test split."""
    lines = []
    if quick:
        lines += ["**Quick run**: the verdicts below describe models trained briefly on part "
                  "of the data. They check that the pipeline works and are no test of the "
                  "paper's claims.", ""]
    dietm = results[(results["model"] == "diet-m") & (results["augment_pct"] == 100.0)]
    if len(dietm):
        mean = dietm["accuracy"].mean()
        status = "**reached**" if mean >= PAPER_DIET_M_ACCURACY else "**not reached**"
        lines.append(f"- DIET-M accuracy at least the paper's {PAPER_DIET_M_ACCURACY}: {status}, "
                     f"mean {mean:.4f} over {len(dietm)} seed(s) (min {dietm['accuracy'].min():.4f}"
                     f", max {dietm['accuracy'].max():.4f})"
                     + ("." if mean >= PAPER_DIET_M_ACCURACY else
                        f"; {_evidence(results, [('diet-m', 100.0)])}; the remaining errors "
                        f"are listed below by intent pair."))
    lines.append("- The ranking DIET-M > MLP-M > DIET > MLP > Majority, pair by pair (test "
                 "accuracy, mean over seeds):")
    for better, worse in zip(FINDING_ORDER, FINDING_ORDER[1:]):
        lines.append(f"  - {_verdict(better, worse, results, quick, ceiling)}")
    for multimodal, text_only in (("mlp-m", "mlp"), ("diet-m", "diet")):
        a, b = run_mean(results, multimodal, 100.0), run_mean(results, text_only, 100.0)
        if not (np.isnan(a) or np.isnan(b)):
            holds = "**holds**" if a > b else "**does not hold**"
            lines.append(f"- Scene features help {model_label(text_only)}: {holds}, "
                         f"{model_label(multimodal)} {a:.4f} vs {model_label(text_only)} {b:.4f}.")
    pcts = sorted(PAPER_TABLE4)
    means = [run_mean(results, "diet-m", pct) for pct in pcts]
    if not any(np.isnan(means)):
        steps = [f"{p:g} %: {m:.4f}" for p, m in zip(pcts, means)]
        rising = all(b > a for a, b in zip(means, means[1:]))
        if rising:
            lines.append(f"- Accuracy rises with the augmentation ratio: **holds** "
                         f"({', '.join(steps)}).")
        else:
            drops = [f"{p:g} % -> {q:g} %" for p, q, a, b in
                     zip(pcts, pcts[1:], means, means[1:]) if b <= a]
            pairs = [(p, q) for p, q, a, b in zip(pcts, pcts[1:], means, means[1:]) if b <= a]
            evidence = _evidence(results, [("diet-m", p) for pair in pairs for p in pair])
            sizes = []
            for p, q in pairs:
                drop = run_mean(results, "diet-m", p) - run_mean(results, "diet-m", q)
                spread = max(run_std(results, "diet-m", p), run_std(results, "diet-m", q))
                noise = ("within" if not np.isnan(spread) and drop <= 2 * spread
                         else "beyond" if not np.isnan(spread) else "with no seed spread to "
                         "compare with")
                sizes.append(f"{p:g} % -> {q:g} % falls by {drop:.4f}, {noise}"
                             + (f" twice the seed-to-seed spread ({spread:.4f})"
                                if not np.isnan(spread) else ""))
            lines.append(f"- Accuracy rises with the augmentation ratio: **does not hold** "
                         f"at {', '.join(drops)} ({', '.join(steps)}): {'; '.join(sizes)}. "
                         f"Measured: {evidence}"
                         + ("; and this is a quick run" if quick else "") + ".")
    if len(dietm) and dietm["multi_intent_accuracy"].notna().all():
        multi, overall = dietm["multi_intent_accuracy"].mean(), dietm["accuracy"].mean()
        verdict = "**holds**" if multi >= overall - ON_PAR else "**does not hold**"
        why = "" if multi >= overall - ON_PAR else (
            f" The multi-intent rows are {overall - multi:.4f} below all rows; the remaining "
            f"errors below show which commands" + ("; and this is a quick run" if quick
                                                 else "") + ".")
        lines.append(f"- DIET-M on multi-intent commands practically on par with all commands "
                     f"(paper 0.981 vs 0.985; here: within {ON_PAR}): {verdict}, "
                     f"{multi:.4f} vs {overall:.4f}.{why}")
    return lines
