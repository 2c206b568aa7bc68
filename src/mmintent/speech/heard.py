"""Train commands as this recogniser hears them, for training on its own confusions
(``docs/speech.md``, "Training on what the recogniser hears").

A share of the train split's distinct commands is spoken by espeak-ng and decoded by the
recogniser (``mmintent.speech.recognizer``), and each command's transcript is kept beside it:
``heard.jsonl`` in the dataset folder, which training reads when ``training.augment_heard``
is above 0 (``mmintent.training.augmentation``).

Three choices keep the transcripts like those of commands the recogniser has never met:

- **Cross-fitted language models.** The runtime language model is learnt from every train
  command, so it would expect each of these exact sentences and hear them too well. The
  commands are split into ``folds`` by a hash of their text, and each fold is decoded with a
  language model built from the other folds' commands only.
- **Other voices.** The speakers are espeak-ng voices that the audio test set
  (``mmintent.speech.testset.VOICES``) never uses, at other speaking rates, so the test set
  still measures speakers the model was not trained on.
- **Rooms.** A third of the recordings get one of the recording-like degradations
  (``mmintent.speech.synthesis.VARIANTS``: noise, reverberation, a quiet or slow speaker, a
  narrow band), drawn by the same hash.

Everything is chosen by a hash of (seed, text), so the same seed gives the same commands,
voices and degradations; espeak-ng and pocketsphinx are deterministic, so the same transcripts.
Each decoded command is appended to ``heard.jsonl.partial`` as it is done: a run stopped half
way goes on from there when started again with the same settings.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from mmintent.core.errors import DataError
from mmintent.core.outputs import write_text_atomic
from mmintent.speech.recognizer import DecoderSettings
from mmintent.speech.synthesis import VARIANTS
from mmintent.speech.text import NO_ERRORS, WordErrors, spoken_form, word_errors

HEARD_FILE = "heard.jsonl"  # in the dataset folder; its description heard.json beside it
FORMAT_VERSION = 1
# espeak-ng's US English with variants the audio test set does not use (male, female, Klatt)
TRAIN_VOICES = ("en-us+m3", "en-us+m5", "en-us+m7", "en-us+f3", "en-us+f4", "en-us+klatt3")
TRAIN_RATES = (120, 145, 170, 190)  # words per minute; the test set speaks at 130, 155, 180
DEGRADED_SHARE = 1 / 3  # of the recordings get a recording-like variant


@dataclass(frozen=True)
class HearSettings:
    """How the train commands are spoken and decoded."""

    commands: int = 2000  # distinct train commands to speak
    seed: int = 0
    folds: int = 2  # language models, each learnt without one fold's commands
    # one decoding per recording (no frequency warps): three times faster than the default
    # recogniser, and its confusions a little more frequent, not of another kind
    decoder: DecoderSettings = field(default_factory=lambda: replace(DecoderSettings(),
                                                                     warps=(1.0,)))


@dataclass(frozen=True)
class HeardCommand:
    """One line of heard.jsonl."""

    text: str  # the command as written in the train split
    heard: str  # the recogniser's transcript ("" if it heard no word)
    voice: str
    words_per_minute: int
    variant: str  # "clean" or a key of VARIANTS
    fold: int
    audio_seconds: float


def _digest(seed: int, text: str) -> int:
    return int(hashlib.sha256(f"heard\0{seed}\0{text}".encode()).hexdigest()[:16], 16)


def _fold(text: str, folds: int) -> int:
    return int(hashlib.sha256(f"fold\0{text}".encode()).hexdigest()[:8], 16) % folds


def plan(texts: list[str], settings: HearSettings) -> list[dict]:
    """The recordings to make: ``settings.commands`` of ``texts`` ranked by the hash, each
    with its voice, rate, variant and fold (a dict per recording, in rank order)."""
    speakable = [text for text in dict.fromkeys(texts) if spoken_form(text)]
    if len(speakable) < settings.commands:
        raise DataError(f"{len(speakable)} distinct train commands with words; "
                        f"{settings.commands} were asked for")
    chosen = sorted(speakable, key=lambda text: (_digest(settings.seed, text), text))
    kinds = list(VARIANTS)
    items = []
    for text in chosen[:settings.commands]:
        digest = _digest(settings.seed, text)
        voice = TRAIN_VOICES[digest % len(TRAIN_VOICES)]
        digest //= len(TRAIN_VOICES)
        rate = TRAIN_RATES[digest % len(TRAIN_RATES)]
        digest //= len(TRAIN_RATES)
        degraded = (digest % 1000) < DEGRADED_SHARE * 1000
        digest //= 1000
        variant = kinds[digest % len(kinds)] if degraded else "clean"
        items.append({"text": text, "voice": voice, "words_per_minute": rate,
                      "variant": variant, "fold": _fold(text, settings.folds)})
    return items


_WORKER: dict = {}


def _start_worker(lm_dirs: list[str], decoder: DecoderSettings) -> None:
    from mmintent.speech.lm import LanguageModel
    from mmintent.speech.recognizer import Recognizer

    _WORKER["recognizers"] = [Recognizer(LanguageModel.load(d), decoder) for d in lm_dirs]


def _hear(item: dict, seed: int) -> dict:
    from mmintent.speech.synthesis import Voice, degrade, speak

    audio = speak(item["text"], Voice(item["voice"], item["words_per_minute"]))
    if item["variant"] != "clean":
        audio = degrade(audio, item["variant"], seed=_digest(seed, item["variant"] + item["text"]))
    transcript = _WORKER["recognizers"][item["fold"]].transcribe(audio)
    return {**item, "heard": transcript.text, "audio_seconds": round(audio.seconds, 3),
            "decode_seconds": round(transcript.decode_seconds, 3)}


def _fold_language_models(texts: list[str], folds: int, work: Path) -> list[Path]:
    """One language model per fold, learnt from the other folds' commands."""
    import pandas as pd

    from mmintent.speech.lm import build_language_model

    dirs = []
    for fold in range(folds):
        rest = [t for t in texts if _fold(t, folds) != fold]
        source = work / f"fold{fold}-train.parquet"
        pd.DataFrame({"text": rest}).to_parquet(source, index=False)
        build_language_model(source, work / f"fold{fold}-lm")
        dirs.append(work / f"fold{fold}-lm")
    return dirs


