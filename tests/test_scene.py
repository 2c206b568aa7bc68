import json
import math
import re
from pathlib import Path

import jsonschema
import pytest

from mmintent.commands import parse_features_option
from mmintent.core import geometry
from mmintent.core.errors import DataError
from mmintent.serving.messages import describe_errors, field_path
from mmintent.serving.scene import Scene, load_scene, parse_features, parse_scene
from mmintent.serving.schema import SCHEMA_FILE, scene_json_schema, schema_text

DOC = Path(__file__).resolve().parents[1] / "docs" / "scene-format.md"


def scene_dict(**changes):
    scene = {
        "agent": {"x": 1.0, "z": 2.0, "heading_deg": 90.0},
        "holding": False,
        "target": {"type": "Book", "x": 1.3, "z": 2.4},
        "receptacle": {"type": "Shelf", "x": -1.0, "z": 4.0},
    }
    for path, value in changes.items():
        node = scene
        *parents, last = path.split("__")
        for part in parents:
            node = node[part]
        if value is KeyError:
            del node[last]
        else:
            node[last] = value
    return scene


def test_features_come_from_geometry():
    scene = parse_scene(scene_dict())
    assert scene.features() == geometry.scene_features((1.0, 2.0), 90.0, (1.3, 2.4),
                                                       (-1.0, 4.0), False)
    assert scene.features()[0] == pytest.approx(0.5)


def test_holding_puts_the_target_at_the_agent():
    features = parse_scene(scene_dict(holding=True)).features()
    assert features[0] == 0.0
    assert features[1] == pytest.approx(math.hypot(2.0, 2.0))
    assert features[1] == features[2]


def test_integers_are_numbers():
    scene = parse_scene(scene_dict(agent={"x": 1, "z": 2, "heading_deg": 90}))
    assert scene.agent.x == 1.0


@pytest.mark.parametrize(
    ("change", "field", "expected"),
    [
        ({"agent__x": KeyError}, "agent.x", "field required"),
        ({"holding": KeyError}, "holding", "field required"),
        ({"target": KeyError}, "target", "field required"),
        ({"agent__heading_deg": "90"}, "agent.heading_deg", "expected a number"),
        ({"agent__z": float("nan")}, "agent.z", "finite"),
        ({"receptacle__x": float("inf")}, "receptacle.x", "finite"),
        ({"target__z": True}, "target.z", "expected a number"),
        ({"holding": 1}, "holding", "true or false"),
        ({"holding": "yes"}, "holding", "true or false"),
        ({"target__type": ""}, "target.type", "at least 1 character"),
        ({"target__type": " Book"}, "target.type", "ALFRED object type"),
        ({"target__type": 7}, "target.type", "expected a string"),
        ({"receptacle__colour": "red"}, "receptacle.colour", "unknown field"),
        ({"agent": [1, 2, 3]}, "agent", "JSON object"),
    ],
)
def test_bad_fields_are_named(change, field, expected):
    with pytest.raises(DataError) as caught:
        parse_scene(scene_dict(**change), source="scene.json")
    message = str(caught.value)
    assert message.startswith("scene.json: ")
    assert f"{field}: " in message
    assert expected in message


def test_not_an_object():
    with pytest.raises(DataError, match="expected a JSON object"):
        parse_scene([1, 2])


def test_load_scene_file(tmp_path):
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene_dict()))
    assert load_scene(path) == parse_scene(scene_dict())


def test_load_scene_errors_name_the_file_and_field(tmp_path):
    missing = tmp_path / "nope.json"
    with pytest.raises(DataError, match=r"nope.json: file not found"):
        load_scene(missing)
    with pytest.raises(DataError, match="is a directory"):
        load_scene(tmp_path)
    broken = tmp_path / "broken.json"
    broken.write_text('{"agent": {"x": 1,\n  "z": }}')
    with pytest.raises(DataError, match=r"broken.json: invalid JSON at line 2 column 8"):
        load_scene(broken)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(scene_dict(agent__x="far")))
    with pytest.raises(DataError, match=r"scene file .*bad.json: agent.x: expected a number"):
        load_scene(bad)
    nan = tmp_path / "nan.json"
    nan.write_text(json.dumps(scene_dict()).replace('"x": 1.0', '"x": NaN'))
    with pytest.raises(DataError, match=r"nan.json: agent.x: expected a finite number"):
        load_scene(nan)


