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
from mmintent.speech.frontend import LEVEL_FRAME, frame_powers, normalise_level, reduce_noise
from mmintent.speech.lm import LanguageModel


@dataclass(frozen=True)
class DecoderSettings:
    """The decoder's search settings: pocketsphinx's defaults except where the valid split's
    audio measured better (``docs/speech.md``, "The recogniser")."""

    language_weight: float = 6.5  # lw: the language model against the acoustics, first pass
    fwdflat_language_weight: float = 8.5  # fwdflatlw: the same in the second (flat) pass
    bestpath_language_weight: float = 9.5  # bestpathlw: the same in the lattice's best path
    word_insertion_penalty: float = 0.65  # wip
    beam: float = 1e-48  # the HMM state beam (pocketsphinx default)
    word_beam: float = 7e-29  # wbeam (pocketsphinx default)
    # topn: Gaussians scored per codebook and frame (pocketsphinx's default is 4; 8 measured
    # better on the valid split's audio for a quarter more time: docs/speech.md)
    top_gaussians: int = 8
    # triangular noise of +-128 16-bit steps (RMS 52: -56 dBFS) for a recording quieter than
    # that in its quietest moments (0: none): see ``raise_noise_floor``
    noise_lsb: float = 128.0
    # vocal tract length normalisation: the frequency warps (pocketsphinx's inverse_linear
    # warp_params) each recording is decoded with; the best-scoring hypothesis is kept.
    # (1.0,): no warping, one decoding. See ``Recognizer.transcribe``.
    warps: tuple[float, ...] = (0.88, 1.0, 1.12)
    # the front end (``mmintent.speech.frontend``): a quiet recording's loud frames brought up
    # to this level in dBFS (0: left as it is), and spectral subtraction of this many times
    # the steady noise's power (0: none) where the estimated SNR is below denoise_max_snr_db;
    # chosen on the valid split's recording-like variants (``docs/speech.md``)
    level_dbfs: float = -20.0
    denoise: float = 2.0
    denoise_max_snr_db: float = 25.0

    def decoder_options(self) -> dict[str, float | int]:
        """The settings as pocketsphinx's options."""
        return {"lw": self.language_weight, "fwdflatlw": self.fwdflat_language_weight,
                "bestpathlw": self.bestpath_language_weight,
                "wip": self.word_insertion_penalty, "beam": self.beam,
                "wbeam": self.word_beam, "topn": self.top_gaussians}


FLOOR_PERCENTILE = 5  # a recording's noise floor: the RMS of its quietest 5 % of frames


def raise_noise_floor(pcm: bytes, noise_lsb: float) -> bytes:
    """The samples, with seeded triangular noise of +-``noise_lsb`` 16-bit steps (RMS
    ``noise_lsb / sqrt(6)``) added when the recording's own noise floor (the RMS of its
    quietest 5 % of 25 ms frames) is below that RMS; a recording already that noisy is
    returned unchanged. The noise is seeded by the
    samples themselves: the same recording always gets the same.

    The acoustic model was trained on recordings made with microphones, whose quietest
    moments still hold the room's and the microphone's own noise. Digital silence (the exact
    zeros between words that synthetic speech, noise gates and some capture drivers produce)
    has a log energy of minus infinity, and near-silence far below any room's noise is as
    foreign to the model. On 150 commands of the valid split's espeak-ng audio, the domain
    model's WER was 10.9 % with noise of +-4 steps, 9.7 % with +-16, 8.5 % with +-64, 8.1 %
    with +-128 (RMS 52, -56 dBFS: a quiet room) and 7.9 % with +-256. A recording whose
    floor is already at RMS 52, as nearly every microphone recording is, is left as it was."""
    if noise_lsb <= 0 or not pcm:
        return pcm
    values = np.frombuffer(pcm, dtype="<i2").astype(np.float64)
    floor = float(np.percentile(np.sqrt(frame_powers(values, LEVEL_FRAME)), FLOOR_PERCENTILE))
    if floor >= noise_lsb / np.sqrt(6.0):  # triangular noise on [-a, a] has RMS a / sqrt(6)
        return pcm
    seed = int.from_bytes(hashlib.sha256(pcm).digest()[:8], "little")
    rng = np.random.default_rng(seed)
    noise = (rng.random(values.size) - rng.random(values.size)) * noise_lsb
    return np.clip(np.round(values + noise), -32768, 32767).astype("<i2").tobytes()


