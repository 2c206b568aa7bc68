"""What speech costs: WER with the general and the domain language model, intent accuracy from
audio against the same commands as text, and the recogniser's real-time factor on one core.

    python benchmarks/bench_speech.py --data data/full --model models/diet-m \\
        [--testset runs/speech-testset] [--commands 500] [--variants 60] [--jobs 2] \\
        [--general-limit N | --no-general] [--out runs/speech-bench.json] \\
        [--split valid --skip N] [--decoder NAME=VALUE ...]

``--split valid`` speaks the valid split's commands instead (into another ``--testset``
folder): the set the recogniser's settings are chosen on, never the test split;
``--decoder`` tries other settings and ``--skip N`` leaves out the first N commands (those
settings were chosen on), so what a setting buys is measured on commands it was not tuned on.

1. The audio test set (``mmintent.speech.testset``): ``--commands`` distinct commands of
   ``DATA/test.parquet`` spoken by espeak-ng in 5 US English voices at 130/155/180 words a
   minute, plus ``--variants`` recording-like copies (noise at 20 and 10 dB SNR, slower
   tempo, reverberation, a quiet far speaker, a narrow-band microphone). Built once into
   ``--testset`` and reused (``--rebuild`` to make it again).
2. The domain language model, built from ``DATA/train.parquet`` (as ``mmintent build-lm``).
3. Every recording decoded with the domain model, the clean ones also with pocketsphinx's
   general model (the first ``--general-limit`` of them; all by default). ``--jobs``
   decoders run in parallel processes; the real-time factor is each decoder's CPU time over
   the audio's length, so it is the cost on one core whatever else the machine runs.
4. Intent accuracy over every test row with a spoken command (a command appears in several
   scenes), the model given: the written text; its spoken form (lower case, no punctuation,
   numbers as words: what a perfect recogniser writes); the transcripts.
5. Asking again (``mmintent.speech.listen.hearing_doubt``): the answers of the transcripts
   where another reading of the recording would do otherwise become asks; how many, how many
   of them were wrong, and how many answers are acted on and wrong without it and with it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from mmintent.speech.text import NO_ERRORS, WordErrors, word_errors

_RECOGNIZER = None


def _start_worker(lm_spec: str, settings) -> None:
    global _RECOGNIZER
    from mmintent.speech.recognizer import Recognizer, resolve_language_model

    _RECOGNIZER = Recognizer(resolve_language_model(lm_spec), settings)


def _decode(path: str) -> tuple[str, float, float, tuple[str, ...]]:
    from mmintent.speech.audio import read_wav

    transcript = _RECOGNIZER.transcribe(read_wav(path, max_seconds=1e9, max_bytes=1 << 40))
    return (transcript.text, transcript.decode_seconds, transcript.audio_seconds,
            transcript.alternatives)


def decode_all(lm_spec: str, paths: list[str], jobs: int, label: str, settings) -> list[tuple]:
    started = time.perf_counter()
    with ProcessPoolExecutor(jobs, initializer=_start_worker,
                             initargs=(lm_spec, settings)) as pool:
        results = list(pool.map(_decode, paths, chunksize=4))
    print(f"  decoded {len(paths)} recordings with the {label} model in "
          f"{time.perf_counter() - started:.0f} s of wall time ({jobs} processes)", flush=True)
    return results


def wer(pairs) -> WordErrors:
    total = NO_ERRORS
    for reference, hypothesis in pairs:
        total = total + word_errors(reference.split(), hypothesis.split())
    return total


def rtf_line(results: list[tuple]) -> str:
    cpu = np.array([r[1] for r in results])
    audio = np.array([r[2] for r in results])
    each = cpu / audio
    return (f"{cpu.sum() / audio.sum():.3f} overall ({cpu.sum():.0f} s CPU for "
            f"{audio.sum():.0f} s of audio), per recording p50 {np.percentile(each, 50):.3f} "
            f"p90 {np.percentile(each, 90):.3f} max {each.max():.3f}")


def earlier_transcripts(path: Path, recordings, general_set) -> tuple[dict, dict, list]:
    """The domain and general transcripts an earlier run wrote with ``--out`` (as
    ``decode_all`` gives them, without the times), and the recordings of the general run;
    exits naming the file where it does not hold every recording of this test set."""
    try:
        earlier = json.loads(path.read_text())["transcripts"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        sys.exit(f"bench_speech: --transcripts {path}: not the --out file of a run ({error})")
    missing = [r.id for r in recordings if r.id not in earlier]
    changed = [r.id for r in recordings
               if r.id in earlier and earlier[r.id].get("reference") != r.reference]
    if missing or changed:
        sys.exit(f"bench_speech: --transcripts {path}: another test set (recordings missing: "
                 f"{', '.join(missing[:5]) or 'none'}; references differing: "
                 f"{', '.join(changed[:5]) or 'none'})")
    domain = {r.id: (earlier[r.id]["domain"] or "", 0.0, 0.0,
                     tuple(earlier[r.id].get("alternatives", ()))) for r in recordings}
    general_set = [r for r in general_set if earlier[r.id].get("general") is not None]
    general = {r.id: (earlier[r.id]["general"], 0.0, 0.0, ()) for r in general_set}
    return domain, general, general_set


def asking_again(classifier, by_id, clean, variants, domain) -> dict:
    """What ``hearing_doubt`` does to the answers of the domain-LM transcripts, as the service
    answers them (``interpret`` in each row's scene, the model's own thresholds): how many
    answers it turns into asks, how many of the wrong ones among them, and how many answers
    are acted on and wrong with it and without it."""
    from mmintent.serving.predict import interpret
    from mmintent.speech.listen import hearing_doubt

    print("\nasking again where another reading of the recording would do otherwise "
          "(hearing_doubt), the answers of the domain-LM transcripts")
    outcome = {}  # row id -> (right, acted, asked again): each row answered once
    for r in clean + variants:
        text, alternatives = domain[r.id][0] or ".", domain[r.id][3]
        for row_id in r.row_ids:
            row = by_id.loc[row_id]
            features = [float(v) for v in row["features"]]
            answer = interpret(classifier, text, features=features).to_dict()
            others = [interpret(classifier, t, features=features).to_dict()
                      for t in alternatives]
            outcome[r.id, row_id] = (answer["intent"]["name"] == row["intent"],
                                     answer["decision"] == "act",
                                     bool(hearing_doubt(answer, list(zip(alternatives,
                                                                         others)))))
    report = {}
    for label, recs in (("clean", clean), ("variants", variants), ("all", clean + variants)):
        rows = [outcome[r.id, row_id] for r in recs for row_id in r.row_ids]
        if not rows:
            continue
        c = {"rows": len(rows), "wrong": sum(not right for right, _, _ in rows),
             "acted_before": sum(acted for _, acted, _ in rows),
             "acted_wrong_before": sum(acted and not right for right, acted, _ in rows),
             "asked_again": sum(asked for _, _, asked in rows),
             "asked_again_wrong": sum(asked and not right for right, _, asked in rows),
             "acted": sum(acted and not asked for _, acted, asked in rows),
             "acted_wrong": sum(acted and not asked and not right
                                for right, acted, asked in rows)}
        print(f"  {label:<9} {c['rows']} rows: asked again {c['asked_again']} "
              f"({c['asked_again'] / c['rows']:.1%}), of them wrong {c['asked_again_wrong']} "
              f"(of {c['wrong']} wrong); acted on and wrong {c['acted_wrong_before']} "
              f"({c['acted_wrong_before'] / c['rows']:.1%}) -> {c['acted_wrong']} "
              f"({c['acted_wrong'] / c['rows']:.1%}); acted on {c['acted_before']} -> "
              f"{c['acted']}")
        report[label] = c
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True,
                        help="prepared dataset folder (train.parquet, test.parquet)")
    parser.add_argument("--model", type=Path, required=True, help="intent model folder")
    parser.add_argument("--testset", type=Path, default=Path("runs/speech-testset"))
    parser.add_argument("--rebuild", action="store_true", help="make the test set again")
    parser.add_argument("--commands", type=int, default=500)
    parser.add_argument("--variants", type=int, default=60)
    parser.add_argument("--jobs", type=int, default=1, help="decoders in parallel")
    parser.add_argument("--general-limit", type=int, default=None,
                        help="decode only this many clean recordings with the general model")
    parser.add_argument("--out", type=Path, default=None, help="JSON file of the results")
    parser.add_argument("--split", default="test", choices=("test", "valid"),
                        help="the split whose commands are spoken (valid: for choosing "
                             "settings; build it into its own --testset folder)")
    parser.add_argument("--skip", type=int, default=0, metavar="N",
                        help="leave out the first N commands (and their variants), e.g. "
                             "those settings were chosen on")
    parser.add_argument("--decoder", action="append", default=[], metavar="NAME=VALUE",
                        help="a decoder setting other than the default (a field of "
                             "mmintent.speech.recognizer.DecoderSettings); repeatable")
    parser.add_argument("--transcripts", type=Path, default=None, metavar="FILE",
                        help="score the transcripts of an earlier run's --out FILE (same "
                             "test set) instead of decoding again: another intent model on "
                             "the same recognised audio, with no real-time factor")
    parser.add_argument("--general", action=argparse.BooleanOptionalAction, default=True,
                        help="also decode with the general language model (default: yes)")
    args = parser.parse_args()

    import torch

    from mmintent.models.classifier import IntentClassifier
    from mmintent.speech.lm import build_language_model
    from mmintent.speech.testset import build_audio_testset, read_manifest
    from mmintent.speech.text import spoken_form

    from dataclasses import asdict, fields, replace

    from mmintent.speech.recognizer import DecoderSettings

    torch.set_num_threads(1)
    settings, kinds = DecoderSettings(), {f.name: f.type for f in fields(DecoderSettings)}
    for item in args.decoder:
        name, _, value = item.partition("=")
        if name not in kinds:
            parser.error(f"--decoder {item}: no setting {name!r} (one of {', '.join(kinds)})")
        parse = {"int": int, "float": float}.get(kinds[name], lambda text: tuple(
            float(part) for part in text.split(",")))  # warps=0.88,1.0,1.12
        settings = replace(settings, **{name: parse(value)})
    test_file = args.data / f"{args.split}.parquet"
    if args.rebuild or not (args.testset / "manifest.jsonl").is_file():
        started = time.perf_counter()
        build_audio_testset(test_file, args.testset, commands=args.commands,
                            variants=args.variants, progress=True)
        print(f"audio test set built in {time.perf_counter() - started:.0f} s")
    recordings = read_manifest(args.testset)
    skipped = {r.text for r in [r for r in recordings if r.variant == "clean"][:args.skip]}
    recordings = [r for r in recordings if r.text not in skipped]
    clean = [r for r in recordings if r.variant == "clean"]
    variants = [r for r in recordings if r.variant != "clean"]
    meta = json.loads((args.testset / "testset.json").read_text())
    print(f"audio test set {args.testset}: {len(clean)} commands "
          f"({sum(r.seconds for r in clean) / 60:.1f} min) + {len(variants)} variants, "
          f"voices {', '.join(meta['voices'])} at {meta['words_per_minute']} wpm; "
          f"{meta['tools']['espeak-ng']}")

    lm_dir = args.testset / "domain-lm"
    report = build_language_model(args.data, lm_dir)
    print(report.summary())
    print(f"decoder settings: {asdict(settings)}")

    general_set = clean[: args.general_limit] if args.general_limit else clean
    general_set = general_set if args.general else []
    if args.transcripts:
        domain, general, general_set = earlier_transcripts(args.transcripts, recordings,
                                                           general_set)
    else:
        paths = [str(args.testset / r.file) for r in recordings]
        domain = dict(zip((r.id for r in recordings),
                          decode_all(str(lm_dir), paths, args.jobs, "domain", settings)))
        general = dict(zip((r.id for r in general_set), decode_all(
            "general", [str(args.testset / r.file) for r in general_set], args.jobs,
            "general", settings))) if general_set else {}

    results: dict = {"testset": meta, "model": str(args.model)}
    print("\nword error rate (substitutions + deletions + insertions over reference words)")
    rows = [("domain LM, clean", wer((r.reference, domain[r.id][0]) for r in clean), len(clean)),
            ("domain LM, clean, same subset as general",
             wer((r.reference, domain[r.id][0]) for r in general_set), len(general_set)),
            ("general LM, clean", wer((r.reference, general[r.id][0]) for r in general_set),
             len(general_set)),
            ("domain LM, all variants", wer((r.reference, domain[r.id][0]) for r in variants),
             len(variants))]
    by_kind = defaultdict(list)
    for r in variants:
        by_kind[r.variant].append(r)
    rows += [(f"domain LM, variant {kind}", wer((r.reference, domain[r.id][0]) for r in rs),
              len(rs)) for kind, rs in sorted(by_kind.items())]
    by_voice = defaultdict(list)
    for r in clean:
        by_voice[f"{r.voice}"].append(r)
    rows += [(f"domain LM, clean, voice {voice}",
              wer((r.reference, domain[r.id][0]) for r in rs), len(rs))
             for voice, rs in sorted(by_voice.items())]
    by_rate = defaultdict(list)
    for r in clean:
        by_rate[r.words_per_minute].append(r)
    rows += [(f"domain LM, clean, {rate} wpm", wer((r.reference, domain[r.id][0]) for r in rs),
              len(rs)) for rate, rs in sorted(by_rate.items())]
    results["wer"] = {}
    for name, errors, count in [row for row in rows if row[2]]:
        print(f"  {name:<44} {100 * errors.rate:6.2f} %  ({count} recordings, "
              f"{errors.reference_words} words: S {errors.substitutions} D {errors.deletions} "
              f"I {errors.insertions})")
        results["wer"][name] = {"rate": errors.rate, "recordings": count,
                                "words": errors.reference_words}

    if args.transcripts:
        print(f"\nthe transcripts of {args.transcripts} (no decoding, no real-time factor)")
        results["transcripts_of"] = str(args.transcripts)
    else:
        print("\nreal-time factor (decoder CPU time / audio time, one core)")
        print(f"  domain LM:  {rtf_line(list(domain.values()))}")
        if general:
            print(f"  general LM: {rtf_line(list(general.values()))}")
        results["rtf"] = {name: sum(r[1] for r in rs) / sum(r[2] for r in rs)
                          for name, rs in (("domain", list(domain.values())),
                                           ("general", list(general.values()))) if rs}
        results["decoder"] = asdict(settings)

    # intent accuracy over the rows of each spoken command
    model_hash = hashlib.sha256((args.model / "model.safetensors").read_bytes()).hexdigest()
    classifier = IntentClassifier.load(args.model)
    frame = pd.read_parquet(test_file, columns=["id", "text", "features", "intent"])
    by_id = frame.set_index("id")
    print(f"\nintent accuracy of {classifier.name} ({args.model}, weights sha256 "
          f"{model_hash[:12]}) over the {args.split} rows of the spoken commands")
    results["intent_accuracy"] = {}

    def accuracy(recs, text_of) -> tuple[float, int]:
        ids = [i for r in recs for i in r.row_ids]
        texts = [text_of(r) for r in recs for _ in r.row_ids]
        rows_ = by_id.loc[ids]
        features = np.stack(rows_["features"].to_numpy())
        predicted = [p.intent for p in classifier.predict_batch(
            [t if t.strip() else "." for t in texts], features)]
        return float(np.mean(np.array(predicted) == rows_["intent"].to_numpy())), len(ids)

    for label, recs, text_of in (
        ("clean: written text", clean, lambda r: r.text),
        ("clean: spoken form of the text (lower case)", clean, lambda r: r.reference),
        ("clean: domain-LM transcript", clean, lambda r: domain[r.id][0]),
        ("general subset: written text", general_set, lambda r: r.text),
        ("general subset: spoken form", general_set, lambda r: r.reference),
        ("general subset: general-LM transcript", general_set, lambda r: general[r.id][0]),
        ("general subset: domain-LM transcript", general_set, lambda r: domain[r.id][0]),
        ("variants: written text", variants, lambda r: r.text),
        ("variants: spoken form", variants, lambda r: r.reference),
        ("variants: domain-LM transcript", variants, lambda r: domain[r.id][0]),
    ):
        if not recs:
            continue
        value, count = accuracy(recs, text_of)
        print(f"  {label:<46} {value:.4f}  ({count} rows)")
        results["intent_accuracy"][label] = {"accuracy": value, "rows": count}

    results["asking_again"] = asking_again(classifier, by_id, clean, variants, domain)

    empty = sum(1 for r in recordings if not domain[r.id][0])
    print(f"\n{empty} recordings gave an empty domain-LM transcript (counted as all deletions)")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        results["transcripts"] = {r.id: {"reference": r.reference, "domain": domain[r.id][0],
                                         "alternatives": list(domain[r.id][3]),
                                         "general": general.get(r.id, (None,))[0]}
                                  for r in recordings}
        args.out.write_text(json.dumps(results, indent=2) + "\n")
        print(f"results written to {args.out}")


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    main()
