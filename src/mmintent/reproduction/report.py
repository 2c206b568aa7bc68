"""report.md of a reproduction sweep: Tables 3 and 4 beside the paper's numbers, the paper's
findings checked one by one, the DIET-M confusion matrix and remaining errors, run times and
the machine."""

from __future__ import annotations

import datetime as _dt
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from mmintent.core.intents import INTENTS
from mmintent.core.outputs import write_text_atomic
from mmintent.evaluation.plots import plot_augmentation, plot_confusion, short_intent
from mmintent.reproduction.machine import machine_info

if TYPE_CHECKING:
    from mmintent.reproduction.runs import ReproduceSettings, RunSpec

METRICS = ("accuracy", "precision", "recall", "f1")
SHORT = {"accuracy": "Ac", "precision": "Pr", "recall": "Re", "f1": "F1"}
LABELS = {"majority": "Majority", "mlp": "MLP", "diet": "DIET", "mlp-m": "MLP-M",
          "diet-m": "DIET-M"}
TABLE3_ORDER = ("majority", "mlp", "diet", "mlp-m", "diet-m")  # the paper's row order
FINDING_ORDER = ("diet-m", "mlp-m", "diet", "mlp", "majority")  # the claimed ranking
TEXT_ONLY = ("mlp", "diet")
TEXT_ONLY_CEILING = 0.500  # MODELS.md, "What text alone can reach here"

# The paper's Table 3 (Ac, Pr, Re, F1); its Majority row is the class's own P/R/F1.
PAPER_TABLE3 = {
    "majority": (0.142, 0.142, 1.0, 0.248),
    "mlp": (0.451, 0.379, 0.374, 0.333),
    "diet": (0.591, 0.409, 0.508, 0.429),
    "mlp-m": (0.929, 0.931, 0.929, 0.930),
    "diet-m": (0.985, 0.982, 0.984, 0.983),
}
# The paper's Table 4: DIET-M by share of augmented train annotations, and the multi row.
PAPER_TABLE4 = {
    0.0: (0.630, 0.529, 0.607, 0.545),
    10.0: (0.921, 0.927, 0.923, 0.925),
    50.0: (0.952, 0.947, 0.944, 0.945),
    100.0: (0.985, 0.982, 0.984, 0.983),
}
PAPER_TABLE4_MULTI = (0.981, 0.974, 0.976, 0.973)
PAPER_DIET_M_ACCURACY = 0.985


def _cell(values: pd.Series) -> str:
    """'0.987 ± 0.002' over seeds (sample std), '0.987' for a single seed, '-' for none."""
    values = values.dropna()
    if len(values) == 0:
        return "-"
    if len(values) == 1:
        return f"{values.iloc[0]:.3f}"
    return f"{values.mean():.3f} ± {values.std(ddof=1):.3f}"


def _md_escape(text: str, limit: int = 160) -> str:
    """One line, pipes escaped, shortened in the middle so both ends stay: the end of a
    command tells its last segment, which is what many confusions hinge on."""
    text = " ".join(str(text).split()).replace("|", "\\|")
    if len(text) <= limit:
        return text
    head = (limit - 3) * 2 // 5
    return text[:head] + " … " + text[-(limit - 3 - head):]


def _mean(results: pd.DataFrame, model: str, pct: float, column: str = "accuracy") -> float:
    rows = results[(results["model"] == model) & (results["augment_pct"] == pct)]
    return float(rows[column].mean()) if len(rows) else float("nan")


def _std(results: pd.DataFrame, model: str, pct: float, column: str = "accuracy") -> float:
    rows = results[(results["model"] == model) & (results["augment_pct"] == pct)]
    return float(rows[column].std(ddof=1)) if len(rows) > 1 else 0.0


def _paired_table(rows: list[tuple[str, pd.DataFrame, tuple[float, ...], str]],
                  columns: Sequence[str] = METRICS) -> list[str]:
    head = "| | " + " | ".join(f"{SHORT[c]} ours | {SHORT[c]} paper" for c in columns)
    lines = [head + " | note |", "|---|" + "---|---|" * len(columns) + "---|"]
    for label, runs, paper, note in rows:
        cells = [f"{_cell(runs[c])} | {p:.3f}" for c, p in zip(columns, paper)]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {note} |")
    return lines


