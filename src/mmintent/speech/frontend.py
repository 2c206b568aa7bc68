"""What the recogniser does to a recording before decoding it: bring a quiet speaker up to a
working level, and take a steady background noise (a fan, a hum, a microphone's hiss) out.

Both are for recordings unlike the acoustic model's training data, and both leave the usual
recording as it is:

- ``normalise_level``: a speaker across the room reaches the microphone 20 dB down; the
  decoder's cepstral mean normalisation removes a constant gain, but the noise floor that
  ``raise_noise_floor`` adds (a quiet room's) is then as loud, relative to the speech, as a
  noisy room's. The loud frames are scaled up to ``target_dbfs`` (never down; a recording
  already there is unchanged).
- ``reduce_noise``: spectral subtraction (Boll 1979) of the noise's average power spectrum,
  estimated from the recording's quietest frames, with a spectral floor so that no bin goes
  to zero (which sounds as "musical noise" and looks to the acoustic model like silence),
  applied only where the recording's estimated signal-to-noise ratio is below
  ``max_snr_db``: synthetic speech between digital silences and ordinary close-talk
  recordings are left untouched.
"""

from __future__ import annotations

import numpy as np

LEVEL_FRAME = 400  # 25 ms at 16 kHz: the frames whose RMS measure a recording's level
FRAME = 512  # 32 ms at 16 kHz: the analysis window of the noise reduction
HOP = 128  # 8 ms: four windows overlap at every sample
QUIET_SHARE = 0.1  # the noise's spectrum: the mean over the quietest 10 % of windows
LOUD_PERCENTILE = 95  # the speech's level: the 95th percentile of the windows' power
SPECTRAL_FLOOR = 0.05  # no bin's power is scaled below 5 % of what it was (-13 dB)


def frame_powers(values: np.ndarray, size: int) -> np.ndarray:
    """The mean square of each whole frame of ``size`` samples (of all the samples, for a
    recording shorter than one frame)."""
    frames = values[: values.size // size * size].reshape(-1, size)
    if not len(frames):
        frames = values.reshape(1, -1)
    return (frames ** 2).mean(axis=1)


def normalise_level(values: np.ndarray, target_dbfs: float) -> np.ndarray:
    """``values`` (float samples in 16-bit units) scaled up so that their loud 25 ms frames
    (the 95th percentile of the frames' RMS) are at ``target_dbfs``; never scaled down, and
    no sample beyond 16 bits."""
    if not values.size:
        return values
    loud = float(np.sqrt(np.percentile(frame_powers(values, LEVEL_FRAME), LOUD_PERCENTILE)))
    target = 32768.0 * 10.0 ** (target_dbfs / 20.0)
    if loud <= 0.0 or loud >= target:
        return values
    peak = float(np.abs(values).max())
    gain = min(target / loud, 32767.0 / peak)
    return values * gain if gain > 1.0 else values


def estimated_snr_db(values: np.ndarray) -> float:
    """The recording's signal-to-noise ratio in dB: its loud windows' power over its quietest
    ones' (inf for a recording with digital silence)."""
    powers = np.sort(frame_powers(values, FRAME))
    quiet = powers[: max(1, int(len(powers) * QUIET_SHARE))].mean()
    loud = np.percentile(powers, LOUD_PERCENTILE)
    if quiet <= 0.0:
        return float("inf")
    return float(10.0 * np.log10(max(loud, 1e-12) / quiet))


def reduce_noise(values: np.ndarray, strength: float, max_snr_db: float) -> np.ndarray:
    """``values`` with ``strength`` times the noise's power spectrum subtracted (0: unchanged),
    when their estimated SNR is below ``max_snr_db``; the same length, deterministic."""
    if strength <= 0.0 or values.size < 4 * FRAME or estimated_snr_db(values) >= max_snr_db:
        return values
    window = np.sqrt(np.hanning(FRAME + 1)[:-1])  # sqrt-Hann: analysis and synthesis
    padded = np.concatenate([np.zeros(FRAME), values, np.zeros(FRAME + HOP)])
    count = (padded.size - FRAME) // HOP + 1
    index = np.arange(FRAME)[None, :] + HOP * np.arange(count)[:, None]
    spectra = np.fft.rfft(padded[index] * window, axis=1)  # (W, F)
    power = np.abs(spectra) ** 2
    energy = power.sum(axis=1)
    quiet = np.argsort(energy, kind="stable")[: max(1, int(count * QUIET_SHARE))]
    noise = power[quiet].mean(axis=0)  # (F,)
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.sqrt(np.clip(1.0 - strength * noise / power, SPECTRAL_FLOOR, 1.0))
    gain = np.nan_to_num(gain, nan=1.0)
    frames = np.fft.irfft(spectra * gain, n=FRAME, axis=1) * window
    out = np.zeros(padded.size)
    np.add.at(out, index, frames)
    norm = np.zeros(padded.size)
    np.add.at(norm, index, np.broadcast_to(window ** 2, frames.shape))
    out = out / np.where(norm > 1e-8, norm, 1.0)
    return out[FRAME:FRAME + values.size]