def _key(item: dict) -> tuple:
    return (item["text"], item["voice"], item["words_per_minute"], item["variant"],
            item["fold"])


def _read_partial(path: Path, wanted: set[tuple]) -> dict[tuple, dict]:
    """The recordings an earlier run of the same settings finished (a torn last line is
    left out and made again)."""
    done: dict[tuple, dict] = {}
    if not path.is_file():
        return done
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            item = json.loads(line)
            key = _key(item)
        except (ValueError, KeyError, TypeError):
            continue
        if key in wanted and isinstance(item.get("heard"), str):
            done[key] = item
    return done


def _lock(sink, path: Path) -> None:
    """Hold ``path`` for this run alone: two runs appending to one file would interleave."""
    import fcntl

    try:
        fcntl.flock(sink.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        raise DataError(f"{path}: another hear-train is writing it; wait for it to finish "
                        f"or stop it") from None


def _decode_into(sink, todo: list[dict], done: dict, lm_dirs: list[Path],
                 settings: HearSettings, jobs: int, resumed: int, total: int,
                 progress: Callable[[int, int], None] | None) -> None:
    """Speak and decode ``todo`` in ``jobs`` processes, each result appended to ``sink``
    (and ``done``) as soon as it is made."""
    with ProcessPoolExecutor(jobs, initializer=_start_worker,
                             initargs=([str(d) for d in lm_dirs], settings.decoder)) as pool:
        for count, result in enumerate(
                pool.map(_hear, todo, [settings.seed] * len(todo), chunksize=4), 1):
            done[_key(result)] = result
            sink.write(json.dumps(result) + "\n")
            sink.flush()
            if progress is not None:
                progress(resumed + count, total)


@dataclass(frozen=True)
class HearReport:
    """What a hear-train run wrote and measured."""

    path: Path
    commands: int
    resumed: int
    errors: WordErrors
    audio_seconds: float
    decode_seconds: float
    wall_seconds: float

    def summary(self) -> str:
        return (f"heard {self.commands:,} train commands ({self.resumed:,} from an earlier "
                f"run) in {self.wall_seconds:.0f} s: {self.audio_seconds / 60:.1f} min of "
                f"audio, real-time factor {self.decode_seconds / max(self.audio_seconds, 1e-9):.3f}, "
                f"word error rate {100 * self.errors.rate:.1f} % against the spoken form; "
                f"wrote {self.path}")


def hear_train(data_dir: str | Path, settings: HearSettings = HearSettings(), jobs: int = 1,
               out: str | Path | None = None, force: bool = False,
               progress: Callable[[int, int], None] | None = None) -> HearReport:
    """Speak and decode ``settings.commands`` train commands of ``data_dir`` and write
    ``out`` (default ``data_dir``/heard.jsonl) and its description heard.json beside it."""
    from mmintent.speech.lm import read_commands

    data_dir = Path(data_dir)
    train_file = data_dir / "train.parquet"
    if not train_file.is_file():
        raise DataError(f"{train_file}: file not found (expected a folder written by "
                        f"'mmintent prepare')")
    out = Path(out) if out is not None else data_dir / HEARD_FILE
    meta_path = out.with_name(out.stem + ".json") if out.suffix == ".jsonl" else \
        out.with_name(out.name + ".json")
    if out.exists() and not force:
        raise DataError(f"{out}: exists; pass --force to replace it")
    if settings.commands < 1 or settings.folds < 2 or jobs < 1:
        raise DataError(f"commands must be at least 1, folds at least 2 and jobs at least 1; "
                        f"got {settings.commands}, {settings.folds}, {jobs}")
    started = time.perf_counter()
    texts = read_commands(train_file)
    items = plan(texts, settings)
    partial = out.with_name(out.name + ".partial")
    done = _read_partial(partial, {_key(item) for item in items})
    resumed = len(done)
    todo = [item for item in items if _key(item) not in done]
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="mmintent-hear-") as work:
        lm_dirs = _fold_language_models(texts, settings.folds, Path(work)) if todo else []
        with partial.open("a", encoding="utf-8") as sink:
            _lock(sink, partial)
            _decode_into(sink, todo, done, lm_dirs, settings, jobs, resumed, len(items),
                         progress)
    heard = [HeardCommand(**{k: done[_key(item)][k] for k in HeardCommand.__dataclass_fields__})
             for item in items]
    errors = NO_ERRORS
    for command in heard:
        errors = errors + word_errors(spoken_form(command.text).split(), command.heard.split())
    write_text_atomic(out, "".join(json.dumps(asdict(c)) + "\n" for c in heard))
    meta = {
        "format_version": FORMAT_VERSION,
        "source": {"file": train_file.name,
                   "sha256": hashlib.sha256(train_file.read_bytes()).hexdigest()},
        "settings": {"commands": settings.commands, "seed": settings.seed,
                     "folds": settings.folds, "decoder": asdict(settings.decoder)},
        "voices": list(TRAIN_VOICES), "words_per_minute": list(TRAIN_RATES),
        "degraded_share": round(DEGRADED_SHARE, 4), "variant_kinds": list(VARIANTS),
        "audio_seconds": round(sum(c.audio_seconds for c in heard), 1),
        "word_error_rate": round(errors.rate, 4),
        "file_sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
    }
    write_text_atomic(meta_path, json.dumps(meta, indent=2) + "\n")
    partial.unlink(missing_ok=True)
    # the decoding time stays in the partial file's lines only: heard.jsonl is the same
    # bytes for the same seed on every run
    return HearReport(out, len(heard), resumed, errors,
                      sum(c.audio_seconds for c in heard),
                      sum(done[_key(item)].get("decode_seconds", 0.0) for item in items),
                      time.perf_counter() - started)


def read_heard(path: str | Path) -> dict[str, str]:
    """The written command -> transcript pairs of a heard.jsonl (transcripts with no word
    left out)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as fault:
        raise DataError(f"{path}: cannot read ({fault.strerror or fault}); make it with "
                        f"'mmintent hear-train --data {path.parent}'") from None
    heard: dict[str, str] = {}
    for number, line in enumerate(lines, 1):
        try:
            item = json.loads(line)
            text, transcript = item["text"], item["heard"]
        except (ValueError, KeyError, TypeError) as fault:
            raise DataError(f"{path} line {number}: expected a JSON object with text and "
                            f"heard ({fault})") from None
        if not isinstance(text, str) or not isinstance(transcript, str):
            raise DataError(f"{path} line {number}: text and heard must be strings")
        if transcript.strip():
            heard[text] = transcript
    return heard