def _table3(results: pd.DataFrame) -> list[str]:
    full = results[results["augment_pct"] == 100.0]
    rows = []
    for model in TABLE3_ORDER:
        runs = full[full["model"] == model]
        note = ""
        if model in TEXT_ONLY:
            note = f"text only: ceiling {TEXT_ONLY_CEILING:.3f} on this data"
        if model == "majority":
            note = "ours macro over 16 intents; paper: the class's own P/R/F1 (below)"
        rows.append((LABELS[model], runs, PAPER_TABLE3[model], note))
    lines = _paired_table(rows)
    majority = full[full["model"] == "majority"]
    if len(majority):
        own = (f"{_cell(majority['own_precision'])} / {_cell(majority['own_recall'])}"
               f" / {_cell(majority['own_f1'])}")
        lines += ["", f"Majority, the majority class's own precision / recall / F1 as the paper "
                      f"reports them: ours {own} (class {majority['own_intent'].iloc[0]}, the "
                      f"one it always predicts), paper 0.142 / 1.0 / 0.248."]
    lines += ["", f"MLP and DIET see the text only. On this dataset the same words occur in "
                  f"several scenes with different intents, so no text-only model can beat "
                  f"{TEXT_ONLY_CEILING:.3f} on a complete split (MODELS.md); the paper's 0.451 "
                  f"and 0.591 came from data that depended less on the scene, so compare these "
                  f"rows with the ceiling, not with 0.591."]
    return lines


def _table4(results: pd.DataFrame) -> list[str]:
    ablation = results[results["model"] == "diet-m"]
    rows = []
    for pct in sorted(PAPER_TABLE4):
        runs = ablation[ablation["augment_pct"] == pct]
        rows.append((f"{pct:g} %", runs, PAPER_TABLE4[pct], ""))
    multi_runs = ablation[ablation["augment_pct"] == 100.0]
    multi_frame = pd.DataFrame({c: multi_runs[f"multi_intent_{c}"] for c in METRICS})
    rows.append(("100 %, multi-intent test rows", multi_frame, PAPER_TABLE4_MULTI,
                 "macro over the intents present in those rows"))
    return _paired_table(rows)


def _verdict(better: str, worse: str, results: pd.DataFrame, quick: bool) -> str:
    a, b = _mean(results, better, 100.0), _mean(results, worse, 100.0)
    spread = max(_std(results, better, 100.0), _std(results, worse, 100.0))
    text = f"{LABELS[better]} {a:.4f} vs {LABELS[worse]} {b:.4f} ({a - b:+.4f})"
    if np.isnan(a) or np.isnan(b):
        return f"{LABELS[better]} > {LABELS[worse]}: not measured (runs missing)"
    if a > b and (a - b) > 2 * spread:
        return f"{LABELS[better]} > {LABELS[worse]}: **holds**, {text}."
    if a > b:
        return (f"{LABELS[better]} > {LABELS[worse]}: holds on the means, {text}, but within "
                f"twice the seed-to-seed spread ({spread:.4f}), so not a clear difference.")
    reasons = [_evidence(results, [(better, 100.0), (worse, 100.0)])]
    if better in TEXT_ONLY and worse in TEXT_ONLY:
        reasons.append(f"both text-only models sit at or near the text-only ceiling of "
                       f"{TEXT_ONLY_CEILING:.3f}: the words of a command cannot tell its "
                       f"intents apart in half of the rows, so a stronger text encoder has "
                       f"nothing left to win; the paper's DIET lead came from data that "
                       f"depended less on the scene")
    if quick:
        reasons.append("this is a quick run (fewer epochs, less data)")
    return (f"{LABELS[better]} > {LABELS[worse]}: **does not hold**, {text}. Why: "
            f"{'; '.join(r for r in reasons if r)}.")


def _evidence(results: pd.DataFrame, settings: list[tuple[str, float]]) -> str:
    """What the runs say about a failed comparison: seed spread and early stopping."""
    parts = []
    seeds = results.groupby(["model", "augment_pct"]).size()
    spread = max(_std(results, model, pct) for model, pct in settings)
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
        parts.append(f"{LABELS[model]} at {pct:g} %: best epoch / epochs run {best}")
    return "; ".join(parts)


