"""Reading recordings: every kind of bad WAV gets its own message."""

import struct

import pytest

from mmintent.speech.audio import Audio, AudioError, parse_wav, read_wav, wav_bytes


def wav(rate=16000, channels=1, bits=16, tag=1, frames=1600, data_size=None) -> bytes:
    block = channels * bits // 8
    pcm = b"\x01\x00" * (frames * block // 2)
    size = len(pcm) if data_size is None else data_size
    return struct.pack("<4sI4s4sIHHIIHH4sI", b"RIFF", 36 + len(pcm), b"WAVE", b"fmt ", 16,
                       tag, channels, rate, rate * block, block, bits, b"data", size) + pcm


def test_a_good_wav_reads():
    audio = parse_wav(wav(frames=8000))
    assert audio.sample_rate == 16000 and audio.samples == 8000
    assert audio.seconds == pytest.approx(0.5)
    assert parse_wav(wav_bytes(audio.pcm)) == audio


def test_a_streamed_wav_reads_to_its_end():
    # sox writing to a pipe puts a placeholder where the data size goes
    assert parse_wav(wav(frames=800, data_size=0x7FFFF000)).samples == 800


def test_extra_chunks_are_skipped():
    good = wav(frames=100)
    listed = good[:36] + b"LIST" + struct.pack("<I", 3) + b"abc\x00" + good[36:]
    assert parse_wav(listed).samples == 100


@pytest.mark.parametrize(("body", "kind", "message"), [
    (b"", "content", "empty"),
    (b"hello, I am text", "format", "not a WAV file"),
    (b'{"text": "pick up the book"}', "format", "looks like JSON"),
    (b"ID3\x03\x00" + b"\x00" * 40, "format", "looks like an MP3"),
    (wav(rate=22050), "format", "sampled at 22050 Hz, expected 16000 Hz"),
    (wav(rate=8000), "format", "8000 Hz"),
    (wav(channels=2), "format", "2 channels \\(stereo\\), expected mono"),
    (wav(bits=8), "format", "8-bit samples, expected 16-bit"),
    (wav(tag=3, bits=32), "format", "not PCM"),
    (wav(frames=0), "content", "no audio samples"),
    (wav(frames=1600, data_size=99999), "format", "truncated"),
    (wav()[:30], "format", "truncated WAV: the 'fmt ' chunk declares 16 bytes, 10 are"),
    (b"RIFF\x10\x00\x00\x00WAVEdata\x02\x00\x00\x00\x01\x00", "format",
     "no complete 'fmt ' chunk"),
    (wav(frames=16000 * 3), "content", "3.0 s long, at most 2 s"),
    (wav(frames=16000), "too_large", "bytes, at most 30000"),
])
def test_bad_audio_is_refused_clearly(body, kind, message):
    max_bytes = 30000 if len(body) == 32044 else 10**7
    with pytest.raises(AudioError, match=message) as caught:
        parse_wav(body, "the upload", max_seconds=2.0, max_bytes=max_bytes)
    assert caught.value.kind == kind
    assert str(caught.value).startswith("the upload: ")


def test_files(tmp_path):
    with pytest.raises(AudioError, match=r"audio file .*nothing.wav: file not found"):
        read_wav(tmp_path / "nothing.wav")
    with pytest.raises(AudioError, match="is a directory"):
        read_wav(tmp_path)
    (tmp_path / "big.wav").write_bytes(wav(frames=16000))
    with pytest.raises(AudioError, match="bytes, at most 1000"):
        read_wav(tmp_path / "big.wav", max_bytes=1000)
    assert read_wav(tmp_path / "big.wav") == Audio(wav(frames=16000)[44:], 16000)