def test_parse_features():
    assert parse_features([0.3, 2, 2.0, 95]) == (0.3, 2.0, 2.0, 95.0)
    with pytest.raises(DataError, match=r"features: expected exactly 4 numbers.*got 3"):
        parse_features([1, 2, 3])
    with pytest.raises(DataError, match=r"features: expected exactly 4 numbers.*got 5"):
        parse_features([1, 2, 3, 4, 5])
    with pytest.raises(DataError, match=r"features: target_receptacle_m must be a finite number"):
        parse_features([1, 2, float("inf"), 4])
    with pytest.raises(DataError, match=r"features: bearing_deg must be a number, got '4'"):
        parse_features([1, 2, 3, "4"])
    with pytest.raises(DataError, match=r"features: agent_target_m must be a number, got True"):
        parse_features([True, 2, 3, 4])
    with pytest.raises(DataError, match="agent_receptacle_m is a distance"):
        parse_features([1, -2, 3, 4])
    with pytest.raises(DataError, match=r"bearing_deg must be in \[0, 180\]"):
        parse_features([1, 2, 3, 181])


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("1,2,3", "expected 4 comma-separated numbers"),
        ("1,2,3,4,5", "expected 4 comma-separated numbers"),
        ("1,2,far,4", "target_receptacle_m must be a number, got 'far'"),
        ("1,2,3,nan", "bearing_deg must be a finite number"),
        ("1,inf,3,4", "agent_receptacle_m must be a finite number"),
        ("1,2,3,200", "bearing_deg must be in"),
        (",,,", "agent_target_m must be a number"),
    ],
)
def test_parse_features_option_errors(text, expected):
    with pytest.raises(DataError) as caught:
        parse_features_option(text)
    assert str(caught.value).startswith("--features")
    assert expected in str(caught.value)


def test_parse_features_option():
    assert parse_features_option(" 0.3, 2 ,2.0,95") == (0.3, 2.0, 2.0, 95.0)


def test_field_path_and_described_errors():
    assert field_path(("body", "items", 2, "scene", "agent", "x")) == "body.items[2].scene.agent.x"
    described = describe_errors([{"type": "missing", "loc": ("body", "text"), "msg": "x"}],
                                skip_prefix=1)
    assert described == [{"field": "text", "message": "field required", "type": "missing"}]


def test_shipped_schema_is_generated_from_the_model():
    assert SCHEMA_FILE.read_text(encoding="utf-8") == schema_text(), (
        "schemas/scene.schema.json is out of date: run python -m mmintent.serving.schema")


def test_schema_agrees_with_the_model():
    schema = scene_json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    good = scene_dict()
    assert not list(validator.iter_errors(good))
    for change in ({"agent__x": "1"}, {"holding": KeyError}, {"target__type": "a b"},
                   {"receptacle__extra": 1}):
        bad = scene_dict(**change)
        assert list(validator.iter_errors(bad)), change
        with pytest.raises(DataError):
            parse_scene(bad)


def _doc_json_blocks():
    text = DOC.read_text(encoding="utf-8")
    return [json.loads(block) for block in re.findall(r"```json\n(.*?)```", text, re.S)]


def test_documented_examples_are_valid():
    blocks = _doc_json_blocks()
    scenes = [b for b in blocks if isinstance(b, dict) and "agent" in b]
    assert len(scenes) >= 3
    for block in scenes:
        Scene.model_validate(block)
    for block in blocks:
        if isinstance(block, dict) and "scene" in block:
            Scene.model_validate(block["scene"])


def test_example_scene_file_loads():
    scene = load_scene(DOC.parent / "examples" / "scene.json")
    assert scene.target.type == "Book" and not scene.holding


# ---- the room form --------------------------------------------------------------------------

