"""The ``mmintent`` command: argument parsing and printing only; the work is in the modules.

Each subcommand has a ``_run_<name>`` handler that imports what it needs when it runs, so
``mmintent --help`` stays fast and optional libraries load only where used.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from mmintent import __version__
from mmintent.core.errors import MmintentError


def _run_prepare(args: argparse.Namespace) -> int:
    from mmintent.data.dataset import prepare

    card = prepare(
        alfred_dir=args.alfred,
        out_dir=args.out,
        seed=args.seed,
        augment_pct=args.augment,
        single_split=args.single_split,
        progress=not args.quiet,
        force=args.force,
    )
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
    )
    print(result.summary())
    return 0


def _run_evaluate(args: argparse.Namespace) -> int:
    from mmintent.evaluation.evaluate import evaluate

    report = evaluate(model_dir=args.model, data_file=args.data, out_dir=args.out,
                      force=args.force)
    print(report.summary())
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


def _run_predict(args: argparse.Namespace) -> int:
    from mmintent.serving.predict import predict_command

    return predict_command(
        model_dir=args.model,
        text=args.text,
        scene_file=args.scene,
        features=args.features,
        as_json=args.json,
    )


def _run_serve(args: argparse.Namespace) -> int:
    from mmintent.serving.server import serve

    serve(model_dir=args.model, host=args.host, port=args.port,
          max_text_chars=args.max_text_chars, max_batch=args.max_batch)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mmintent",
        description="Multi-modal intent classification for assistive robots.",
    )
    parser.add_argument("--version", action="version", version=f"mmintent {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, handler: Callable[[argparse.Namespace], int], help_text: str):
        sub = commands.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(handler=handler)
        return sub

    prepare = add("prepare", _run_prepare, "Build the situated intent dataset from ALFRED.")
    prepare.add_argument("--alfred", type=Path, required=True,
                         help="ALFRED json_2.1.0 folder (or, with --single-split, any folder "
                              "of trajectories, e.g. one split folder of it)")
    prepare.add_argument("--out", type=Path, required=True, help="output folder")
    prepare.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    prepare.add_argument("--augment", type=float, default=100.0, metavar="PERCENT",
                         help="percent of train annotations that give multi-intent commands "
                              "(default 100)")
    prepare.add_argument("--single-split", metavar="NAME", default=None,
                         help="write every instance into NAME.parquet instead of train/valid/test")
    prepare.add_argument("--quiet", action="store_true", help="no progress bar")
    prepare.add_argument("--force", action="store_true",
                         help="write into --out even if it holds files this command did not write")

    train = add("train", _run_train, "Train a classifier on a prepared dataset.")
    train.add_argument("--model", required=True,
                       choices=["majority", "mlp", "mlp-m", "diet", "diet-m"])
    train.add_argument("--data", type=Path, required=True,
                       help="folder with train.parquet and valid.parquet")
    train.add_argument("--out", type=Path, required=True, help="model folder to write")
    train.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    train.add_argument("--epochs", type=int, default=None, help="maximum epochs (model default)")
    train.add_argument("--config", type=Path, default=None,
                       help="JSON file of settings that override the model's defaults")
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

    predict = add("predict", _run_predict, "Predict the intent and plan for one command.")
    predict.add_argument("--model", type=Path, required=True, help="model folder")
    predict.add_argument("text", help="the command, e.g. \"pick up the book\"")
    scene = predict.add_mutually_exclusive_group(required=True)
    scene.add_argument("--scene", type=Path, help="scene JSON file")
    scene.add_argument("--features", help="the 4 scene features, comma-separated")
    predict.add_argument("--json", action="store_true", help="print JSON")

    serve = add("serve", _run_serve, "Serve a model over HTTP.")
    serve.add_argument("--model", type=Path, required=True, help="model folder")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    serve.add_argument("--max-text-chars", type=int, default=1000, metavar="N",
                       help="longest command accepted, in characters (default 1000)")
    serve.add_argument("--max-batch", type=int, default=64, metavar="N",
                       help="most items in one /parse/batch request (default 64)")
    return parser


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
