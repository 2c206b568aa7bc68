"""The ``mmintent`` command: argument parsing and printing only; the work is in the modules.

Each subcommand has a ``_run_<name>`` handler that imports what it needs when it runs, so
``mmintent --help`` stays fast and optional libraries load only where used.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from mmintent.core.errors import DataError, MmintentError
from mmintent.core.inputs import MAX_TEXT_CHARS
from mmintent.models.registry import PRESET_NAMES, model_names
from mmintent.core.scene_features import (
    FEATURE_NAMES,
    SCENE_DIM,
    SceneFeatureValues,
    check_feature_values,
)

if TYPE_CHECKING:
    from mmintent.serving.predict import Interpretation

RANKING_SHOWN = 5  # ranking entries printed by ``mmintent predict`` (--json carries all)


def _run_prepare(args: argparse.Namespace) -> int:
    from mmintent.data.dataset import build_dataset, prepare
    from mmintent.data.sources.synthetic import SyntheticSource

    if args.alfred is not None:
        card = prepare(args.alfred, args.out, seed=args.seed, augment_pct=args.augment,
                       single_split=args.single_split, progress=not args.quiet,
                       out_of_scope=args.out_of_scope)
    elif args.synthetic < 3:
        raise DataError(f"--synthetic: at least 3 annotations (one scene per split), "
                        f"got {args.synthetic}")
    else:
        card = build_dataset(SyntheticSource(args.synthetic, args.seed), args.out,
                             seed=args.seed, augment_pct=args.augment,
                             single_split=args.single_split, progress=not args.quiet,
                             force=args.force)
    print(card.summary())
    return 0


def _run_train(args: argparse.Namespace) -> int:
    from mmintent.training.training import train

    result = train(
        model=args.model,
        data_dir=args.data,
        out_dir=args.out,
        seed=args.seed,
        epochs=args.epochs,
        config_file=args.config,
        progress=not args.quiet,
        force=args.force,
        preset=args.preset,
    )
    print(result.summary())
    return 0


def _run_evaluate(args: argparse.Namespace) -> int:
    from mmintent.evaluation.evaluate import evaluate

    report = evaluate(model_dir=args.model, data_file=args.data, out_dir=args.out,
                      out_of_scope_file=args.out_of_scope, force=args.force)
    print(report.summary())
    if args.rooms is not None:
        from mmintent.evaluation.grounding import evaluate_in_rooms, grounding_summary
        from mmintent.models.classifier import IntentClassifier

        figures = evaluate_in_rooms(IntentClassifier.load(args.model), args.data, args.rooms,
                                    args.out)
        print(grounding_summary(figures))
    return 0


def _run_calibrate(args: argparse.Namespace) -> int:
    from mmintent.evaluation.calibrate import CalibrationTargets, calibrate

    result = calibrate(
        model_dir=args.model, data_dir=args.data,
        targets=CalibrationTargets(refuse_budget=args.refuse_budget / 100.0,
                                   ask_budget=args.ask_budget / 100.0),
        detector=args.detector, progress=not args.quiet)
    print(result.summary())
    return 0


def _run_reproduce(args: argparse.Namespace) -> int:
    from mmintent.reproduction.reproduce import reproduce

    report_path = reproduce(
        alfred_dir=args.alfred,
        out_dir=args.out,
        seeds=args.seeds,
        quick=args.quick,
        progress=not args.quiet,
        jobs=args.jobs,
        report_only=args.report_only,
        force=args.force,
    )
    print(f"report written to {report_path}")
    return 0


def parse_features_option(text: str) -> SceneFeatureValues:
    """``--features a,b,c,d``: the scene features as comma-separated finite numbers, in the
    order of the feature table; MmintentError naming the feature otherwise."""
    parts = [part.strip() for part in text.split(",")]
    if len(parts) != SCENE_DIM:
        raise DataError(f"--features: expected {SCENE_DIM} comma-separated numbers "
                        f"({','.join(FEATURE_NAMES)}), got {len(parts)} in {text!r}")
    values = []
    for name, part in zip(FEATURE_NAMES, parts):
        try:
            values.append(float(part))
        except ValueError:
            raise DataError(f"--features: {name} must be a number, got {part!r}") from None
    return check_feature_values(values, source="--features")


def _run_robustness(args: argparse.Namespace) -> int:
    from mmintent.evaluation.robustness import robustness

    report = robustness(model_dirs=args.model, data_file=args.data, out_dir=args.out,
                        seed=args.seed, everyday=not args.no_everyday, progress=not args.quiet)
    print(report.summary())
    return 0


def _run_everyday(args: argparse.Namespace) -> int:
    from mmintent.data.everyday import write_everyday

    path = write_everyday(args.out, seed=args.seed, commands_file=args.commands)
    print(f"everyday set written to {path}")
    return 0


def render_interpretation(answer: Interpretation, ranking_shown: int = RANKING_SHOWN) -> str:
    """``mmintent predict``'s readable report of one answer."""
    named = "  ".join(f"{name}={value:.3f}" for name, value in zip(FEATURE_NAMES,
                                                                    answer.features))
    prediction = answer.prediction
    lines = [
        f"text:       {answer.text}",
        f"features:   {named}",
        f"decision:   {answer.decision}" + (f" ({answer.reason})" if answer.reason else ""),
        f"intent:     {prediction.intent} (confidence {prediction.confidence:.3f})",
    ]
    if prediction.out_of_scope_score is not None:
        lines.append(f"out of scope score: {prediction.out_of_scope_score:.3f}")
    lines.append("ranking:")
    for rank, (name, confidence) in enumerate(prediction.ranking[:ranking_shown], 1):
        lines.append(f"  {rank:2d}. {name:<48s} {confidence:.3f}")
    if answer.entities:
        lines.append("entities:   " + ", ".join(
            f"{e.entity}={e.value!r} ({e.object_type})" for e in answer.entities))
    if answer.grounding is not None:
        grounding = answer.grounding
        for role in ("target", "receptacle", "origin"):
            chosen = getattr(grounding, role)
            rule = grounding.rules.get(role, "")
            shown = chosen.id if chosen is not None else "none"
            lines.append(f"{role + ':':<11s} {shown}" + (f" ({rule})" if rule else ""))
    lines.append("plan:" if answer.plan.actions else "plan:       none")
    for number, step in enumerate(answer.plan.actions, 1):
        lines.append(f"  {number}. {step.text()}")
    for note in (*answer.notes, *answer.plan.notes):
        lines.append(f"note: {note}")
    return "\n".join(lines)


