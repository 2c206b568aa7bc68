"""The ``mmintent`` command: its arguments and the entry point. Each subcommand's handler is
in ``mmintent.commands``; it imports what it needs when it runs, so ``mmintent --help`` stays
fast and optional libraries load only where used.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from mmintent import commands
from mmintent.core.errors import MmintentError
from mmintent.core.scene_features import FEATURE_NAMES, SCENE_DIM
from mmintent.models.registry import PRESET_NAMES, model_names


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mmintent",
        description="Multi-modal intent classification for assistive robots.",
    )
    parser.add_argument("--version", action=_Version, nargs=0,
                        help="show the version and the bundled model, and exit")
    subcommands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, handler: Callable[[argparse.Namespace], int], help_text: str):
        sub = subcommands.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(handler=handler)
        return sub

    prepare = add("prepare", commands.run_prepare, "Build the situated intent dataset from ALFRED.")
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

    train = add("train", commands.run_train, "Train a classifier on a prepared dataset.")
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
                            "paper's (no augmentation; what reproduce trains), "
                            "'no-punctuation' DIET-M's defaults with punctuation marks "
                            "dropped (docs/robustness.md)")
    train.add_argument("--quiet", action="store_true", help="no progress bar")
    train.add_argument("--force", action="store_true",
                       help="replace --out even if it is not empty (e.g. an earlier model)")

    evaluate = add("evaluate", commands.run_evaluate, "Evaluate a trained model on a Parquet file.")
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

    calibrate = add("calibrate", commands.run_calibrate,
                    "Fit a trained model's temperature, out-of-scope detector and ask / refuse "
                    "thresholds on the valid split, into its folder.")
    calibrate.add_argument("--model", type=Path, required=True, help="model folder")
    calibrate.add_argument("--data", type=Path, required=True,
                           help="prepared data folder (train/valid and out_of_scope_train/valid)")
    calibrate.add_argument("--refuse-budget", type=float, default=0.4, metavar="PERCENT",
                           help="percent of valid in-scope rows that may be refused (default 0.4)")
    calibrate.add_argument("--ask-budget", type=float, default=0.1, metavar="PERCENT",
                           help="percent of valid in-scope rows that may be asked (default 0.1)")
    calibrate.add_argument("--environments", type=float, default=90.0, metavar="PERCENT",
                           help="percent of resamples of valid's environments in which the "
                                "budgets must hold (default 90; 0: on valid as it is)")
    calibrate.add_argument("--no-detector", dest="detector", action="store_false",
                           help="temperature and ask threshold only (no out-of-scope rows)")
    calibrate.add_argument("--quiet", action="store_true", help="no progress messages")

    reproduce = add("reproduce", commands.run_reproduce,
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
    reproduce.add_argument("--joint", action="store_true",
                           help="also train DIET-M with its defaults (the entity head trained "
                                "jointly with the intent) per seed, and compare it with the "
                                "paper's intent-only DIET-M in the report")
    reproduce.add_argument("--quiet", action="store_true", help="no progress bars")
    reproduce.add_argument("--force", action="store_true",
                         help="write into --out even if it holds files this command did not write")

    robust = add("robustness", commands.run_robustness,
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
    robust.add_argument("--everyday-set", default="test", metavar="test|dev|FILE.tsv",
                        help="the everyday set scored: 'test' (default, the one reported), "
                             "'dev' (the one augmentation is tuned against) or a commands file")
    robust.add_argument("--quiet", action="store_true", help="no progress lines")

    everyday = add("everyday", commands.run_everyday,
                   "Write the everyday-phrasing set, placed in scenes, as a Parquet file.")
    everyday.add_argument("--out", type=Path, required=True, help="the .parquet file to write")
    everyday.add_argument("--seed", type=int, default=0, help="seed of the scenes (default 0)")
    which = everyday.add_mutually_exclusive_group()
    which.add_argument("--set", choices=("test", "dev"), default="test", dest="set_name",
                       help="the packaged set: 'test' (default) or 'dev'")
    which.add_argument("--commands", type=Path, default=None,
                       help="a commands file of the same format (default: the packaged set)")

    default_model = "model folder (default: the bundled DIET-M, see 'mmintent info')"
    predict = add("predict", commands.run_predict, "Predict the intent and plan for one command.")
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

    serve = add("serve", commands.run_serve, "Serve a model over HTTP.")
    serve.add_argument("--model", type=Path, default=None, help=default_model)
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    serve.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    serve.add_argument("--max-text-chars", type=int, default=1000, metavar="N",
                       help="longest command accepted, in characters (default 1000)")
    serve.add_argument("--max-batch", type=int, default=64, metavar="N",
                       help="most items in one /parse/batch request (default 64)")
    serve.add_argument("--max-batch-items-in-flight", type=int, default=512, metavar="N",
                       help="most /parse/batch items admitted and not yet answered; a batch "
                            "over it gets 503 with Retry-After (default 512)")
    serve.add_argument("--max-objects", type=int, default=500, metavar="N",
                       help="most objects in a room scene (default 500)")
    serve.add_argument("--lm", default=None, metavar="DIR|general|none",
                       help="language model of POST /parse/audio: a folder from build-lm, "
                            "'general', or 'none' (default: MODEL/speech-lm if present, "
                            "else the bundled domain language model)")
    serve.add_argument("--max-audio-seconds", type=float, default=60.0, metavar="S",
                       help="longest recording accepted by /parse/audio (default 60)")
    serve.add_argument("--workers", type=int, default=1, metavar="N",
                       help="worker processes sharing the port, for N cores (1 to 64, default 1; "
                            "each worker has the limits above)")

    build_lm = add("build-lm", commands.run_build_lm,
                   "Build the domain language model for speech from a train split.")
    build_lm.add_argument("--data", type=Path, required=True,
                          help="dataset folder (its train.parquet is read) or a Parquet file")
    build_lm.add_argument("--out", type=Path, required=True,
                          help="folder to write (MODEL_DIR/speech-lm is found by listen and "
                               "serve without --lm)")
    build_lm.add_argument("--order", type=int, default=3, help="n-gram order (default 3)")

    hear = add("hear-train", commands.run_hear_train,
               "Speak and decode train commands, for training on the recogniser's confusions.")
    hear.add_argument("--data", type=Path, required=True,
                      help="dataset folder from prepare (its train.parquet is read; "
                           "heard.jsonl is written into it)")
    hear.add_argument("--commands", type=int, default=2000,
                      help="distinct train commands to speak (default 2000)")
    hear.add_argument("--seed", type=int, default=0, help="chooses commands, voices, variants")
    hear.add_argument("--jobs", type=int, default=1, help="decoders in parallel (default 1)")
    hear.add_argument("--out", type=Path, default=None,
                      help="file to write (default DATA/heard.jsonl)")
    hear.add_argument("--force", action="store_true", help="replace an existing file")
    hear.add_argument("--quiet", action="store_true", help="no progress bar")

    listen = add("listen", commands.run_listen,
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
                             "MODEL/speech-lm if present, else the bundled domain language "
                             "model)")
    listen.add_argument("--json", action="store_true", help="print the JSON of /parse/audio")

    info = add("info", commands.run_info, "Describe a model folder: its training data, settings, "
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
