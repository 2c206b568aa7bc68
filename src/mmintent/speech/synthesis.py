"""Spoken commands for tests and measurement: espeak-ng speaks, sox converts and degrades.

espeak-ng and sox are Debian packages (``apt-get install espeak-ng sox``), run as
subprocesses; nothing is downloaded. espeak-ng writes 22,050 Hz audio; sox resamples it to the
recogniser's 16 kHz, without dither (``-D``) and in its repeatable mode (``-R``), so that the
same text, voice and speed give the same samples on every run. The recording-like variants
(noise, slower speech, a room's reverberation, a quiet far-away speaker, a narrow-band
microphone) are made from the clean audio: noise with numpy from a seed, the others by sox's
deterministic effects.
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass

import numpy as np

from mmintent.core.errors import MmintentError
from mmintent.speech.audio import SAMPLE_RATE, Audio, parse_wav, wav_bytes

TIMEOUT_S = 120.0


class ToolMissing(MmintentError):
    """espeak-ng or sox is not installed."""


@dataclass(frozen=True)
class Voice:
    """An espeak-ng voice at one speaking rate."""

    name: str  # espeak-ng voice, e.g. "en-us+f3" (a language plus a variant)
    words_per_minute: int  # espeak-ng -s

    @property
    def label(self) -> str:
        return f"{self.name}@{self.words_per_minute}"


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise ToolMissing(f"{name} is not installed: it is a Debian package "
                          f"(apt-get install {name})")
    return path


def _run(command: list[str], stdin: bytes, what: str) -> bytes:
    try:
        done = subprocess.run(command, input=stdin, capture_output=True, timeout=TIMEOUT_S,
                              check=False)
    except subprocess.TimeoutExpired:
        raise MmintentError(f"{what} took over {TIMEOUT_S:g} s") from None
    if done.returncode != 0:
        message = done.stderr.decode("utf-8", "replace").strip().splitlines()
        raise MmintentError(f"{what} failed (exit {done.returncode}): "
                            f"{message[-1] if message else 'no message'}")
    return done.stdout


def sox(audio_wav: bytes, effects: list[str], what: str = "sox") -> bytes:
    """Run sox on WAV bytes with ``effects``, to 16 kHz mono 16-bit WAV bytes."""
    return _run([_tool("sox"), "-R", "-D", "-V1", "-t", "wav", "-", "-t", "wav", "-r",
                 str(SAMPLE_RATE), "-c", "1", "-b", "16", "-e", "signed-integer", "-",
                 *effects], audio_wav, what)


def speak(text: str, voice: Voice = Voice("en-us", 160)) -> Audio:
    """``text`` spoken by espeak-ng in ``voice``, as 16 kHz mono audio peaking at -3 dBFS."""
    if not text.strip():
        raise ValueError("nothing to speak: the text is empty")
    spoken = _run([_tool("espeak-ng"), "-v", voice.name, "-s", str(voice.words_per_minute),
                   "--stdout"], text.encode("utf-8"), f"espeak-ng ({voice.label})")
    converted = sox(spoken, ["gain", "-n", "-3"], f"sox (resampling {voice.label})")
    return parse_wav(converted, f"espeak-ng output ({voice.label})", max_seconds=float("inf"),
                     max_bytes=1 << 40)


def samples(audio: Audio) -> np.ndarray:
    """The recording as float64 samples in [-1, 1)."""
    return np.frombuffer(audio.pcm, dtype="<i2").astype(np.float64) / 32768.0


def from_samples(values: np.ndarray, sample_rate: int = SAMPLE_RATE) -> Audio:
    """Float samples (clipped to [-1, 1)) as 16-bit audio."""
    pcm = np.clip(np.round(values * 32768.0), -32768, 32767).astype("<i2").tobytes()
    return Audio(pcm, sample_rate)


def add_noise(audio: Audio, snr_db: float, seed: int) -> Audio:
    """The recording plus white Gaussian noise at ``snr_db`` below the speech's power
    (measured over the samples louder than -40 dBFS, i.e. the speech, not the pauses)."""
    speech = samples(audio)
    active = speech[np.abs(speech) > 0.01]
    power = float(np.mean(active ** 2)) if active.size else float(np.mean(speech ** 2))
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(speech.size) * np.sqrt(power / 10 ** (snr_db / 10))
    return from_samples(speech + noise, audio.sample_rate)


# The recording-like variants: name -> (description, how it is made)
VARIANTS = {
    "noise-20db": "white noise at 20 dB SNR (a quiet room with a fan)",
    "noise-10db": "white noise at 10 dB SNR (a loud room)",
    "slower": "speech slowed to 0.8x tempo, pitch kept (sox tempo -s 0.8)",
    "reverb": "a small room's reverberation (sox reverb 40 50 60)",
    "far-quiet": "20 dB quieter, as from across the room (sox gain -20)",
    "narrowband": "a 300-3400 Hz microphone band (sox sinc 300-3400)",
}
_SOX_VARIANTS = {
    "slower": ["tempo", "-s", "0.8"],
    "reverb": ["reverb", "40", "50", "60", "gain", "-n", "-3"],
    "far-quiet": ["gain", "-20"],
    "narrowband": ["sinc", "300-3400"],
}


def degrade(audio: Audio, variant: str, seed: int) -> Audio:
    """The recording-like ``variant`` (a key of VARIANTS) of a clean recording."""
    if variant == "noise-20db":
        return add_noise(audio, 20.0, seed)
    if variant == "noise-10db":
        return add_noise(audio, 10.0, seed)
    if variant not in _SOX_VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; known: {', '.join(VARIANTS)}")
    converted = sox(wav_bytes(audio.pcm, audio.sample_rate), _SOX_VARIANTS[variant],
                    f"sox ({variant})")
    return parse_wav(converted, f"sox output ({variant})", max_seconds=float("inf"),
                     max_bytes=1 << 40)