def _run_predict(args: argparse.Namespace) -> int:
    from mmintent.scope.decisions import check_threshold
    from mmintent.models.classifier import IntentClassifier
    from mmintent.serving.predict import check_text, interpret
    from mmintent.serving.scene import load_scene

    text = check_text(args.text, MAX_TEXT_CHARS, field="the command")
    check_threshold(args.ask_threshold, "--ask-threshold: ask")
    check_threshold(args.refuse_threshold, "--refuse-threshold: refuse")
    scene = load_scene(args.scene) if args.scene is not None else None
    features = parse_features_option(args.features) if args.features is not None else None
    classifier = IntentClassifier.load(args.model)
    answer = interpret(classifier, text, scene=scene, features=features,
                       ask_threshold=args.ask_threshold, refuse_threshold=args.refuse_threshold)
    if args.json:
        print(json.dumps(answer.to_dict(), indent=2))
    else:
        print(render_interpretation(answer))
        where = "bundled; 'mmintent info' describes it" if args.model is None else args.model
        print(f"model:      {classifier.name} ({where})")
    return 0


def _run_info(args: argparse.Namespace) -> int:
    from mmintent.bundled.info import model_info, render_info

    info = model_info(args.model)
    print(json.dumps(info, indent=2) if args.json else render_info(info))
    return 0


def _run_serve(args: argparse.Namespace) -> int:
    from mmintent.serving.server import serve

    serve(model_dir=args.model, host=args.host, port=args.port,
          max_text_chars=args.max_text_chars, max_batch=args.max_batch,
          max_objects=args.max_objects, language_model=args.lm,
          max_audio_seconds=args.max_audio_seconds)
    return 0


