"""Recording a command from a microphone: ``--mic [--seconds N]``.

Capture goes through PortAudio (the ``sounddevice`` package, which pocketsphinx already
depends on) or, without it, ALSA's ``arecord``. Where neither can reach a capture device (a
server, a container, a machine without a sound card) the error says so and names the way
round it: record a WAV elsewhere and pass ``--wav``.
"""

from __future__ import annotations

import shutil
import subprocess

from mmintent.core.errors import MmintentError
from mmintent.speech.audio import SAMPLE_RATE, Audio, parse_wav

MAX_SECONDS = 60.0


class CaptureError(MmintentError):
    """No microphone could be recorded from."""


def _sounddevice(seconds: float) -> Audio:
    import sounddevice  # raises OSError when the PortAudio library is missing

    try:
        sounddevice.check_input_settings(samplerate=SAMPLE_RATE, channels=1, dtype="int16")
    except Exception as fault:  # PortAudioError, ValueError: no usable input device
        raise CaptureError(f"no usable capture device ({fault})") from None
    frames = sounddevice.rec(int(seconds * SAMPLE_RATE), samplerate=SAMPLE_RATE, channels=1,
                             dtype="int16", blocking=True)
    return Audio(frames.tobytes(), SAMPLE_RATE)


def _arecord(path: str, seconds: float) -> Audio:
    done = subprocess.run(
        [path, "-q", "-f", "S16_LE", "-r", str(SAMPLE_RATE), "-c", "1", "-t", "wav",
         "-d", str(max(1, round(seconds)))], capture_output=True, timeout=seconds + 30)
    if done.returncode != 0:
        reason = done.stderr.decode("utf-8", "replace").strip().splitlines()
        raise CaptureError(f"arecord could not record ({reason[-1] if reason else 'no message'})")
    return parse_wav(done.stdout, "the microphone recording", max_seconds=MAX_SECONDS + 1)


def record(seconds: float) -> Audio:
    """``seconds`` of 16 kHz mono audio from the default microphone."""
    if not 0 < seconds <= MAX_SECONDS:
        raise CaptureError(f"--seconds must be in (0, {MAX_SECONDS:g}], got {seconds:g}")
    reasons = []
    try:
        return _sounddevice(seconds)
    except OSError as fault:
        reasons.append(f"PortAudio: {fault}")
    except ImportError:
        reasons.append("PortAudio: the sounddevice package is not installed")
    except CaptureError as fault:
        reasons.append(f"PortAudio: {fault}")
    arecord = shutil.which("arecord")
    if arecord is None:
        reasons.append("arecord: not installed")
    else:
        try:
            return _arecord(arecord, seconds)
        except CaptureError as fault:
            reasons.append(str(fault))
    raise CaptureError("--mic: no microphone can be recorded from on this machine ("
                       + "; ".join(reasons) + "); record a 16 kHz mono WAV elsewhere and "
                       "pass it with --wav FILE")
