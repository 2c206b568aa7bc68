"""``mmintent listen`` end to end: espeak-ng speaks a command, the real CLI hears it with the
real recogniser and a domain language model built from the train split, and the real trained
model gives the intent of the command's text. Bad audio exits 2 with one line."""

import json
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from service_model import ANGLED, FAR
from speech_model import needs_speech, speech_model_dir, spoken_wav

from mmintent.cli import main
from mmintent.models.classifier import IntentClassifier
from mmintent.serving.predict import interpret
from mmintent.serving.scene import parse_scene

pytestmark = needs_speech


def mmintent(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mmintent", *args], capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return speech_model_dir(tmp_path_factory)


@pytest.fixture(scope="module")
def book_wav(tmp_path_factory):
    return spoken_wav("Pick up the book.", tmp_path_factory.mktemp("wav") / "book.wav")


def test_listen_hears_the_command_and_plans_it(model_dir, book_wav, tmp_path):
    scene_file = tmp_path / "scene.json"
    scene_file.write_text(json.dumps(ANGLED))
    done = mmintent("listen", "--model", str(model_dir), "--wav", str(book_wav),
                    "--scene", str(scene_file))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "transcript: pick up the book"
    text_answer = interpret(IntentClassifier.load(model_dir), "pick up the book",
                            scene=parse_scene(ANGLED))
    assert text_answer.prediction.intent == "RotateAgent+PickUpObject"
    assert f"intent:     {text_answer.prediction.intent} " in done.stdout
    assert "RotateAgent(toward=Book, degrees=108)" in done.stdout
    assert "domain language model" in done.stdout


def listen(capsys, *args: str) -> tuple[int, str, str]:
    """``mmintent listen ARGS`` in this process (the same ``main`` as the command)."""
    code = main(["listen", *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_listen_json_is_the_parse_audio_shape(model_dir, book_wav, capsys):
    far = parse_scene(FAR)
    features = ",".join(f"{value:.6f}" for value in far.features())
    code, out, err = listen(capsys, "--model", str(model_dir), "--wav", str(book_wav),
                            "--features", features, "--json")
    assert code == 0, err
    answer = json.loads(out)
    assert answer["transcript"] == answer["text"] == "pick up the book"
    expected = interpret(IntentClassifier.load(model_dir), "pick up the book",
                         features=far.features()).to_dict()
    assert answer["intent"]["name"] == expected["intent"]["name"]
    assert answer["intent"]["confidence"] == pytest.approx(expected["intent"]["confidence"])
    assert answer["intent"]["name"] == "GoToLocation+PickUpObject"
    assert answer["actions"] == expected["actions"]
    assert answer["speech"]["language_model"] == "domain"
    assert 0 < answer["speech"]["audio_seconds"] < 5
    assert answer["speech"]["decode_seconds"] > 0


def _bad(path, body: bytes):
    path.write_bytes(body)
    return path


@pytest.mark.parametrize(("name", "make", "message"), [
    ("empty.wav", lambda: b"", "empty (0 bytes)"),
    ("text.wav", lambda: b"pick up the book", "not a WAV file"),
    ("rate.wav", lambda: None, "sampled at 22050 Hz, expected 16000 Hz"),
    ("stereo.wav", lambda: None, "2 channels (stereo), expected mono"),
    ("long.wav", lambda: None, "61.0 s long, at most 60 s"),
    ("large.wav", lambda: None, "bytes, at most 4194304"),
])
def test_bad_audio_exits_2_with_one_line(model_dir, tmp_path, capsys, name, make, message):
    def wav(rate=16000, channels=1, seconds=1.0):
        pcm = b"\x00\x01" * int(rate * channels * seconds)
        return struct.pack("<4sI4s4sIHHIIHH4sI", b"RIFF", 36 + len(pcm), b"WAVE", b"fmt ", 16,
                           1, channels, rate, rate * 2 * channels, 2 * channels, 16, b"data",
                           len(pcm)) + pcm

    bodies = {"rate.wav": wav(rate=22050), "stereo.wav": wav(channels=2),
              "long.wav": wav(seconds=61.0), "large.wav": wav(seconds=140.0)}
    path = _bad(tmp_path / name, bodies.get(name) if make() is None else make())
    code, out, err = listen(capsys, "--model", str(model_dir), "--wav", str(path),
                            "--features", "0.3,2,2,10")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"mmintent listen: error: audio file {path}: ")
    assert message in err


def test_silence_and_other_errors(model_dir, tmp_path, capsys):
    silence = tmp_path / "silence.wav"
    silence.write_bytes(struct.pack("<4sI4s4sIHHIIHH4sI", b"RIFF", 36 + 32000, b"WAVE",
                                    b"fmt ", 16, 1, 1, 16000, 32000, 2, 16, b"data", 32000)
                        + b"\x00" * 32000)
    code, _, err = listen(capsys, "--model", str(model_dir), "--wav", str(silence),
                          "--features", "0.3,2,2,10")
    assert code == 2 and "no words recognised" in err, err
    code, _, err = listen(capsys, "--model", str(model_dir), "--wav",
                          str(tmp_path / "none.wav"), "--features", "0.3,2,2,10")
    assert code == 2 and "file not found" in err
    code, _, err = listen(capsys, "--model", str(model_dir), "--wav", str(silence),
                          "--features", "0.3,2,2,10", "--lm", str(tmp_path / "no-lm"))
    assert code == 2 and "language model folder" in err and err.count("\n") == 1
    code, _, err = listen(capsys, "--model", str(model_dir), "--wav", str(silence),
                          "--features", "0.3,2,2")
    assert code == 2 and "features" in err


def test_mic_without_a_capture_device_says_so(model_dir, capsys):
    """This machine has no sound card: --mic must say so and name --wav, not crash. (On a
    machine with a microphone the same command records; that is not testable here.)"""
    from mmintent.speech.capture import CaptureError, record

    try:
        record(0.5)
    except CaptureError:
        pass
    else:
        pytest.skip("this machine has a microphone")
    code, _, err = listen(capsys, "--model", str(model_dir), "--mic", "--seconds", "1",
                          "--features", "0.3,2,2,10")
    assert code == 2 and err.count("\n") == 1
    assert "no microphone can be recorded from" in err and "--wav" in err


def test_listen_without_model_uses_the_bundled_model_and_language_model(book_wav, capsys):
    """Out of the box: the bundled DIET-M, and the bundled domain language model (not the
    general one, which writes several times more errors on these commands)."""
    scene = str(Path(__file__).resolve().parent.parent / "docs" / "examples" / "scene.json")
    code, out, err = listen(capsys, "--wav", str(book_wav), "--scene", scene, "--json")
    assert code == 0, err
    answer = json.loads(out)
    assert answer["transcript"] == "pick up the book"
    assert answer["speech"]["language_model"] == "domain"
    assert answer["intent"]["name"] == "RotateAgent+PickUpObject"
