"""Offline speech recognition: pocketsphinx with its US English acoustic model, decoding a
whole recording against the domain (or the general) language model.

Everything the decoder reads ships in the pocketsphinx wheel (the acoustic model, the CMU
dictionary, the general trigram) or was built by ``mmintent build-lm``: nothing is fetched.
pocketsphinx decodes on one core; one ``Recognizer`` holds one decoder and serialises the
recordings given to it from several threads.
"""

from __future__ import annotations

import hashlib
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mmintent.core.errors import ModelError
from mmintent.speech.audio import SAMPLE_RATE, Audio
from mmintent.speech.lm import LanguageModel


@dataclass(frozen=True)
class DecoderSettings:
    """The decoder's search settings (pocketsphinx's defaults unless measured better)."""

    language_weight: float = 6.5  # lw: how much the language model counts against acoustics
    word_insertion_penalty: float = 0.65  # wip
    beam: float = 1e-48  # the HMM state beam (pocketsphinx default)
    word_beam: float = 7e-29  # wbeam (pocketsphinx default)
    dither_lsb: float = 4.0  # seeded noise added to the samples, in 16-bit steps (0: none)


def dither(pcm: bytes, amplitude_lsb: float) -> bytes:
    """The samples plus triangular noise of +-``amplitude_lsb`` 16-bit steps, seeded by the
    samples themselves (the same recording always gets the same noise).

    Digital silence, the exact zeros between words that synthetic speech, noise gates and
    some capture drivers produce, has a log energy of minus infinity; the acoustic model never
    saw it in training, and the normalisation of the features derails on it (espeak-ng's
    male voices on 20 valid commands: 46 % WER without, 22 % at 1 step, 16 % at 4). Noise a
    few steps high is far below any microphone's own noise, so real recordings are not
    changed by it in any way that matters."""
    if amplitude_lsb <= 0 or not pcm:
        return pcm
    seed = int.from_bytes(hashlib.sha256(pcm).digest()[:8], "little")
    rng = np.random.default_rng(seed)
    values = np.frombuffer(pcm, dtype="<i2").astype(np.float64)
    noise = (rng.random(values.size) - rng.random(values.size)) * amplitude_lsb
    return np.clip(np.round(values + noise), -32768, 32767).astype("<i2").tobytes()


@dataclass(frozen=True)
class Transcript:
    """What the recogniser heard in one recording."""

    text: str  # lower-case words separated by spaces; empty when it heard no word
    audio_seconds: float  # the recording's length
    decode_seconds: float  # CPU time of the decoding thread

    @property
    def real_time_factor(self) -> float:
        return self.decode_seconds / self.audio_seconds if self.audio_seconds else 0.0


def resolve_language_model(spec: str | Path | None) -> LanguageModel:
    """``"general"`` (or None) for pocketsphinx's general model, else a language-model
    folder written by ``mmintent build-lm``."""
    if spec is None or str(spec) == "general":
        return LanguageModel.general()
    return LanguageModel.load(spec)


class Recognizer:
    """A pocketsphinx decoder loaded once: ``Recognizer(lm).transcribe(audio)``."""

    def __init__(self, language_model: LanguageModel,
                 settings: DecoderSettings = DecoderSettings()) -> None:
        try:
            from pocketsphinx import Decoder
        except ImportError:
            raise ModelError("speech recognition needs pocketsphinx: install "
                             "mmintent[speech] (pip install 'mmintent[speech]')") from None
        self.language_model = language_model
        self.settings = settings
        try:
            self._decoder = Decoder(
                lm=str(language_model.lm_path), dict=str(language_model.dict_path),
                samprate=SAMPLE_RATE, lw=settings.language_weight,
                wip=settings.word_insertion_penalty, beam=settings.beam,
                wbeam=settings.word_beam, loglevel="FATAL")
        except (RuntimeError, ValueError) as fault:
            raise ModelError(f"the {language_model.name} language model "
                             f"({Path(language_model.lm_path).parent}) cannot be loaded by "
                             f"pocketsphinx: {fault}") from None
        self._lock = threading.Lock()

    @property
    def name(self) -> str:
        return self.language_model.name

    def describe(self) -> dict:
        """The recogniser for /version and reports."""
        return {"engine": "pocketsphinx", "acoustic_model": "en-us",
                "language_model": self.language_model.name, "settings": asdict(self.settings)}

    def transcribe(self, audio: Audio) -> Transcript:
        """Decode the whole recording as one utterance."""
        if audio.sample_rate != SAMPLE_RATE:
            raise ValueError(f"the recogniser takes {SAMPLE_RATE} Hz audio, got "
                             f"{audio.sample_rate} Hz")
        with self._lock:
            started = time.thread_time()
            self._decoder.start_utt()
            pcm = dither(audio.pcm, self.settings.dither_lsb)
            self._decoder.process_raw(pcm, no_search=False, full_utt=True)
            self._decoder.end_utt()
            hypothesis = self._decoder.hyp()
            seconds = time.thread_time() - started
        text = " ".join(hypothesis.hypstr.split()) if hypothesis is not None else ""
        return Transcript(text=text, audio_seconds=audio.seconds, decode_seconds=seconds)
