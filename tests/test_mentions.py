"""Entity labels of ALFRED commands from the plan's object types."""

from __future__ import annotations

from mmintent.data.mentions import ROLES, label_command, label_segment

ROLES_OF = {"target": "AlarmClock", "receptacle": "Desk", "origin": "SideTable"}


def spans(entities):
    return [(e.entity, e.value, e.object_type) for e in entities]


def test_roles_in_a_task_description():
    text = "Move the alarm clock from the side table to the desk."
    assert spans(label_segment(text, "H", ROLES_OF)) == [
        ("target", "alarm clock", "AlarmClock"), ("origin", "side table", "SideTable"),
        ("receptacle", "desk", "Desk")]


def test_same_type_origin_and_receptacle_told_apart_by_from():
    roles = {"target": "AlarmClock", "receptacle": "Desk", "origin": "Desk"}
    text = "move the alarm clock from one desk to another desk"
    assert spans(label_segment(text, "H", roles)) == [
        ("target", "alarm clock", "AlarmClock"), ("origin", "desk", "Desk"),
        ("receptacle", "desk", "Desk")]
    # going to the target is about its origin; putting it down about the receptacle
    assert spans(label_segment("walk to the desk", "G1", roles)) == [("origin", "desk", "Desk")]
    assert spans(label_segment("put the clock on the desk", "U", roles)) == [
        ("target", "clock", "AlarmClock"), ("receptacle", "desk", "Desk")]


def test_landmarks_of_another_role_are_not_labelled():
    """The couch in 'walk past the couch' on the way to the book is a landmark there."""
    roles = {"target": "Book", "receptacle": "Sofa", "origin": "Dresser"}
    assert spans(label_segment("walk past the couch to the dresser", "G1", roles)) == [
        ("origin", "dresser", "Dresser")]
    assert spans(label_segment("turn away from the dresser to the couch", "G2", roles)) == [
        ("receptacle", "couch", "Sofa")]


def test_pronouns_and_unknown_roles():
    assert label_segment("put it in there", "U", ROLES_OF) == []
    assert spans(label_segment("pick up the clock from the table", "P",
                               {"target": "AlarmClock", "origin": None})) == [
        ("target", "clock", "AlarmClock")]


def test_command_offsets_are_into_the_joined_text():
    pieces = [("G1", "Walk to the side table."), ("P", "Pick up the alarm clock."),
              ("G2", "Turn around."), ("U", "Put the clock on the desk.")]
    text = " ".join(piece for _, piece in pieces)
    entities = label_command(pieces, ROLES_OF)
    assert [(e.entity, text[e.start:e.end]) for e in entities] == [
        ("origin", "side table"), ("target", "alarm clock"), ("target", "clock"),
        ("receptacle", "desk")]
    assert all(text[e.start:e.end] == e.value for e in entities)
    assert {e.entity for e in entities} <= set(ROLES)
    assert entities[0].to_dict() == {"entity": "origin", "start": 12, "end": 22,
                                     "value": "side table", "object_type": "SideTable"}