def front_end(pcm: bytes, settings: DecoderSettings) -> bytes:
    """The samples after the front end's level and noise settings (unchanged with both off,
    or where neither applies)."""
    if not pcm or (settings.level_dbfs == 0.0 and settings.denoise <= 0.0):
        return pcm
    values = np.frombuffer(pcm, dtype="<i2").astype(np.float64)
    changed = values
    if settings.denoise > 0.0:
        changed = reduce_noise(changed, settings.denoise, settings.denoise_max_snr_db)
    if settings.level_dbfs != 0.0:
        changed = normalise_level(changed, settings.level_dbfs)
    if changed is values:
        return pcm
    return np.clip(np.round(changed), -32768, 32767).astype("<i2").tobytes()


@dataclass(frozen=True)
class Transcript:
    """What the recogniser heard in one recording."""

    text: str  # lower-case words separated by spaces; empty when it heard no word
    audio_seconds: float  # the recording's length
    decode_seconds: float  # CPU time of the decoding thread
    warp: float = 1.0  # the frequency warp whose hypothesis was kept
    # what the other warps heard, where it differs from ``text``: distinct, best-scoring
    # first (none with one warp, or where every warp heard the same)
    alternatives: tuple[str, ...] = ()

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
        if not settings.warps or not all(0.5 <= w <= 1.5 for w in settings.warps):
            raise ModelError(f"warps must be one or more frequency warps in [0.5, 1.5], got "
                             f"{settings.warps!r}")
        self.language_model = language_model
        self.settings = settings
        try:
            self._decoders = [Decoder(
                lm=str(language_model.lm_path), dict=str(language_model.dict_path),
                samprate=SAMPLE_RATE, loglevel="FATAL", **settings.decoder_options(),
                **({} if warp == 1.0 else {"warp_type": "inverse_linear",
                                           "warp_params": f"{warp}"}))
                for warp in settings.warps]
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
        """Decode the whole recording as one utterance, once per frequency warp, and keep
        the hypothesis of the highest score (the acoustic and language model's joint log
        likelihood): a maximum-likelihood choice of the speaker's vocal tract length, made
        for each recording, so it needs no enrolment and no speaker's identity. What the
        other warps heard, where it differs, is kept as the transcript's ``alternatives``:
        readings of the same sound that a listener may check the answer against
        (``mmintent.speech.listen.hearing_doubt``)."""
        if audio.sample_rate != SAMPLE_RATE:
            raise ValueError(f"the recogniser takes {SAMPLE_RATE} Hz audio, got "
                             f"{audio.sample_rate} Hz")
        with self._lock:
            started = time.thread_time()
            pcm = raise_noise_floor(front_end(audio.pcm, self.settings),
                                    self.settings.noise_lsb)
            heard = []  # (score, text, warp) of each warp's hypothesis
            for decoder, warp in zip(self._decoders, self.settings.warps):
                # the feature extraction keeps state from the recording before (its noise
                # estimate, its cepstral mean): reset, so that a recording's transcript never
                # depends on what was decoded before it
                decoder.reinit_feat()
                decoder.start_utt()
                decoder.process_raw(pcm, no_search=False, full_utt=True)
                decoder.end_utt()
                hypothesis = decoder.hyp()
                if hypothesis is not None:
                    heard.append((hypothesis.score, " ".join(hypothesis.hypstr.split()), warp))
            seconds = time.thread_time() - started
        heard.sort(key=lambda reading: -reading[0])  # best first; a tie keeps the warps' order
        text, warp = (heard[0][1], heard[0][2]) if heard else ("", 1.0)
        alternatives = tuple(dict.fromkeys(t for _, t, _ in heard[1:] if t and t != text))
        return Transcript(text=text, audio_seconds=audio.seconds, decode_seconds=seconds,
                          warp=warp, alternatives=alternatives)