def room_dict(holding=None, **changes):
    room = {
        "agent": {"x": 0.0, "z": 0.0, "heading_deg": 0.0},
        "holding": holding,
        "objects": [
            {"id": "Pen_1", "type": "Pen", "x": 0.3, "z": 0.1},
            {"id": "Pen_2", "type": "Pen", "x": 2.0, "z": 1.0, "y": 0.8},
            {"id": "Drawer_1", "type": "Drawer", "x": -1.0, "z": 2.0, "y": 0.2},
        ],
    }
    room.update(changes)
    return room


def _fault(data, **kwargs):
    with pytest.raises(DataError) as error:
        parse_scene(data, **kwargs)
    return str(error.value)


def test_a_room_validates_and_knows_what_is_held():
    scene = parse_scene(room_dict(holding="Pen_2"))
    assert scene.is_room and scene.held.id == "Pen_2" and scene.objects[1].y == 0.8
    assert parse_scene(room_dict()).held is None
    assert parse_scene(room_dict(objects=[])).objects == []  # an empty room is a room
    with pytest.raises(DataError, match="ground the command first"):
        scene.features()


@pytest.mark.parametrize(("data", "field", "words"), [
    (room_dict(objects=[{"id": "Pen_1", "type": "Pen", "x": 0.0, "z": 0.0},
                        {"id": "Pen_1", "type": "Pen", "x": 1.0, "z": 0.0}]),
     "objects[1].id", "duplicate id 'Pen_1' (also objects[0])"),
    (room_dict(holding="Pen_9"), "holding", "'Pen_9' is not the id of an object"),
    (room_dict(holding=True), "holding", "null or the id of the held object"),
    (room_dict(objects=[{"id": "Pen_1", "type": "pen holder", "x": 0.0, "z": 0.0}]),
     "objects[0].type", "ALFRED object type"),
    (room_dict(objects=[{"id": "Pen 1", "type": "Pen", "x": 0.0, "z": 0.0}]),
     "objects[0].id", "without spaces"),
    (room_dict(objects=[{"id": "Pen_1", "type": "Pen", "x": 0.0}]), "objects[0].z",
     "field required"),
    ({**room_dict(), "target": {"type": "Book", "x": 0.3, "z": 0.0}}, "target",
     "not both"),
    ({"agent": {"x": 0.0, "z": 0.0, "heading_deg": 0.0}, "holding": False}, "scene",
     "no objects"),
    (scene_dict(holding="Pen_1"), "holding", "true or false"),
])
def test_bad_rooms_are_named(data, field, words):
    message = _fault(data)
    assert f"{field}: " in message and words in message, message


def test_the_object_limit_is_configurable():
    many = room_dict(objects=[{"id": f"Pen_{i}", "type": "Pen", "x": 0.0, "z": float(i)}
                              for i in range(501)])
    assert "objects: has 501 objects, at most 500 are accepted" in _fault(many)
    assert len(parse_scene(many, max_objects=600).objects) == 501
    assert "at most 2 are accepted" in _fault(room_dict(), max_objects=2)
    with pytest.raises(DataError, match="positive integer"):
        parse_scene(room_dict(), max_objects=0)


def test_schema_knows_the_two_forms():
    validator = jsonschema.Draft202012Validator(scene_json_schema())
    assert not list(validator.iter_errors(room_dict(holding="Pen_1")))
    assert not list(validator.iter_errors(scene_dict()))
    both = {**room_dict(), "target": {"type": "Book", "x": 0.3, "z": 0.0},
            "receptacle": {"type": "Shelf", "x": 1.0, "z": 0.0}}
    for bad in (both, room_dict(holding=True), scene_dict(holding=None)):
        assert list(validator.iter_errors(bad))
        with pytest.raises(DataError):
            parse_scene(bad)


def test_real_alfred_room_example_loads():
    """docs/examples/room.json is the room of a test-split ALFRED trajectory (FloorPlan203)."""
    scene = load_scene(DOC.parent / "examples" / "room.json")
    assert scene.is_room and len(scene.objects) >= 20
    types = [o.type for o in scene.objects]
    assert types.count("KeyChain") >= 2 and "SideTable" in types
