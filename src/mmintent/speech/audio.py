"""Reading a recording: a 16 kHz, mono, 16-bit PCM WAV, checked before it reaches the recogniser.

The acoustic model that pocketsphinx ships was trained on 16 kHz speech, so other rates are
refused rather than resampled behind the caller's back (resampling belongs to the capture
side, where the original is; the message says how: ``sox in.wav -r 16000 -c 1 -b 16
out.wav``). The RIFF chunks are read here, not by the standard library's ``wave``, so that
every fault gets its own message: not a WAV (and what it looks like instead), compressed,
stereo, another rate or sample width, truncated, empty, too long, too large.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from mmintent.core.errors import DataError

SAMPLE_RATE = 16_000  # Hz, what the acoustic model was trained on
SAMPLE_BYTES = 2  # 16-bit signed little-endian PCM
DEFAULT_MAX_SECONDS = 60.0  # a command is a few seconds; the longest in the data about 45 s
DEFAULT_MAX_BYTES = 4 * 1024 * 1024  # about 130 s of 16 kHz 16-bit mono: room for metadata chunks
CONVERT_HINT = "convert it with `sox IN -r 16000 -c 1 -b 16 OUT.wav`"
_PCM, _EXTENSIBLE = 0x0001, 0xFFFE
_STREAMED = 0x7FFF0000  # data sizes from here up are placeholders (sox: 0x7FFFF000, others ~0)
_PCM_SUBFORMAT = bytes.fromhex("0100000000001000800000aa00389b71")  # KSDATAFORMAT_SUBTYPE_PCM
_OTHER_FORMATS = ((b"ID3", "an MP3 file"), (b"\xff\xfb", "an MP3 file"), (b"fLaC", "a FLAC file"),
                  (b"OggS", "an Ogg file"), (b"RIFX", "a big-endian RIFF file"),
                  (b"{", "JSON text"), (b"--", "a multipart body"))


class AudioError(DataError):
    """A recording that is not a usable 16 kHz mono 16-bit PCM WAV. ``kind`` says which way:
    "too_large" (bytes over the limit), "format" (not a WAV, or not 16 kHz mono 16-bit
    PCM), "content" (a valid WAV that is empty or too long)."""

    def __init__(self, message: str, kind: str = "format") -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Audio:
    """A mono 16-bit recording."""

    pcm: bytes  # little-endian int16 samples
    sample_rate: int  # Hz

    @property
    def samples(self) -> int:
        return len(self.pcm) // SAMPLE_BYTES

    @property
    def seconds(self) -> float:
        return self.samples / self.sample_rate


def _looks_like(data: bytes) -> str:
    for magic, name in _OTHER_FORMATS:
        if data.startswith(magic):
            return f" (it looks like {name})"
    return ""


def _chunks(data: bytes, source: str):
    """(chunk id, payload) of each RIFF chunk after the WAVE header."""
    offset = 12
    while offset + 8 <= len(data):
        chunk_id, size = struct.unpack_from("<4sI", data, offset)
        body = offset + 8
        if chunk_id == b"data" and (size == 0 or size >= _STREAMED):
            size = len(data) - body  # written to a pipe, before its length was known: the rest
        if body + size > len(data):
            raise AudioError(f"{source}: truncated WAV: the {chunk_id.decode('latin-1')!r} "
                             f"chunk declares {size} bytes, {len(data) - body} are present")
        yield chunk_id, data[body:body + size]
        offset = body + size + (size & 1)  # chunks are padded to an even length


def parse_wav(data: bytes, source: str = "the audio",
              max_seconds: float = DEFAULT_MAX_SECONDS,
              max_bytes: int = DEFAULT_MAX_BYTES) -> Audio:
    """The samples of a WAV file's bytes, or AudioError naming ``source`` and the fault."""
    if len(data) > max_bytes:
        raise AudioError(f"{source}: {len(data)} bytes, at most {max_bytes} are accepted",
                         "too_large")
    if not data:
        raise AudioError(f"{source}: empty (0 bytes), expected a 16 kHz mono 16-bit WAV",
                         "content")
    if len(data) < 12 or data[:4] != b"RIFF" or data[8:12] != b"WAVE":
        raise AudioError(f"{source}: not a WAV file (no RIFF/WAVE header){_looks_like(data)}; "
                         f"expected a 16 kHz mono 16-bit PCM WAV")
    fmt = samples = None
    for chunk_id, payload in _chunks(data, source):
        if chunk_id == b"fmt " and fmt is None:
            fmt = payload
        elif chunk_id == b"data" and samples is None:
            samples = payload
    if fmt is None or len(fmt) < 16:
        raise AudioError(f"{source}: damaged WAV: no complete 'fmt ' chunk")
    if samples is None:
        raise AudioError(f"{source}: damaged WAV: no 'data' chunk")
    tag, channels, rate, _, _, bits = struct.unpack_from("<HHIIHH", fmt)
    if tag == _EXTENSIBLE and len(fmt) >= 40 and fmt[24:40] == _PCM_SUBFORMAT:
        tag = _PCM
    if tag != _PCM:
        raise AudioError(f"{source}: WAV encoding {tag:#06x} is not PCM (compressed or "
                         f"floating point); expected 16-bit PCM: {CONVERT_HINT}")
    if channels != 1:
        kind = "stereo" if channels == 2 else f"{channels} channels"
        raise AudioError(f"{source}: {channels} channels ({kind}), expected mono: "
                         f"{CONVERT_HINT}")
    if rate != SAMPLE_RATE:
        raise AudioError(f"{source}: sampled at {rate} Hz, expected {SAMPLE_RATE} Hz: "
                         f"{CONVERT_HINT}")
    if bits != 8 * SAMPLE_BYTES:
        raise AudioError(f"{source}: {bits}-bit samples, expected 16-bit: {CONVERT_HINT}")
    samples = samples[: len(samples) - len(samples) % SAMPLE_BYTES]
    if not samples:
        raise AudioError(f"{source}: no audio samples (the WAV is empty)", "content")
    audio = Audio(samples, rate)
    if audio.seconds > max_seconds:
        raise AudioError(f"{source}: {audio.seconds:.1f} s long, at most {max_seconds:g} s "
                         f"are accepted", "content")
    return audio


def read_wav(path: str | Path, max_seconds: float = DEFAULT_MAX_SECONDS,
             max_bytes: int = DEFAULT_MAX_BYTES) -> Audio:
    """The recording in the WAV file at ``path`` (see ``parse_wav``)."""
    path = Path(path)
    source = f"audio file {path}"
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise AudioError(f"{source}: {size} bytes, at most {max_bytes} are accepted",
                             "too_large")
        data = path.read_bytes()
    except FileNotFoundError:
        raise AudioError(f"{source}: file not found") from None
    except IsADirectoryError:
        raise AudioError(f"{source}: is a directory, expected a WAV file") from None
    except OSError as fault:
        raise AudioError(f"{source}: cannot read file ({fault.strerror or fault})") from None
    return parse_wav(data, source, max_seconds=max_seconds, max_bytes=max_bytes)


def wav_bytes(pcm: bytes, sample_rate: int = SAMPLE_RATE) -> bytes:
    """A mono 16-bit PCM WAV file of these samples."""
    header = struct.pack("<4sI4s4sIHHIIHH4sI", b"RIFF", 36 + len(pcm), b"WAVE", b"fmt ", 16,
                         _PCM, 1, sample_rate, sample_rate * SAMPLE_BYTES, SAMPLE_BYTES,
                         8 * SAMPLE_BYTES, b"data", len(pcm))
    return header + pcm
