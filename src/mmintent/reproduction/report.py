"""report.md of a reproduction sweep: Tables 3 and 4 beside the paper's numbers, the paper's
findings checked one by one, the DIET-M confusion matrix and remaining errors, run times and
the machine."""

from __future__ import annotations

import datetime as _dt
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from mmintent.core.intents import INTENTS
from mmintent.core.outputs import write_text_atomic
from mmintent.evaluation.plots import plot_augmentation, plot_confusion, short_intent
from mmintent.evaluation.metrics import text_only_ceiling
from mmintent.reproduction.findings import (
    findings,
    is_text_only,
    model_label,
    run_mean,
    run_std,
)
from mmintent.reproduction.machine import machine_info
from mmintent.reproduction.paper import (
    PAPER_TABLE3,
    PAPER_TABLE4,
    PAPER_TABLE4_MULTI,
    TABLE3_ORDER,
)
from mmintent.reproduction.runs import ReproduceSettings, RunSpec

METRICS = ("accuracy", "precision", "recall", "f1")
SHORT = {"accuracy": "Ac", "precision": "Pr", "recall": "Re", "f1": "F1"}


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


def _paired_table(rows: list[tuple[str, pd.DataFrame, tuple[float, ...] | None, str]],
                  columns: Sequence[str] = METRICS) -> list[str]:
    head = "| | " + " | ".join(f"{SHORT[c]} ours | {SHORT[c]} paper" for c in columns)
    lines = [head + " | note |", "|---|" + "---|---|" * len(columns) + "---|"]
    for label, runs, paper, note in rows:
        paper = paper if paper is not None else (None,) * len(columns)
        cells = [f"{_cell(runs[c])} | {'-' if p is None else f'{p:.3f}'}"
                 for c, p in zip(columns, paper)]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {note} |")
    return lines


def _table3(results: pd.DataFrame, ceiling: float | None) -> list[str]:
    full = results[results["augment_pct"] == 100.0]
    rows = []
    others = [m for m in dict.fromkeys(full["model"]) if m not in TABLE3_ORDER]
    for model in (*TABLE3_ORDER, *others):
        runs = full[full["model"] == model]
        note = ""
        if is_text_only(model) and ceiling is not None:
            note = f"text only: ceiling {ceiling:.3f} on this test split"
        if model == "majority":
            note = "ours macro over 16 intents; paper: the class's own P/R/F1 (below)"
        if model not in PAPER_TABLE3:
            note = (note + "; " if note else "") + "not a model of the paper"
        rows.append((model_label(model), runs, PAPER_TABLE3.get(model), note))
    lines = _paired_table(rows)
    majority = full[full["model"] == "majority"]
    if len(majority):
        own = (f"{_cell(majority['own_precision'])} / {_cell(majority['own_recall'])}"
               f" / {_cell(majority['own_f1'])}")
        lines += ["", f"Majority, the majority class's own precision / recall / F1 as the paper "
                      f"reports them: ours {own} (class {majority['own_intent'].iloc[0]}, the "
                      f"one it always predicts), paper 0.142 / 1.0 / 0.248."]
    lines += ["", *_text_only_paragraph(full, ceiling)]
    return lines


def _text_only_paragraph(full: pd.DataFrame, ceiling: float | None) -> list[str]:
    """What the text-only rows measured against the ceiling computed from the test split."""
    text_only = [m for m in dict.fromkeys((*TABLE3_ORDER, *full["model"])) if is_text_only(m)
                 and (full["model"] == m).any()]
    if ceiling is None or not text_only:
        return []
    reached = ", ".join(f"{model_label(m)} {run_mean(full, m, 100.0):.4f} "
                        f"({run_mean(full, m, 100.0) / ceiling:.0%} of it)" for m in text_only)
    return [f"Text-only ceiling: the best any function of the text alone can score on this "
            f"test split (each distinct text answered with its most frequent intent) is "
            f"{ceiling:.4f}, because the same words occur in scenes with different intents "
            f"(docs/dataset.md, \"What text alone can reach\"). The text-only models reach: "
            f"{reached}. The paper's 0.451 (MLP) and 0.591 (DIET) were measured on the paper's "
            f"data, whose ceiling it does not report."]