def _run_build_lm(args: argparse.Namespace) -> int:
    from mmintent.speech.lm import LanguageModelSettings, build_language_model

    report = build_language_model(args.data, args.out, LanguageModelSettings(order=args.order))
    print(report.summary())
    return 0


def _run_listen(args: argparse.Namespace) -> int:
    from mmintent.serving.scene import load_scene
    from mmintent.serving.listen import listen
    from mmintent.speech.listen import spoken_answer

    scene = load_scene(args.scene) if args.scene is not None else None
    features = parse_features_option(args.features) if args.features is not None else None
    heard = listen(model_dir=args.model, wav=args.wav, mic=args.mic, seconds=args.seconds,
                   scene=scene, features=features, language_model=args.lm)
    transcript = heard.transcript
    if args.json:
        print(json.dumps(spoken_answer(transcript, heard.answer.to_dict(), heard.recognizer),
                         indent=2))
        return 0
    print(f"transcript: {transcript.text}")
    print(render_interpretation(heard.answer))
    print(f"speech:     {transcript.audio_seconds:.1f} s of audio decoded in "
          f"{transcript.decode_seconds:.2f} s (real-time factor "
          f"{transcript.real_time_factor:.2f}), {heard.recognizer.name} language model")
    where = "bundled; 'mmintent info' describes it" if args.model is None else args.model
    print(f"model:      {heard.classifier.name} ({where})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mmintent",
        description="Multi-modal intent classification for assistive robots.",
    )
    parser.add_argument("--version", action=_Version, nargs=0,
                        help="show the version and the bundled model, and exit")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, handler: Callable[[argparse.Namespace], int], help_text: str):
        sub = commands.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(handler=handler)
        return sub

    prepare = add("prepare", _run_prepare, "Build the situated intent dataset from ALFRED.")
    source = prepare.add_mutually_exclusive_group(required=True)
    source.add_argument("--alfred", type=Path,
                        help="ALFRED json_2.1.0 folder (or, with --single-split, any folder "
                             "of trajectories, e.g. one split folder of it)")
    source.add_argument("--synthetic", type=int, metavar="ANNOTATIONS",
                        help="build from the synthetic source instead: this many made-up "
                             "annotations, one room each")
    prepare.add_argument("--out", type=Path, required=True, help="output folder")
    prepare.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    prepare.add_argument("--augment", type=float, default=100.0, metavar="PERCENT",
                         help="percent of train annotations that give multi-intent commands "
                              "(default 100)")
    prepare.add_argument("--single-split", metavar="NAME", default=None,
                         help="write every instance into NAME.parquet instead of train/valid/test")
    prepare.add_argument("--no-out-of-scope", dest="out_of_scope", action="store_false",
                         help="with --alfred: do not write out_of_scope_<split>.parquet (the "
                              "out-of-scope rows: other ALFRED skills, non-commands, noise)")
    prepare.add_argument("--quiet", action="store_true", help="no progress bar")
    prepare.add_argument("--force", action="store_true",
                         help="write into --out even if it holds files this command did not write")

    train = add("train", _run_train, "Train a classifier on a prepared dataset.")
    train.add_argument("--model", required=True, choices=model_names(),
                       help="the model to train: " + ", ".join(model_names()))
    train.add_argument("--data", type=Path, required=True,
                       help="folder with train.parquet and valid.parquet")
    train.add_argument("--out", type=Path, required=True, help="model folder to write")
    train.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    train.add_argument("--epochs", type=int, default=None, help="maximum epochs (model default)")
    train.add_argument("--config", type=Path, default=None,
                       help="JSON file of settings that override the model's defaults")
    train.add_argument("--preset", choices=list(PRESET_NAMES), default=None,
                       help="named settings instead of the model's defaults: 'paper' is the "
                            "paper's (what reproduce trains; today also the defaults), "
                            "'robust' DIET-M's settings for speech-recogniser text "
                            "(docs/robustness.md)")
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    train.add_argument("--force", action="store_true",
                       help="replace --out even if it is not empty (e.g. an earlier model)")

    evaluate = add("evaluate", _run_evaluate, "Evaluate a trained model on a Parquet file.")
    evaluate.add_argument("--model", type=Path, required=True, help="model folder")
    evaluate.add_argument("--data", type=Path, required=True, help="Parquet file to evaluate on")
    evaluate.add_argument("--out", type=Path, default=None,
                          help="folder for metrics.json, the per-intent table and confusion matrix")
    evaluate.add_argument("--force", action="store_true",
                         help="write into --out even if it holds files this command did not write")
    evaluate.add_argument("--out-of-scope", type=Path, default=None, metavar="FILE",
                          help="out-of-scope rows for the detection figures (default: "
                               "out_of_scope_<data file name> beside --data, when it exists)")
    evaluate.add_argument("--rooms", type=Path, default=None, metavar="ROOMS.parquet",
                          help="also place each row in its real room (prepare's rooms.parquet) "
                               "and report entities, grounding and plans (grounding.json)")

    calibrate = add("calibrate", _run_calibrate,
                    "Fit a trained model's temperature, out-of-scope detector and ask / refuse "
                    "thresholds on the valid split, into its folder.")
    calibrate.add_argument("--model", type=Path, required=True, help="model folder")
    calibrate.add_argument("--data", type=Path, required=True,
                           help="prepared data folder (train/valid and out_of_scope_train/valid)")
    calibrate.add_argument("--refuse-budget", type=float, default=0.4, metavar="PERCENT",
                           help="percent of valid in-scope rows that may be refused (default 0.4)")
    calibrate.add_argument("--ask-budget", type=float, default=0.1, metavar="PERCENT",
                           help="percent of valid in-scope rows that may be asked (default 0.1)")
    calibrate.add_argument("--no-detector", dest="detector", action="store_false",
                           help="temperature and ask threshold only (no out-of-scope rows)")
    calibrate.add_argument("--quiet", action="store_true", help="no progress messages")

    reproduce = add("reproduce", _run_reproduce,
                    "Reproduce the paper's Tables 3 and 4 and write report.md.")
    reproduce.add_argument("--alfred", type=Path, required=True, help="ALFRED json_2.1.0 folder")
    reproduce.add_argument("--out", type=Path, required=True, help="output folder")
    reproduce.add_argument("--seeds", type=int, default=None,
                           help="seeds per setting (default 3; 1 with --quick)")
    reproduce.add_argument("--quick", action="store_true",
                           help="a smaller version of the same report, in minutes")
    reproduce.add_argument("--jobs", type=int, default=1,
                           help="runs at a time, each in its own process with one torch "
                                "thread (default 1)")
    reproduce.add_argument("--report-only", action="store_true",
                           help="train nothing: write the report from the runs finished so far")
    reproduce.add_argument("--quiet", action="store_true", help="no progress bars")
    reproduce.add_argument("--force", action="store_true",
                         help="write into --out even if it holds files this command did not write")

    robust = add("robustness", _run_robustness,
                 "Accuracy under speech-recogniser text, everyday phrasing and perception noise.")
    robust.add_argument("--model", type=Path, nargs="+", required=True, metavar="DIR",
                        help="model folder(s); several are compared side by side")
    robust.add_argument("--data", type=Path, required=True,
                        help="Parquet file of dataset rows (with their positions), e.g. "
                             "the test split")
    robust.add_argument("--out", type=Path, default=None,
                        help="folder for robustness.json and robustness.png")
    robust.add_argument("--seed", type=int, default=0, help="seed of the perturbations (default 0)")
    robust.add_argument("--no-everyday", action="store_true",
                        help="leave out the everyday-phrasing set")
    robust.add_argument("--quiet", action="store_true", help="no progress lines")

    everyday = add("everyday", _run_everyday,
                   "Write the everyday-phrasing set, placed in scenes, as a Parquet file.")
    everyday.add_argument("--out", type=Path, required=True, help="the .parquet file to write")
    everyday.add_argument("--seed", type=int, default=0, help="seed of the scenes (default 0)")
    everyday.add_argument("--commands", type=Path, default=None,
                          help="a commands file of the same format (default: the packaged set)")

    default_model = "model folder (default: the bundled DIET-M, see 'mmintent info')"
    predict = add("predict", _run_predict, "Predict the intent and plan for one command.")
    predict.add_argument("--model", type=Path, default=None, help=default_model)
    predict.add_argument("text", help="the command, e.g. \"pick up the book\"")
    scene = predict.add_mutually_exclusive_group(required=True)
    scene.add_argument("--scene", type=Path, help="scene JSON file")
    scene.add_argument("--features", help=f"the {SCENE_DIM} scene features, comma-separated: "
                                          f"{','.join(FEATURE_NAMES)}")
    predict.add_argument("--json", action="store_true", help="print JSON")
    predict.add_argument("--ask-threshold", type=float, default=None, metavar="P",
                         help="ask when the calibrated confidence is below P, in [0, 1] "
                              "(default: the model folder's)")
    predict.add_argument("--refuse-threshold", type=float, default=None, metavar="P",
                         help="refuse when the out-of-scope score is at least P, in [0, 1] "
                              "(default: the model folder's)")

    serve = add("serve", _run_serve, "Serve a model over HTTP.")
    serve.add_argument("--model", type=Path, default=None, help=default_model)
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    serve.add_argument("--max-text-chars", type=int, default=1000, metavar="N",
                       help="longest command accepted, in characters (default 1000)")
    serve.add_argument("--max-batch", type=int, default=64, metavar="N",
                       help="most items in one /parse/batch request (default 64)")
    serve.add_argument("--max-objects", type=int, default=500, metavar="N",
                       help="most objects in a room scene (default 500)")
    serve.add_argument("--lm", default=None, metavar="DIR|general|none",
                       help="language model of POST /parse/audio: a folder from build-lm, "
                            "'general', or 'none' (default: MODEL/speech-lm if present, "
                            "else no speech)")
    serve.add_argument("--max-audio-seconds", type=float, default=60.0, metavar="S",
                       help="longest recording accepted by /parse/audio (default 60)")

    build_lm = add("build-lm", _run_build_lm,
                   "Build the domain language model for speech from a train split.")
    build_lm.add_argument("--data", type=Path, required=True,
                          help="dataset folder (its train.parquet is read) or a Parquet file")
    build_lm.add_argument("--out", type=Path, required=True,
                          help="folder to write (MODEL_DIR/speech-lm is found by listen and "
                               "serve without --lm)")
    build_lm.add_argument("--order", type=int, default=3, help="n-gram order (default 3)")

    listen = add("listen", _run_listen,
                 "Recognise a spoken command offline, then predict its intent and plan.")
    listen.add_argument("--model", type=Path, default=None, help=default_model)
    audio = listen.add_mutually_exclusive_group(required=True)
    audio.add_argument("--wav", type=Path, help="a 16 kHz mono 16-bit WAV file")
    audio.add_argument("--mic", action="store_true", help="record from the microphone")
    listen.add_argument("--seconds", type=float, default=5.0,
                        help="with --mic: seconds to record (default 5)")
    context = listen.add_mutually_exclusive_group(required=True)
    context.add_argument("--scene", type=Path, help="scene JSON file")
    context.add_argument("--features", help=f"the {SCENE_DIM} scene features, comma-separated: "
                                            f"{','.join(FEATURE_NAMES)}")
    listen.add_argument("--lm", default=None, metavar="DIR|general",
                        help="language model: a folder from build-lm or 'general' (default: "
                             "MODEL/speech-lm if present, else general)")
    listen.add_argument("--json", action="store_true", help="print the JSON of /parse/audio")

    info = add("info", _run_info, "Describe a model folder: its training data, settings, "
                                  "seed, scores and code version (default: the bundled model).")
    info.add_argument("--model", type=Path, default=None,
                      help="model folder (default: the bundled DIET-M)")
    info.add_argument("--json", action="store_true", help="print JSON")
    return parser


class _Version(argparse.Action):
    """``--version``: the package's version and its bundled model, read only when asked."""

    def __call__(self, parser, namespace, values, option_string=None):  # noqa: ANN001
        from mmintent.bundled.info import version_text

        print(version_text())
        parser.exit()


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except MmintentError as error:
        print(f"mmintent {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mmintent {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (e.g. `| head`): stop quietly.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
