"""The handlers of the ``mmintent`` subcommands (``mmintent.cli`` parses the arguments):
each reads its ``argparse.Namespace``, calls the module that does the work and prints.
"""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from mmintent.core.errors import DataError
from mmintent.core.inputs import MAX_TEXT_CHARS
from mmintent.core.scene_features import (
    FEATURE_NAMES,
    SCENE_DIM,
    SceneFeatureValues,
    check_feature_values,
)

if TYPE_CHECKING:
    from mmintent.serving.predict import Interpretation

RANKING_SHOWN = 5  # ranking entries printed by ``mmintent predict`` (--json carries all)


def run_prepare(args: argparse.Namespace) -> int:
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


def run_train(args: argparse.Namespace) -> int:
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


def run_evaluate(args: argparse.Namespace) -> int:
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


def run_calibrate(args: argparse.Namespace) -> int:
    from mmintent.evaluation.calibrate import CalibrationTargets, calibrate

    result = calibrate(
        model_dir=args.model, data_dir=args.data,
        targets=CalibrationTargets(refuse_budget=args.refuse_budget / 100.0,
                                   ask_budget=args.ask_budget / 100.0,
                                   environments=args.environments / 100.0),
        detector=args.detector, progress=not args.quiet)
    print(result.summary())
    return 0


def run_reproduce(args: argparse.Namespace) -> int:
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
        joint=args.joint,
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


def run_robustness(args: argparse.Namespace) -> int:
    from mmintent.evaluation.robustness import robustness

    report = robustness(model_dirs=args.model, data_file=args.data, out_dir=args.out,
                        seed=args.seed, everyday=not args.no_everyday, progress=not args.quiet,
                        everyday_set=args.everyday_set)
    print(report.summary())
    return 0


def run_everyday(args: argparse.Namespace) -> int:
    from mmintent.data.everyday import write_everyday

    path = write_everyday(args.out, seed=args.seed, commands_file=args.commands,
                          set_name=args.set_name)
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


def run_predict(args: argparse.Namespace) -> int:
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


def run_info(args: argparse.Namespace) -> int:
    from mmintent.bundled.info import model_info, render_info

    info = model_info(args.model)
    print(json.dumps(info, indent=2) if args.json else render_info(info))
    return 0


def run_serve(args: argparse.Namespace) -> int:
    from mmintent.serving.server import serve

    return serve(model_dir=args.model, host=args.host, port=args.port,
                 max_text_chars=args.max_text_chars, max_batch=args.max_batch,
                 max_objects=args.max_objects, language_model=args.lm,
                 max_audio_seconds=args.max_audio_seconds,
                 max_batch_items_in_flight=args.max_batch_items_in_flight,
                 workers=args.workers)


def run_build_lm(args: argparse.Namespace) -> int:
    from mmintent.speech.lm import LanguageModelSettings, build_language_model

    report = build_language_model(args.data, args.out, LanguageModelSettings(order=args.order))
    print(report.summary())
    return 0


def run_hear_train(args: argparse.Namespace) -> int:
    from mmintent.speech.heard import HearSettings, hear_train

    bars: list = []  # made at the first recording, after the inputs are checked

    def progress(done: int, total: int) -> None:
        if not bars:
            from tqdm import tqdm

            bars.append(tqdm(total=total, desc="hearing", unit="command"))
        bars[0].update(done - bars[0].n)

    try:
        report = hear_train(args.data, HearSettings(commands=args.commands, seed=args.seed),
                            jobs=args.jobs, out=args.out, force=args.force,
                            progress=None if args.quiet else progress)
    finally:
        for bar in bars:
            bar.close()
    print(report.summary())
    return 0


def run_listen(args: argparse.Namespace) -> int:
    from mmintent.serving.scene import load_scene
    from mmintent.serving.listen import listen
    from mmintent.speech.listen import spoken_answer

    scene = load_scene(args.scene) if args.scene is not None else None
    features = parse_features_option(args.features) if args.features is not None else None
    heard = listen(model_dir=args.model, wav=args.wav, mic=args.mic, seconds=args.seconds,
                   scene=scene, features=features, language_model=args.lm)
    transcript = heard.transcript
    if args.json:
        print(json.dumps(spoken_answer(transcript, heard.answer.to_dict(), heard.recognizer,
                                       [other.to_dict() for other in heard.alternatives]),
                         indent=2))
        return 0
    print(f"transcript: {transcript.text}")
    for text, other in zip(transcript.alternatives, heard.alternatives):
        print(f"also heard: {text} ({other.decision}: {other.prediction.intent})")
    print(render_interpretation(heard.answer))
    print(f"speech:     {transcript.audio_seconds:.1f} s of audio decoded in "
          f"{transcript.decode_seconds:.2f} s (real-time factor "
          f"{transcript.real_time_factor:.2f}), {heard.recognizer.name} language model")
    where = "bundled; 'mmintent info' describes it" if args.model is None else args.model
    print(f"model:      {heard.classifier.name} ({where})")
    return 0