def _findings(results: pd.DataFrame, quick: bool) -> list[str]:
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
        lines.append(f"  - {_verdict(better, worse, results, quick)}")
    for multimodal, text_only in (("mlp-m", "mlp"), ("diet-m", "diet")):
        a, b = _mean(results, multimodal, 100.0), _mean(results, text_only, 100.0)
        if not (np.isnan(a) or np.isnan(b)):
            holds = "**holds**" if a > b else "**does not hold**"
            lines.append(f"- Scene features help {LABELS[text_only]}: {holds}, "
                         f"{LABELS[multimodal]} {a:.4f} vs {LABELS[text_only]} {b:.4f}.")
    pcts = sorted(PAPER_TABLE4)
    means = [_mean(results, "diet-m", pct) for pct in pcts]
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
            lines.append(f"- Accuracy rises with the augmentation ratio: **does not hold** "
                         f"at {', '.join(drops)} ({', '.join(steps)}). Why: {evidence}. "
                         f"Every ratio keeps the high-level and single-segment commands, and "
                         f"the paper too saw diminishing returns from more augmentation, so "
                         f"neighbouring ratios can fall within run-to-run noise"
                         + ("; and this is a quick run" if quick else "") + ".")
    if len(dietm) and dietm["multi_intent_accuracy"].notna().all():
        multi, overall = dietm["multi_intent_accuracy"].mean(), dietm["accuracy"].mean()
        verdict = "**holds**" if multi >= overall - 0.01 else "**does not hold**"
        why = "" if multi >= overall - 0.01 else (
            " Multi-intent commands are the long concatenations (2-4 segments); the errors "
            "by command type below show which ones" + ("; and this is a quick run" if quick
                                                      else "") + ".")
        lines.append(f"- DIET-M on multi-intent commands practically on par with all commands "
                     f"(paper 0.981 vs 0.985; here: within 0.01): {verdict}, "
                     f"{multi:.4f} vs {overall:.4f}.{why}")
    return lines


def _summed_confusion(folders: list[Path]) -> np.ndarray:
    total = np.zeros((len(INTENTS), len(INTENTS)), dtype=np.int64)
    for folder in folders:
        frame = pd.read_csv(folder / "eval" / "confusion_matrix.csv", index_col=0)
        total += frame.loc[list(INTENTS), list(INTENTS)].to_numpy(dtype=np.int64)
    return total


def _confusion_markdown(matrix: np.ndarray) -> list[str]:
    names = [short_intent(i) for i in INTENTS]
    lines = ["| true \\ predicted | " + " | ".join(names) + " |",
             "|---|" + "---:|" * len(names)]
    for name, row in zip(names, matrix):
        lines.append(f"| {name} | " + " | ".join(str(v) if v else "·" for v in row) + " |")
    return lines


def _per_intent(folders: list[Path]) -> list[str]:
    frames = [pd.read_csv(f / "eval" / "per_intent.csv", index_col=0) for f in folders]
    mean = sum(frames) / len(frames)
    lines = ["| intent | support | precision | recall | F1 |", "|---|---:|---:|---:|---:|"]
    for intent, row in mean.loc[list(INTENTS)].iterrows():
        lines.append(f"| {intent} | {row['support']:.0f} | {row['precision']:.4f} | "
                     f"{row['recall']:.4f} | {row['f1']:.4f} |")
    return lines


def _error_pairs(folders: list[Path], examples: int = 2, max_pairs: int = 20) -> list[str]:
    frames = []
    for folder in folders:
        errors = pd.read_csv(folder / "eval" / "errors.csv")
        errors["run"] = folder.name
        frames.append(errors)
    errors = pd.concat(frames, ignore_index=True)
    if errors.empty:
        return ["No DIET-M test row was misclassified in any seed."]
    seeds = len(folders)
    pairs = errors.groupby(["true", "predicted"]).size().sort_values(ascending=False)
    lines = [f"{len(errors)} misclassified test rows over {seeds} seed(s) "
             f"({len(errors) / seeds:.1f} per seed), by (true, predicted) intent:", "",
             "| true | predicted | rows (all seeds) | per seed | examples (command, condition, "
             "features [d_target, d_receptacle, d_target_receptacle, bearing], text) |",
             "|---|---|---:|---:|---|"]
    for (true, predicted), count in pairs.head(max_pairs).items():
        rows = errors[(errors["true"] == true) & (errors["predicted"] == predicted)]
        rows = rows.drop_duplicates(subset=["text"]).head(examples)
        shown = []
        for _, row in rows.iterrows():
            tag = ", ".join(str(row[c]) for c in ("command", "condition") if c in row and
                            pd.notna(row[c]))
            shown.append(f"[{tag}] {row['features']} “{_md_escape(row['text'], 150)}”")
        lines.append(f"| {true} | {predicted} | {count} | {count / seeds:.1f} | "
                     + "<br>".join(shown) + " |")
    if len(pairs) > max_pairs:
        rest = pairs.iloc[max_pairs:]
        lines += ["", f"{len(rest)} further pairs with {int(rest.sum())} rows in all are left "
                      f"out here; every misclassified row is in runs/<run>/eval/errors.csv."]
    by_command = errors.groupby("command").size().sort_values(ascending=False) \
        if "command" in errors.columns else None
    if by_command is not None:
        lines += ["", "Errors by command type (all seeds): " + ", ".join(
            f"{command} {count}" for command, count in by_command.items()) + "."]
    return lines


