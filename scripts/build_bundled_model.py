"""Rebuild the model shipped inside the package (``src/mmintent/bundled/diet-m/``).

    python scripts/build_bundled_model.py --alfred ../shared/alfred/json_2.1.0
        [--work runs/bundled] [--out src/mmintent/bundled/diet-m] [--trained MODEL_DIR]

The steps are the README's quickstart with the code's defaults: ``prepare`` (seed 0, 100 %
augmentation) into WORK/data, ``train`` DIET-M (its default settings, seed 0) into
WORK/model, ``calibrate`` it there (temperature, out-of-scope detector with its n-gram table
rounded to float16 before the ask / refuse thresholds are fitted, with the default budgets), ``evaluate`` it on the test split into WORK/eval, then
the model folder in the compact format with ``bundle.json`` (training data, seed, scores,
code version) into OUT.
Nothing in OUT depends on the time or the paths, so the same code on the same machine writes
the same bytes. Run it whenever the default settings change (``tests/test_bundled.py`` fails
until then) and commit OUT.

``--trained MODEL_DIR`` skips the training (12-40 minutes on 2 cores) and takes a folder
trained by ``mmintent train --model diet-m --data WORK/data --out MODEL_DIR`` (seed 0, no
--config), after checking that its settings are the code's defaults and its vocabulary and
scene statistics those of WORK/data's train split: training is deterministic, so that folder
holds the weights this script would train; it is copied to WORK/model and calibrated there,
never changed in place. ``--epochs N`` trains fewer epochs, for trying the
script; the result is not the default model and is refused for the package's folder.

Beside OUT, in ``speech-lm/`` (``src/mmintent/bundled/speech-lm`` for the package), it writes
the domain language model of WORK/data's train split, as ``mmintent build-lm`` does: the
language model ``listen`` and ``/parse/audio`` use by default. ``--speech-lm-only`` prepares
the data and writes only that (seconds, no training).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPOSITORY / "src"))  # this repository's code, whatever is installed

from mmintent import __version__  # noqa: E402
from mmintent.bundled import BUNDLE_FILE, BUNDLED_DIR, MODEL, SEED, SPEECH_LM_DIR  # noqa: E402
from mmintent.bundled.info import stale_settings  # noqa: E402
from mmintent.core.errors import MmintentError  # noqa: E402

TEST_METRICS = ("accuracy", "precision", "recall", "f1", "multi_intent_accuracy", "n_rows",
                "n_errors")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alfred", type=Path, required=True, help="ALFRED json_2.1.0 folder")
    parser.add_argument("--work", type=Path, default=REPOSITORY / "runs" / "bundled",
                        help="folder for the dataset, the trained model and its evaluation")
    parser.add_argument("--out", type=Path, default=BUNDLED_DIR,
                        help="the bundled model folder to write (default: the package's)")
    parser.add_argument("--trained", type=Path, default=None, metavar="MODEL_DIR",
                        help="a DIET-M already trained on WORK/data with the defaults, seed 0")
    parser.add_argument("--epochs", type=int, default=None,
                        help="fewer epochs, to try the script (not for the package's folder)")
    parser.add_argument("--speech-lm-only", action="store_true",
                        help="prepare the data and write only the speech language model")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    try:
        build(args)
    except MmintentError as error:
        print(f"build_bundled_model: error: {error}", file=sys.stderr)
        return 2
    return 0


def build(args: argparse.Namespace) -> None:
    from mmintent.data.dataset import prepare
    from mmintent.evaluation.calibrate import calibrate
    from mmintent.evaluation.evaluate import evaluate
    from mmintent.models.classifier import IntentClassifier
    from mmintent.training.training import train

    if args.trained is not None and args.epochs is not None:
        raise MmintentError("give --trained or --epochs, not both")
    code = source_version()  # before anything is written next to the bundled folder
    data_dir, started = args.work / "data", time.perf_counter()
    card = prepare(args.alfred, data_dir, seed=SEED, augment_pct=100.0, out_of_scope=True,
                   progress=not args.quiet)
    _stage("prepare", started, f"{card.written_instances} instances in {data_dir}")
    build_speech_lm(data_dir, args.out.with_name(SPEECH_LM_DIR.name))
    if args.speech_lm_only:
        return

    started, model_dir = time.perf_counter(), args.work / "model"
    trained_code = None  # the code a reused folder was trained with, where its bundle.json says
    if args.trained is not None:
        check_trained(args.trained, data_dir)
        trained_code = _trained_code(args.trained)
        shutil.rmtree(model_dir, ignore_errors=True)
        shutil.copytree(args.trained, model_dir)
        _stage("train", started, f"reused {args.trained} (checked: default settings, seed "
                                 f"{SEED}, trained on {data_dir})")
    else:
        result = train(MODEL, data_dir, model_dir, seed=SEED, epochs=args.epochs,
                       progress=not args.quiet)
        _stage("train", started, f"best valid accuracy {result.best_valid_accuracy:.4f} at "
                                 f"epoch {result.best_epoch} of {result.epochs_run}")

    started = time.perf_counter()
    calibrated = calibrate(model_dir, data_dir, progress=not args.quiet)
    _stage("calibrate", started, f"temperature {calibrated.temperature:.3f}")

    started = time.perf_counter()
    report = evaluate(model_dir, data_dir / "test.parquet", out_dir=args.work / "eval")
    _stage("evaluate", started, f"test accuracy {report.metrics['accuracy']:.4f}")

    classifier = IntentClassifier.load(model_dir)
    stale = stale_settings(classifier.config)
    if stale and args.out.resolve() == BUNDLED_DIR.resolve():
        raise MmintentError("the model does not have the code's default settings ("
                            f"{'; '.join(stale)}): not written into the package")
    staging = args.out.with_name(args.out.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    classifier.save(staging)
    info = bundle_record(classifier.config, json.loads((data_dir / "datacard.json").read_text()),
                         report.metrics, args.alfred, code, trained_code)
    (staging / BUNDLE_FILE).write_text(json.dumps(info, indent=1) + "\n", encoding="utf-8")
    if args.out.exists():
        shutil.rmtree(args.out)
    staging.rename(args.out)
    sizes = {p.name: p.stat().st_size for p in sorted(args.out.iterdir())}
    print(f"wrote {args.out}: {sum(sizes.values()) / 1e6:.2f} MB "
          f"({', '.join(f'{name} {size / 1e6:.2f} MB' for name, size in sizes.items())})")


def build_speech_lm(data_dir: Path, out: Path) -> None:
    """The domain language model of ``data_dir``'s train split into ``out`` (replaced whole,
    through a staging folder), as ``mmintent build-lm --data data_dir --out out`` builds it."""
    from mmintent.speech.lm import build_language_model

    started = time.perf_counter()
    staging = out.with_name(out.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    report = build_language_model(data_dir, staging)
    if out.exists():
        shutil.rmtree(out)
    staging.rename(out)
    size = sum(p.stat().st_size for p in out.iterdir())
    _stage("speech-lm", started, f"{report.meta['vocabulary_size']} words, n-grams "
                                 f"{report.meta['ngrams']}, {size / 1e6:.2f} MB in {out}")


def check_trained(model_dir: Path, data_dir: Path) -> None:
    """Refuse a folder that is not what ``train`` gives with the defaults on ``data_dir``."""
    from mmintent.evaluation.evaluate import load_evaluation_data
    from mmintent.models.classifier import IntentClassifier
    from mmintent.models.features import SceneScaler, TextFeaturizer

    classifier = IntentClassifier.load(model_dir)
    if classifier.name != MODEL:
        raise MmintentError(f"{model_dir}: a {classifier.name} model, expected {MODEL}")
    stale = stale_settings(classifier.config)
    if stale:
        raise MmintentError(f"{model_dir}: not trained with the default settings and seed "
                            f"{SEED} ({'; '.join(stale)})")
    train = load_evaluation_data(data_dir / "train.parquet")  # as training reads it
    featurizer = TextFeaturizer(classifier.featurizer.config).fit(train.texts)
    scaler = SceneScaler().fit(train.features)
    if featurizer.state() != classifier.featurizer.state() or \
            scaler.state() != classifier.scaler.state():
        raise MmintentError(f"{model_dir}: its vocabulary or scene statistics differ from "
                            f"those of {data_dir / 'train.parquet'}: trained on other data")


def _trained_code(model_dir: Path) -> str | None:
    """The code a reused folder's weights were trained with: its bundle.json's (a bundled
    folder recalibrated), None for a folder without one."""
    from mmintent.bundled.info import bundle_info

    if not (model_dir / BUNDLE_FILE).is_file():
        return None
    try:
        record = bundle_info(model_dir)
    except MmintentError as error:
        raise MmintentError(f"not a readable bundle record ({error})") from None
    training = record.get("training")
    code = training.get("code") if isinstance(training, dict) else None
    return code if isinstance(code, str) else record.get("code")


def bundle_record(config: dict, card: dict, metrics: dict, alfred_dir: Path, code: str,
                  trained_code: str | None = None) -> dict:
    """bundle.json: what the bundled model is, what it was trained on, how well it does;
    ``code`` the code that wrote it (and calibrated the folder), ``trained_code`` that which
    trained its weights where another did (``--trained``)."""
    training = config["training"]
    trained = {"code": trained_code} if trained_code else {}
    return {
        "model": config["model"],
        "description": "DIET-M with the code's default settings, trained on the situated "
                       "intent dataset built from the ALFRED annotations",
        "seed": training["seed"],
        "data": {
            "source": f"ALFRED {Path(alfred_dir).name}: pick_and_place_simple annotations of "
                      "the splits with a plan",
            "prepare": {"seed": card["seed"], "augment_pct": card["augment_pct"]},
            "annotations": card["annotations_used"],
            "trajectories": card["trajectories_used"],
            "splits": {s["name"]: {"instances": s["instances"], "annotations": s["annotations"]}
                       for s in card["splits"]},
            "sha256": card["files"],
        },
        "training": {"best_epoch": training["best_epoch"],
                     "best_valid_accuracy": training["best_valid_accuracy"], **trained},
        "test": {key: metrics[key] for key in TEST_METRICS},
        "code": code,
        "environment": build_environment(),
        "rebuild": "python scripts/build_bundled_model.py --alfred ALFRED/json_2.1.0",
    }


# the packages whose numerics decide the trained weights and the prepared files' bytes
ENVIRONMENT_PACKAGES = ("torch", "numpy", "scipy", "spacy", "thinc", "pandas", "pyarrow",
                        "onnxruntime", "safetensors")


def build_environment() -> dict:
    """The Python and the versions of ``ENVIRONMENT_PACKAGES`` this build ran with: the same
    code and seed give the same bytes only with the same ones (training is deterministic, but
    a library's other release may round otherwise)."""
    from importlib import metadata

    versions = {}
    for name in ENVIRONMENT_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {"python": platform.python_version(), "packages": versions}


def source_version() -> str:
    """mmintent's version and commit, e.g. "0.1.0 (git 1a2b3c4)", with a note when the
    source (the bundled folder aside) has uncommitted changes."""
    def git(*command: str) -> str | None:
        try:
            done = subprocess.run(["git", *command], capture_output=True, text=True,
                                  timeout=10, cwd=REPOSITORY)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "--short", "HEAD")
    if commit is None:
        return f"{__version__} (git commit unknown)"
    changed = git("status", "--porcelain", "--", "src",
                  f":(exclude){BUNDLED_DIR.relative_to(REPOSITORY)}")
    return f"{__version__} (git {commit}{', with uncommitted changes' if changed else ''})"


def _stage(name: str, started: float, what: str) -> None:
    print(f"{name:<9s} {time.perf_counter() - started:7.1f} s  {what}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
