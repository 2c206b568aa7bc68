"""The audio test set: commands of a data split spoken by espeak-ng, plus recording-like
variants, as WAV files and a manifest.

The commands are the split's distinct texts ranked by a hash of (seed, text), so the choice
depends on neither the file's row order nor anything but the seed; each gets one voice and
speaking rate by the same hash. The first ``variants`` of them are also written degraded
(``mmintent.speech.synthesis.VARIANTS``, in turn). The manifest (``manifest.jsonl``, one
recording a line) keeps the written text, its spoken form (the WER reference), the voice,
the variant and the ids of every row of the split with that text, so a benchmark can score
the intent of each row in its own scene. ``testset.json`` records how it was made. Audio is
generated, never committed.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from mmintent.core.errors import DataError
from mmintent.speech.audio import wav_bytes
from mmintent.speech.synthesis import VARIANTS, Voice, degrade, speak
from mmintent.speech.text import spoken_form

MANIFEST, META = "manifest.jsonl", "testset.json"
# US English voices (the acoustic model is US English), male and female, at three rates
VOICES = ("en-us", "en-us+m1", "en-us+f1", "en-us+f2", "en-us+klatt")
RATES = (130, 155, 180)  # words per minute (espeak-ng's default is 175)


@dataclass(frozen=True)
class Recording:
    """One line of the manifest."""

    id: str  # "c0001" clean, "c0001-noise-10db" a variant of it
    file: str  # the WAV file, relative to the test set's folder
    text: str  # the command as written in the data
    reference: str  # its spoken form: what a perfect transcript is
    voice: str  # espeak-ng voice
    words_per_minute: int
    variant: str  # "clean" or a key of VARIANTS
    seconds: float
    row_ids: tuple[str, ...]  # the rows of the split with this text


def _rank(seed: int, text: str) -> str:
    return hashlib.sha256(f"{seed}\0{text}".encode()).hexdigest()


def _tool_version(command: list[str]) -> str:
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=30)
        return (done.stdout or done.stderr).strip().splitlines()[0]
    except (OSError, subprocess.TimeoutExpired, IndexError):
        return "unknown"


def build_audio_testset(
    data_file: str | Path,
    out_dir: str | Path,
    commands: int = 500,
    variants: int = 60,
    seed: int = 0,
    voices: Sequence[str] = VOICES,
    rates: Sequence[int] = RATES,
    progress: bool = False,
) -> list[Recording]:
    """Speak ``commands`` distinct commands of ``data_file`` into ``out_dir``/wav and write the
    manifest; returns the recordings (clean first, then the variants)."""
    import pandas as pd

    data_file, out_dir = Path(data_file), Path(out_dir)
    try:
        frame = pd.read_parquet(data_file, columns=["id", "text"])
    except (OSError, ValueError, KeyError) as fault:
        raise DataError(f"{data_file}: cannot read the id and text columns ({fault})") from None
    rows: dict[str, list[str]] = {}
    for row_id, text in zip(frame["id"], frame["text"]):
        if spoken_form(text):
            rows.setdefault(text, []).append(str(row_id))
    if len(rows) < commands:
        raise DataError(f"{data_file}: {len(rows)} distinct commands, {commands} were asked for")
    if not 0 <= variants <= commands:
        raise DataError(f"variants must be in 0..{commands}, got {variants}")
    chosen = sorted(rows, key=lambda text: _rank(seed, text))[:commands]
    (out_dir / "wav").mkdir(parents=True, exist_ok=True)
    kinds = list(VARIANTS)
    recordings: list[Recording] = []
    clean_audio = {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=commands + variants, desc="speaking", unit="rec")
    for index, text in enumerate(chosen):
        digest = int(_rank(seed, text)[:16], 16)
        voice = Voice(voices[digest % len(voices)], rates[(digest // len(voices)) % len(rates)])
        audio = speak(text, voice)
        name = f"c{index + 1:04d}"
        (out_dir / "wav" / f"{name}.wav").write_bytes(wav_bytes(audio.pcm))
        clean_audio[name] = audio
        recordings.append(Recording(name, f"wav/{name}.wav", text, spoken_form(text),
                                    voice.name, voice.words_per_minute, "clean",
                                    round(audio.seconds, 3), tuple(rows[text])))
        if bar is not None:
            bar.update()
    for index in range(variants):
        base = recordings[index]
        kind = kinds[index % len(kinds)]
        audio = degrade(clean_audio[base.id], kind, seed=digest_seed(seed, base.text, kind))
        name = f"{base.id}-{kind}"
        (out_dir / "wav" / f"{name}.wav").write_bytes(wav_bytes(audio.pcm))
        recordings.append(Recording(name, f"wav/{name}.wav", base.text, base.reference,
                                    base.voice, base.words_per_minute, kind,
                                    round(audio.seconds, 3), base.row_ids))
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    with (out_dir / MANIFEST).open("w", encoding="utf-8") as sink:
        for recording in recordings:
            sink.write(json.dumps(asdict(recording)) + "\n")
    meta = {
        "source": {"file": data_file.name,
                   "sha256": hashlib.sha256(data_file.read_bytes()).hexdigest()},
        "seed": seed, "commands": commands, "variants": variants,
        "voices": list(voices), "words_per_minute": list(rates),
        "variant_kinds": VARIANTS,
        "audio_seconds": round(sum(r.seconds for r in recordings), 1),
        "tools": {"espeak-ng": _tool_version(["espeak-ng", "--version"]),
                  "sox": _tool_version(["sox", "--version"])},
    }
    (out_dir / META).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return recordings


def digest_seed(seed: int, text: str, kind: str) -> int:
    """The noise seed of one variant: from the seed, the text and the variant's name."""
    return int(_rank(seed, f"{text}\0{kind}")[:16], 16)


def read_manifest(folder: str | Path) -> list[Recording]:
    """The recordings of a test set folder."""
    path = Path(folder) / MANIFEST
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as fault:
        raise DataError(f"audio test set {path}: cannot read ({fault.strerror or fault}); "
                        f"build it with benchmarks/bench_speech.py --build") from None
    recordings = []
    for number, line in enumerate(lines, 1):
        try:
            item = json.loads(line)
            item["row_ids"] = tuple(item["row_ids"])
            recordings.append(Recording(**item))
        except (ValueError, TypeError, KeyError) as fault:
            raise DataError(f"{path} line {number}: not a recording ({fault})") from None
    return recordings