def ceiling_of_test_split(folders: dict[float, Path]) -> float | None:
    """The text-only ceiling of the sweep's test split (the same rows at every ratio), or
    None when the data is not at hand."""
    path = folders.get(100.0, next(iter(folders.values()), None)) if folders else None
    if path is None or not (path / "test.parquet").is_file():
        return None
    frame = pd.read_parquet(path / "test.parquet", columns=["text", "intent"])
    return text_only_ceiling(list(frame["text"]), list(frame["intent"]))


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
        f"{model_label(m)} {p:g} % {s:.0f} s" for (m, p), s in per_model.items()) + "."]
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
    joint: Sequence[RunSpec] = (),
) -> Path:
    """Write report.md, diet-m_confusion.png and augmentation.png into ``out_dir``; ``jobs``
    is how many runs this invocation trained at a time (0: none, the report only); ``joint``
    the runs of DIET-M with its defaults, compared beside the tables."""
    quick = settings.quick
    ceiling = ceiling_of_test_split(folders)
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
              "## Table 3: models, trained on 100 % augmented data", "",
              *_table3(results, ceiling), "",
              "## Table 4: DIET-M by share of augmented train annotations", "",
              *_table4(results), ""]
    augmentation = [run_mean(results, "diet-m", p) for p in sorted(PAPER_TABLE4)]
    if not any(np.isnan(augmentation)):
        plot_augmentation(sorted(PAPER_TABLE4), augmentation,
                          [run_std(results, "diet-m", p) for p in sorted(PAPER_TABLE4)],
                          [PAPER_TABLE4[p][0] for p in sorted(PAPER_TABLE4)],
                          out_dir / "augmentation.png",
                          "DIET-M test accuracy by augmentation" + (" (quick run)" if quick
                                                                    else ""))
        lines += ["![DIET-M accuracy against the augmentation ratio](augmentation.png)", ""]
    lines += ["## The paper's findings", "", *findings(results, quick, ceiling), ""]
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
    from mmintent.reproduction.joint_report import joint_section

    lines += joint_section(runs_dir, joint)
    robustness_file = out_dir / "robustness" / "robustness.json"
    if robustness_file.is_file():  # written by mmintent robustness --out OUT/robustness
        from mmintent.evaluation.robustness_report import robustness_markdown

        lines += ["## Robustness: speech-recogniser text, everyday phrasing, perception noise",
                  "", *robustness_markdown(json.loads(robustness_file.read_text()),
                                           "robustness/robustness.png")]
    lines += _when_not_to_act(out_dir / "when-not-to-act")
    lines += ["## Runs", "", *_runs_table(results), "", "## Machine", ""]
    lines += [f"- {'mmintent writing this report' if key == 'mmintent' else key}: {value}"
              for key, value in machine_info().items()]
    if len(results):
        trained_by = results["code"].value_counts(sort=False)
        lines.append("- code that trained the runs: " + "; ".join(
            f"{version}: {count} run(s)" for version, count in trained_by.items())
            + (" (runs trained before each run recorded the code version of its training; "
               "their records cannot be regenerated without training them again)"
               if "not recorded" in trained_by else ""))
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


def _when_not_to_act(folder: Path) -> list[str]:
    """The section of ``mmintent evaluate --out OUT/when-not-to-act`` (a calibrated model on the
    test split), when it is there: the reproduction's own runs are the paper's, uncalibrated."""
    try:
        metrics = json.loads((folder / "metrics.json").read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(metrics, dict) or not isinstance(metrics.get("scope"), dict):
        return []
    from mmintent.evaluation.scope import scope_markdown

    image = "when-not-to-act/reliability.png" if (folder / "reliability.png").is_file() else None
    title = ["## When not to act: calibration, out-of-scope commands, stop", ""]
    try:
        table = scope_markdown(metrics["scope"], image)
    except (KeyError, TypeError, ValueError) as error:
        return title + [f"`{folder.name}/metrics.json` is not what `mmintent evaluate` writes for "
                        f"a calibrated model ({type(error).__name__}: {error}); left out.", ""]
    return title + [f"`mmintent evaluate` of {metrics.get('model', 'a calibrated model')} on "
                    f"{Path(str(metrics.get('data_file', 'the test split'))).name}:", "", *table]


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
