import json
import subprocess
import sys

import numpy as np
import pytest
from service_model import ANGLED, THREE_SCENES, service_model_dir

from mmintent.cli import main
from mmintent.core.errors import DataError
from mmintent.core.intents import INTENTS, intent_actions
from mmintent.models.classifier import IntentClassifier
from mmintent.serving.predict import check_text, interpret, interpret_batch
from mmintent.serving.scene import parse_scene


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return service_model_dir(tmp_path_factory)


@pytest.fixture(scope="module")
def classifier(model_dir):
    return IntentClassifier.load(model_dir)


def write_scene(tmp_path, data, name="scene.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize(("scene", "intent", "plan"), THREE_SCENES)
def test_same_command_three_scenes(classifier, scene, intent, plan):
    answer = interpret(classifier, "pick up the book", scene=parse_scene(scene))
    assert answer.prediction.intent == intent
    assert answer.plan.text() == plan


def test_answer_shape(classifier):
    answer = interpret(classifier, "pick up the book", scene=parse_scene(ANGLED)).to_dict()
    assert answer["text"] == "pick up the book"
    assert answer["intent"]["name"] in INTENTS
    ranking = answer["intent_ranking"]
    assert ranking[0] == answer["intent"]
    assert len(ranking) == 10
    confidences = [item["confidence"] for item in ranking]
    assert confidences == sorted(confidences, reverse=True)
    assert all(0.0 <= c <= 1.0 for c in confidences)
    assert [a["action"] for a in answer["actions"]] == list(
        intent_actions(answer["intent"]["name"]))
    assert answer["features"] == pytest.approx(list(parse_scene(ANGLED).features()))
    assert answer["entities"] == [] and answer["grounded"] is True
    json.dumps(answer)  # plain JSON types only


def test_batch_equals_single(classifier):
    scenes = [parse_scene(s) for s, _, _ in THREE_SCENES]
    texts = ["pick up the book", "put the book on the shelf", "walk to the desk"]
    batch = interpret_batch(classifier, texts, [scenes[0], None, scenes[2]],
                            [None, (0.0, 0.4, 0.4, 100.0), None])
    singles = [interpret(classifier, texts[0], scene=scenes[0]),
               interpret(classifier, texts[1], features=(0.0, 0.4, 0.4, 100.0)),
               interpret(classifier, texts[2], scene=scenes[2])]
    for one, other in zip(batch, singles):
        assert one.prediction.intent == other.prediction.intent
        assert one.prediction.confidence == pytest.approx(other.prediction.confidence, abs=1e-5)
        assert one.plan == other.plan
    assert interpret_batch(classifier, [], [], []) == []


def test_features_and_scene_give_the_same_intent(classifier):
    scene = parse_scene(ANGLED)
    by_scene = interpret(classifier, "pick up the book", scene=scene)
    by_features = interpret(classifier, "pick up the book", features=scene.features())
    assert by_scene.prediction.intent == by_features.prediction.intent
    assert not by_features.plan.grounded
    assert by_features.plan.actions[0].args["degrees"] is None


def test_context_is_required_once(classifier):
    with pytest.raises(DataError, match="exactly one"):
        interpret(classifier, "pick up the book")
    with pytest.raises(DataError, match="exactly one"):
        interpret(classifier, "x", scene=parse_scene(ANGLED), features=np.zeros(4))


def test_check_text():
    assert check_text("pick up the book") == "pick up the book"
    for bad, message in (("", "empty"), ("  \n", "whitespace"), (3, "expected a string"),
                         ("?!", "no words")):
        with pytest.raises(DataError, match=message):
            check_text(bad)
    with pytest.raises(DataError, match="5 characters, at most 4"):
        check_text("abcde", max_chars=4)


def test_cli_predict_text(model_dir, tmp_path, capsys):
    path = write_scene(tmp_path, ANGLED)
    assert main(["predict", "--model", str(model_dir), "pick up the book",
                 "--scene", str(path)]) == 0
    out = capsys.readouterr().out
    assert "intent:     RotateAgent+PickUpObject (confidence" in out
    assert "1. RotateAgent(toward=Book, degrees=108)" in out
    assert "2. PickUpObject(Book)" in out
    assert "ranking:" in out and "model:      mlp-m" in out


def test_cli_predict_json_with_features(model_dir, capsys):
    assert main(["predict", "--model", str(model_dir), "pick up the book",
                 "--features", "0.32,2.5,2.77,108.4", "--json"]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["intent"]["name"] == "RotateAgent+PickUpObject"
    assert answer["actions"][0]["args"] == {"toward": "target", "degrees": None,
                                            "bearing_deg": 108}
    assert answer["grounded"] is False and answer["notes"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--features", "1,2,3"], "--features: expected 4 comma-separated numbers"),
        (["--features", "1,2,x,4"], "target_receptacle_m must be a number, got 'x'"),
        (["--features", "1,2,3,inf"], "bearing_deg must be a finite number"),
        (["--features", "1,-2,3,4"], "agent_receptacle_m is a distance"),
        (["--scene", "MISSING"], "file not found"),
        (["--scene", "BROKEN"], "invalid JSON"),
        (["--scene", "BAD"], "agent.heading_deg: expected a number, got '0'"),
    ],
)
def test_cli_predict_bad_input_exits_2(model_dir, tmp_path, capsys, extra, message):
    files = {
        "MISSING": str(tmp_path / "missing.json"),
        "BROKEN": str(write_scene(tmp_path, {}, "broken.json").with_suffix(".json")),
        "BAD": str(write_scene(tmp_path, {**ANGLED, "agent": {"x": 0, "z": 0,
                                                              "heading_deg": "0"}}, "bad.json")),
    }
    (tmp_path / "broken.json").write_text("{not json")
    extra = [files.get(arg, arg) for arg in extra]
    assert main(["predict", "--model", str(model_dir), "pick up the book", *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mmintent predict: error: ")
    assert message in err
    assert "Traceback" not in err


def test_cli_predict_bad_model_and_text(model_dir, tmp_path, capsys):
    assert main(["predict", "--model", str(tmp_path / "nope"), "pick up the book",
                 "--features", "1,2,3,4"]) == 2
    assert "no such model folder" in capsys.readouterr().err
    assert main(["predict", "--model", str(model_dir), "   ", "--features", "1,2,3,4"]) == 2
    assert "empty or whitespace only" in capsys.readouterr().err


def test_predict_process_exit_code(tmp_path):
    """The installed entry point: exit 2 and one clear line, no traceback."""
    done = subprocess.run(
        [sys.executable, "-m", "mmintent", "predict", "--model", str(tmp_path),
         "pick up the book", "--features", "1,2,3,nan"],
        capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 2
    assert "bearing_deg must be a finite number" in done.stderr
    assert "Traceback" not in done.stderr


# ---- a room -----------------------------------------------------------------------------

def room(book=(0.3, -0.1), holding=None):
    """A room with two books (the second across the room) and a shelf."""
    return parse_scene({"agent": {"x": 0.0, "z": 0.0, "heading_deg": 0.0}, "holding": holding,
                        "objects": [
                            {"id": "Book_3", "type": "Book", "x": book[0], "z": book[1]},
                            {"id": "Book_7", "type": "Book", "x": 4.0, "z": 4.0},
                            {"id": "Shelf_1", "type": "Shelf", "x": -1.5, "z": 2.0}]})


def test_a_room_gives_a_plan_on_its_own_ids(classifier):
    answer = interpret(classifier, "pick up the book", scene=room()).to_dict()
    assert answer["plan"] == "RotateAgent(toward=Book_3, degrees=108), PickUpObject(Book_3)"
    assert answer["grounding"]["target"] == {"id": "Book_3", "type": "Book"}
    assert answer["grounding"]["receptacle"] is None
    assert answer["decision"] == "act" and answer["reason"] == ""
    (entity,) = answer["entities"]
    assert (entity["entity"], entity["value"], entity["object_type"]) == ("target", "book",
                                                                          "Book")
    assert "no receptacle named" in " ".join(answer["notes"])


def test_a_room_while_holding(classifier):
    answer = interpret(classifier, "put it on the shelf", scene=room(holding="Book_7"))
    assert answer.grounding.target.id == "Book_7"
    assert answer.plan.actions[-1].text() == "PutObject(Book_7, Shelf_1)"


def test_a_room_without_the_named_object_asks(classifier):
    answer = interpret(classifier, "pick up the apple", scene=room())
    assert answer.decision == "ask"
    assert "no Apple in the scene" in answer.reason
    assert answer.to_dict()["grounding"]["candidates"] == {"target": []}


def test_rooms_and_two_object_scenes_in_one_batch(classifier):
    answers = interpret_batch(classifier, ["pick up the book", "pick up the book"],
                              [room(), parse_scene(ANGLED)], [None, None])
    assert answers[0].plan.text() == answers[1].plan.text().replace("Book", "Book_3")
    assert answers[1].grounding is None and answers[1].to_dict()["grounding"] is None


def test_cli_predict_with_a_real_alfred_room(model_dir, capsys):
    from pathlib import Path
    room_file = Path(__file__).resolve().parents[1] / "docs" / "examples" / "room.json"
    text = "Pick up the keys that are behind the white vase, on the black end table."
    assert main(["predict", "--model", str(model_dir), text, "--scene", str(room_file),
                 "--json"]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer["grounding"]["target"] == {"id": "KeyChain_2", "type": "KeyChain"}
    # the small test model adds a PutObject: the plan would need a receptacle, so it asks
    assert answer["decision"] == "ask" and answer["plan"] == ""
    assert "names no receptacle" in answer["reason"]