def _runs_table(results: pd.DataFrame) -> list[str]:
    lines = ["| run | test Ac | macro F1 | epochs run | best epoch | best valid Ac | "
             "train s | s to best | predict s |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for _, r in results.iterrows():
        lines.append(f"| {r['run_id']} | {r['accuracy']:.4f} | {r['f1']:.4f} | "
                     f"{r['epochs_run']} | {r['best_epoch']} | {r['best_valid_accuracy']:.4f} | "
                     f"{r['train_seconds']:.1f} | {r['seconds_to_best']:.1f} | "
                     f"{r['predict_seconds']:.1f} |")
    per_model = results.groupby(["model", "augment_pct"])["train_seconds"].mean()
    lines += ["", "Mean train time per setting: " + "; ".join(
        f"{LABELS[m]} {p:g} % {s:.0f} s" for (m, p), s in per_model.items()) + "."]
    return lines


def _data_table(folders: dict[float, Path]) -> list[str]:
    lines = ["| augmented | train rows | train multi-intent rows | valid rows | test rows | "
             "test multi-intent rows |", "|---|---:|---:|---:|---:|---:|"]
    for pct in sorted(folders):
        counts = {}
        for split in ("train", "valid", "test"):
            frame = pd.read_parquet(folders[pct] / f"{split}.parquet",
                                    columns=["multi_intent"])
            counts[split] = (len(frame), int(frame["multi_intent"].sum()))
        lines.append(f"| {pct:g} % | {counts['train'][0]} | {counts['train'][1]} | "
                     f"{counts['valid'][0]} | {counts['test'][0]} | {counts['test'][1]} |")
    return lines


def write_report(
    out_dir: Path, results: pd.DataFrame, specs: Sequence[RunSpec], folders: dict[float, Path],
    settings: ReproduceSettings, command: str, sweep_seconds: float, jobs: int = 1,
) -> Path:
    """Write report.md, diet-m_confusion.png and augmentation.png into ``out_dir``; ``jobs``
    is how many runs this invocation trained at a time (0: none, the report only)."""
    quick = settings.quick
    runs_dir = out_dir / "runs"
    missing = [s.run_id for s in specs if s.run_id not in set(results["run_id"])]
    dietm_folders = [runs_dir / r for r in results[(results["model"] == "diet-m") &
                                                    (results["augment_pct"] == 100.0)]["run_id"]]
    title = "Reproduction of Tables 3 and 4" + (" (QUICK RUN)" if quick else "")
    lines = [f"# {title}: multi-modal intent classification for assistive robots", ""]
    if quick:
        lines += [f"> **Quick run, not the paper's setting**: {settings.seeds} seed(s), "
                  f"{settings.train_fraction:.0%} of the train annotations, "
                  f"{settings.eval_fraction:.0%} of the valid and test annotations, at most "
                  f"{settings.epochs} epochs per model. Numbers show the pipeline works; they "
                  f"are not the reproduction. Run without `--quick` for that.", ""]
    lines += [f"- Command: `{command}`",
              f"- Written {_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}; this "
              f"invocation took {sweep_seconds / 60:.1f} min; the runs' own training and "
              f"test-set prediction add up to "
              f"{(results['train_seconds'].sum() + results['predict_seconds'].sum()) / 60:.1f} "
              f"min (runs reused from an earlier invocation count there, not in the first "
              f"figure).",
              f"- Seeds {', '.join(str(s) for s in range(settings.seeds))} (training); data seed "
              f"{settings.data_seed} for every dataset (scene split, conditions, which "
              f"annotations are augmented). Epochs: "
              f"{settings.epochs if settings.epochs else 'each model default'}"
              f"{'; overrides ' + json.dumps(settings.overrides) if settings.overrides else ''}.",
              "- Mean ± sample standard deviation over seeds; test split environment-disjoint "
              "(no scene of it is in train or valid). Precision, recall and F1 are macro "
              "averages over the 16 intents.",
              "- Every run: results.csv / results.json, and runs/<run>/ with settings.json, "
              "model/, train.json and eval/ (metrics.json, per-intent table, confusion matrix, "
              "errors.csv). Rerunning the command reuses finished runs, so an interrupted "
              "sweep continues where it stopped."]
    if missing:
        lines.append(f"- **Unfinished runs, left out of the tables**: {', '.join(missing)}.")
    lines += ["", "## Data", "", *_data_table(folders), "",
              "Valid and test are the same rows at every ratio (checked); the ratio changes "
              "only which train annotations contribute multi-intent commands.", "",
              "## Table 3: models, trained on 100 % augmented data", "", *_table3(results), "",
              "## Table 4: DIET-M by share of augmented train annotations", "",
              *_table4(results), ""]
    augmentation = [_mean(results, "diet-m", p) for p in sorted(PAPER_TABLE4)]
    if not any(np.isnan(augmentation)):
        plot_augmentation(sorted(PAPER_TABLE4), augmentation,
                          [_std(results, "diet-m", p) for p in sorted(PAPER_TABLE4)],
                          [PAPER_TABLE4[p][0] for p in sorted(PAPER_TABLE4)],
                          out_dir / "augmentation.png",
                          "DIET-M test accuracy by augmentation" + (" (quick run)" if quick
                                                                    else ""))
        lines += ["![DIET-M accuracy against the augmentation ratio](augmentation.png)", ""]
    lines += ["## The paper's findings", "", *_findings(results, quick), ""]
    if dietm_folders:
        matrix = _summed_confusion(dietm_folders)
        plot_confusion(matrix, out_dir / "diet-m_confusion.png",
                       f"DIET-M, 100 % augmented, test split, summed over {len(dietm_folders)} "
                       f"seed(s)" + (" (quick run)" if quick else ""))
        lines += ["## DIET-M confusion matrix", "",
                  f"Test split, summed over {len(dietm_folders)} seed(s); rows true, columns "
                  f"predicted; Go = GoToLocation, Rot = RotateAgent, Pick = PickUpObject, "
                  f"Put = PutObject.", "", "![DIET-M confusion matrix](diet-m_confusion.png)",
                  "", *_confusion_markdown(matrix), "",
                  "Per intent (mean over seeds):", "", *_per_intent(dietm_folders), "",
                  "## Remaining DIET-M errors", "", *_error_pairs(dietm_folders), ""]
    lines += ["## Runs", "", *_runs_table(results), "", "## Machine", ""]
    lines += [f"- {'mmintent writing this report' if key == 'mmintent' else key}: {value}"
              for key, value in machine_info().items()]
    if len(results):
        trained_by = results["code"].value_counts(sort=False)
        lines.append("- code that trained the runs: " + "; ".join(
            f"{version}: {count} run(s)" for version, count in trained_by.items()))
    threads = sorted({_training_threads(runs_dir / r) for r in results["run_id"]} - {None})
    if threads:
        lines.append(f"- torch threads while training (the models' setting; 0 = torch's "
                     f"default): {', '.join(threads)}")
    if jobs == 0:
        lines.append("- nothing trained in this invocation (report only): each run's train "
                     "time is from the invocation that made it")
    else:
        lines.append(f"- runs at a time in this invocation: {jobs}"
                     + (f" (each run's train time was measured with up to {jobs - 1} other "
                        f"run(s) sharing the machine)" if jobs > 1 else ""))
    path = out_dir / "report.md"
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path


def _record(path: Path):
    """A run's JSON record, or None if it is missing or damaged."""
    from mmintent.reproduction.reproduce import read_record

    return read_record(path)


def _training_threads(folder: Path) -> str | None:
    """The torch threads a run trained with: its model's config.json, or, for a record kept
    without the model, its settings.json (the code's default and the run's overrides)."""
    config_file, settings_file = folder / "model" / "config.json", folder / "settings.json"
    config = _record(config_file)
    if isinstance(config, dict):
        training = config.get("training", {})
        return str(training.get("threads", "?") if isinstance(training, dict) else "?")
    settings = _record(settings_file)
    if isinstance(settings, dict):
        threads = settings.get("code_defaults", {}).get("training", {}).get("threads")
        threads = settings.get("spec", {}).get("overrides", {}).get("training", {}) \
            .get("threads", threads)
        return None if threads is None else str(threads)
    return None
