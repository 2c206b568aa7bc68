"""Asking again where a recording can be heard otherwise (``mmintent.speech.listen``'s
``hearing_doubt``): the rule on real answers of a real model; the recogniser's other readings
of real espeak-ng audio; and the rule as ``POST /parse/audio`` (a real server) and
``mmintent listen`` apply it to them."""

import json
from pathlib import Path

import httpx
import pytest
from service_model import running_server
from speech_model import needs_speech, speech_model_dir

from mmintent.cli import main
from mmintent.models.classifier import IntentClassifier
from mmintent.serving.predict import interpret
from mmintent.speech.audio import wav_bytes
from mmintent.speech.synthesis import Voice, add_noise, speak

DOCS = Path(__file__).resolve().parents[1] / "docs"
FEATURES = [0.3, 2.0, 2.0, 10.0]
# commands of the synthetic dataset's kinds, said by two voices, clean and in noise: some of
# them the recogniser's warps hear alike, some otherwise
COMMANDS = ("Pick up the book.", "Pick up the book and put it on the table.",
            "Walk to the table.")
VOICES = ("en-us", "en-us+f1")
SNRS = (None, 10.0)


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return speech_model_dir(tmp_path_factory)


def answer(classifier, text):
    return interpret(classifier, text, features=FEATURES).to_dict()


def test_another_intent_asks_and_the_same_one_acts(model_dir):
    from mmintent.speech.listen import asked_again, hearing_doubt

    classifier = IntentClassifier.load(model_dir)
    pick, put = answer(classifier, "pick up the book"), answer(classifier, "put the book on "
                                                                           "the table")
    alike = answer(classifier, "pick up a book")
    assert pick["decision"] == put["decision"] == "act"
    assert pick["intent"]["name"] == alike["intent"]["name"] != put["intent"]["name"]
    assert hearing_doubt(pick, []) == ""
    assert hearing_doubt(pick, [("pick up a book", alike)]) == ""
    reason = hearing_doubt(pick, [("pick up a book", alike), ("put the book on the table", put)])
    assert reason == ('I am not sure I heard you: it also sounded like "put the book on the '
                      'table"; please say it again')
    asked = asked_again(pick, reason)
    assert (asked["decision"], asked["reason"], asked["actions"], asked["plan"]) == (
        "ask", reason, [], "")
    assert asked["intent"] == pick["intent"] and pick["actions"]  # the original is unchanged
    # an answer that does not act already asks, refuses or stops: nothing to add
    for decision in ("ask", "refuse", "stop"):
        assert hearing_doubt({**pick, "decision": decision}, [("x", put)]) == ""


def test_in_a_room_another_object_of_the_same_intent_asks(model_dir):
    """The same intent on another of the room's objects is another action."""
    from mmintent.serving.scene import parse_scene
    from mmintent.speech.listen import hearing_doubt

    classifier = IntentClassifier.load(model_dir)
    room = parse_scene(json.loads((DOCS / "examples" / "room.json").read_text()))
    pillow, plate = (interpret(classifier, text, scene=room).to_dict()
                     for text in ("pick up the pillow", "pick up the plate"))
    assert pillow["decision"] == plate["decision"] == "act"
    assert pillow["intent"]["name"] == plate["intent"]["name"]
    assert pillow["actions"] != plate["actions"]  # Pillow_1 and Plate_1
    assert 'sounded like "pick up the plate"' in hearing_doubt(pillow, [("pick up the plate",
                                                                         plate)])
    assert hearing_doubt(pillow, [("pick up the pillow", pillow)]) == ""


@needs_speech
def test_the_other_warps_readings_are_distinct_and_not_the_transcript(model_dir):
    from mmintent.speech.lm import LanguageModel
    from mmintent.speech.recognizer import DecoderSettings, Recognizer

    language_model = LanguageModel.load(model_dir / "speech-lm")
    warped, plain = Recognizer(language_model), Recognizer(language_model,
                                                           DecoderSettings(warps=(1.0,)))
    with_alternatives = 0
    for text in COMMANDS:
        for voice in VOICES:
            audio = add_noise(speak(text, Voice(voice, 150)), 10.0, seed=1)
            heard = warped.transcribe(audio)
            assert heard.text not in heard.alternatives
            assert len(set(heard.alternatives)) == len(heard.alternatives) <= 2
            assert all(heard.alternatives)
            with_alternatives += bool(heard.alternatives)
            assert plain.transcribe(audio).alternatives == ()  # one warp: one reading
    assert with_alternatives  # noise at 10 dB makes the warps hear some of these otherwise


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hearing_wavs")
    paths = []
    for number, (text, voice, snr) in enumerate(
            (t, v, s) for t in COMMANDS for v in VOICES for s in SNRS):
        audio = speak(text, Voice(voice, 150))
        if snr is not None:
            audio = add_noise(audio, snr, seed=number)
        path = folder / f"r{number}.wav"
        path.write_bytes(wav_bytes(audio.pcm))
        paths.append(path)
    return paths


@needs_speech
def test_the_service_and_listen_ask_again_exactly_where_a_reading_does_otherwise(
        model_dir, recordings, tmp_path_factory, capsys):
    log = tmp_path_factory.mktemp("hearing_server") / "server.log"
    features = ",".join(str(value) for value in FEATURES)
    asked = acted = 0
    with running_server(model_dir, log) as base, httpx.Client(base_url=base,
                                                              timeout=60.0) as client:
        for path in recordings:
            response = client.post("/parse/audio", params={"features": features},
                                   content=path.read_bytes())
            assert response.status_code == 200, response.text
            spoken = response.json()
            readings = spoken["speech"]["alternatives"]
            # every other reading is answered as /parse answers its text in the same scene
            texts = [spoken["transcript"], *(r["transcript"] for r in readings)]
            parsed = [client.post("/parse", json={"text": t, "features": FEATURES}).json()
                      for t in texts]
            for reading, other in zip(readings, parsed[1:]):
                assert (reading["decision"], reading["intent"]) == (
                    other["decision"], other["intent"]["name"])
            first, others = parsed[0], parsed[1:]
            differs = [r["transcript"] for r, o in zip(readings, others)
                       if (o["decision"], o["intent"]["name"], o["actions"]) !=
                       (first["decision"], first["intent"]["name"], first["actions"])]
            if first["decision"] == "act" and differs:
                asked += 1
                assert spoken["decision"] == "ask" and spoken["actions"] == []
                assert f'it also sounded like "{differs[0]}"' in spoken["reason"]
                assert spoken["intent"] == first["intent"]
            else:
                acted += first["decision"] == "act"
                assert spoken["decision"] == first["decision"]
                assert spoken["actions"] == first["actions"]
            # mmintent listen answers the same recording alike
            capsys.readouterr()
            assert main(["listen", "--model", str(model_dir), "--wav", str(path),
                         "--features", features, "--json"]) == 0
            heard = json.loads(capsys.readouterr().out)
            assert heard["speech"]["alternatives"] == readings
            assert {k: heard[k] for k in ("decision", "reason", "actions", "plan")} == {
                k: spoken[k] for k in ("decision", "reason", "actions", "plan")}
    assert asked and acted  # both sides of the rule were met
