"""The object names table and its mention finder."""

from __future__ import annotations

import json

import pytest

from mmintent.data.object_names import ObjectNames, default_names, normalise, token_spans
from mmintent.core.errors import DataError
from mmintent.models.features import tokenize

ISSUE_EXAMPLES = {  # the names the table must have, whatever else it holds
    "GarbageCan": ["bin", "trash can", "garbage can", "wastebasket"],
    "CounterTop": ["counter", "countertop", "kitchen counter"],
}


def test_table_loads_with_every_type_named_and_the_issue_examples():
    names = default_names()
    assert len(names.types) >= 80
    for object_type, expected in ISSUE_EXAMPLES.items():
        assert set(expected) <= set(names.names_of(object_type))
    for object_type in names.types:
        assert names.names_of(object_type), object_type


def test_table_file_is_one_type_per_line_sorted():
    """The file stays reviewable: one type per line, in alphabetical order."""
    from importlib import resources
    text = resources.files("mmintent.data").joinpath("object_names.json").read_text()
    raw = json.loads(text)
    types = list(raw["types"])
    assert types == sorted(types, key=str.lower)
    type_lines = [line for line in text.splitlines() if line.startswith('    "')]
    assert len(type_lines) == len(types)


def test_tokens_are_the_models_tokens():
    text = "Pick up the Butter-Knife, then the mug's handle (top drawer)."
    assert [token for token, _, _ in token_spans(text)] == tokenize(text)
    for token, start, end in token_spans(text):
        assert text[start:end].lower() == token


def test_longest_match_and_character_spans():
    names = default_names()
    text = "Throw the Butter knife in the trash can by the kitchen counter."
    found = names.find(text)
    assert [(m.value, m.types) for m in found] == [
        ("Butter knife", ("ButterKnife",)), ("trash can", ("GarbageCan",)),
        ("kitchen counter", ("CounterTop",))]
    for mention in found:
        assert text[mention.start:mention.end] == mention.value


def test_hyphenated_and_closed_up_forms_match():
    names = default_names()
    for text in ("the counter top", "the counter-top", "the countertop"):
        (mention,) = names.find(text)
        assert mention.value == text.removeprefix("the ")
        assert mention.types == ("CounterTop",)


def test_ambiguous_name_keeps_every_type_and_types_narrow_it():
    names = default_names()
    (mention,) = names.find("put it on the table")
    assert {"DiningTable", "SideTable", "CoffeeTable", "Desk"} <= set(mention.types)
    (narrowed,) = names.find("put it on the table", types=["SideTable", "Pen"])
    assert narrowed.types == ("SideTable",)


def test_a_loose_name_counts_only_where_the_room_holds_none_of_its_own_types():
    """'towel' names a hand towel or a towel in its own sense and the cloth loosely."""
    (mention,) = default_names().find("grab the towel")
    assert set(mention.types) == {"Cloth", "HandTowel", "Towel"}
    assert mention.loose == ("Cloth",)
    assert mention.in_room({"Cloth", "HandTowel", "Mug"}) == ("HandTowel",)
    assert mention.in_room({"Cloth", "Mug"}) == ("Cloth",)
    assert mention.in_room({"Mug"}) == mention.types  # none in the room: every type it names
    assert mention.in_room(set()) == mention.types
    (rag,) = default_names().find("grab the rag")  # a name of the cloth's own
    assert rag.in_room({"Cloth", "HandTowel"}) == ("Cloth",)


def test_a_name_is_a_unit():
    """Looking for the soap bar does not find 'soap' inside 'soap bottle'."""
    names = default_names()
    assert names.find("grab the soap bottle", types=["SoapBar"]) == []
    assert [m.value for m in names.find("grab the soap", types=["SoapBar"])] == ["soap"]


def test_plural_and_misspelling():
    names = default_names()
    assert names.types_of("tomatoes") == ("Tomato",)
    assert "Fridge" in names.types_of("refridgerator")
    assert names.types_of("nothing like an object") == ()


def test_normalise():
    assert normalise("  Trash   Can ") == "trash can"
    assert normalise("chef's knife") == "chef ' s knife"


@pytest.mark.parametrize("raw, fault", [
    ({"types": {"garbageCan": {"names": ["bin"]}}}, "not an ALFRED type name"),
    ({"types": {"Bin": {"names": "bin"}}}, "names must be a list"),
    ({"types": {"Bin": {"names": ["bin", "Bin"]}}}, "listed twice"),
    ({"types": {"Bin": {"names": []}}}, "no names"),
    ({"types": {"Bin": {"names": [""]}}}, "not a non-empty string"),
    ({"types": {"Bin": {"names": ["..."]}}}, "no letters or digits"),
    ({"types": {"Bin": {}}}, "needs a 'names' list"),
    ({"kinds": {}}, "'types' object"),
    ({"types": {"Bin": {"names": ["bin"], "loosely": ["can"]}}}, "not one of its 'names'"),
    ({"types": {"Bin": {"names": ["bin"], "loosely": "bin"}}}, "must be a list of strings"),
    ({"types": {"Bin": {"names": ["bin"], "loosely": ["bin"]}}}, "names no other type"),
    ({"types": {"Bin": {"names": ["bin"], "loosely": ["bin"]},
                "Box": {"names": ["bin"], "loosely": ["bin"]}}}, "loosely every type"),
])
def test_bad_table_names_the_file_and_entry(tmp_path, raw, fault):
    path = tmp_path / "names.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(DataError, match=fault) as error:
        ObjectNames.load(path)
    assert str(path) in str(error.value)


def test_missing_table_file(tmp_path):
    with pytest.raises(DataError, match="file not found"):
        ObjectNames.load(tmp_path / "absent.json")
