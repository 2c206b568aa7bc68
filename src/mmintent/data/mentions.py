"""Entity labels for ALFRED commands: where the words name the target, the receptacle and the
place the target lies at the start.

ALFRED says which objects a pick-and-place task moves: the plan's ``PickupObject`` names the
target (``Pen|...``), its ``PutObject`` the receptacle (``Drawer|...``), and the pick-up step
the receptacle holding the target when the task begins (``Desk``). The names table
(``object_names``) finds where the words name those types; each mention becomes an entity of
one role:

- ``target``: the object to pick up and move;
- ``receptacle``: where it goes;
- ``origin``: where it lies at the start ("the pen *from the desk*"), the cue that tells
  several objects of one type apart.

Each instruction is about some roles only: going to the target (G1) and picking it up (P)
about the target and its origin, going on (G2) and putting it down (U) about the target and the
receptacle, the task description (H) about all three. A name of another role's type in an
instruction is a landmark ("walk past the couch to the dresser", when the couch is where the
book goes later), not that role, and is not labelled. A name that fits two roles of its
instruction (an alarm clock moved "from one desk to another"; a "table" that is both the side
table it lies on and the dining table it goes to) takes the first in the instruction's order
below; in the task description a place after "from", "off" or "out of" is the origin, any
other the receptacle. Pronouns ("put it in the drawer") are not entities: which object "it"
is, is the grounding's question.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from mmintent.data.object_names import ObjectNames, default_names

ROLES = ("target", "receptacle", "origin")  # the entity labels, in BILOU tag order
# The roles each segment's instruction is about, the first taken where a name fits several.
SEGMENT_ROLES = {
    "G1": ("origin", "target"),
    "P": ("target", "origin"),
    "G2": ("receptacle", "target"),
    "U": ("receptacle", "target"),
    "H": ("target", "receptacle", "origin"),
}
_FROM_WORDS = ("from", "off", "out of", "off of", "from inside", "from the top of")
_FROM_WINDOW = 4  # tokens before a mention searched for a word of _FROM_WORDS


@dataclass(frozen=True)
class Entity:
    """One labelled mention, in the shape of Rasa's entities (plus ``object_type``)."""

    entity: str  # the role: target, receptacle or origin
    start: int  # character offset of the first character, in the command's text
    end: int  # character offset after the last character
    value: str  # text[start:end]
    object_type: str  # the ALFRED type the mention names, e.g. ``Pen``

    def to_dict(self) -> dict[str, object]:
        return {"entity": self.entity, "start": self.start, "end": self.end,
                "value": self.value, "object_type": self.object_type}


def label_segment(
    text: str, segment: str, roles: Mapping[str, str | None],
    names: ObjectNames | None = None,
) -> list[Entity]:
    """The entities in one instruction ``text`` of ``segment`` (G1, P, G2, U or H), given the
    type of each role (``{"target": "Pen", "receptacle": "Drawer", "origin": "Desk"}``; a role
    of None or absent is not looked for)."""
    names = names or default_names()
    priority = SEGMENT_ROLES[segment]
    of_type: dict[str, list[str]] = {}
    for role in priority:
        object_type = roles.get(role)
        if object_type:
            of_type.setdefault(object_type, []).append(role)
    entities = []
    for mention in names.find(text, types=of_type):
        fitting = [role for t in mention.types for role in of_type[t]]
        role = min(fitting, key=priority.index)
        if segment == "H" and {"receptacle", "origin"} <= set(fitting) and role != "target":
            role = "origin" if _after_from(text, mention.start) else "receptacle"
        object_type = next(t for t in mention.types if role in of_type[t])
        entities.append(Entity(role, mention.start, mention.end, mention.value, object_type))
    return entities


def label_command(
    pieces: Sequence[tuple[str, str]], roles: Mapping[str, str | None],
    names: ObjectNames | None = None,
) -> list[Entity]:
    """The entities of a command made of ``pieces`` (segment, its text) joined by single
    spaces, as the dataset writes a command's text; offsets are into that joined text."""
    return join_segments([(text, label_segment(text, segment, roles, names))
                          for segment, text in pieces])


def join_segments(labelled: Sequence[tuple[str, Sequence[Entity]]]) -> list[Entity]:
    """The entities of texts joined by single spaces, from each text's own entities."""
    entities: list[Entity] = []
    offset = 0
    for text, own in labelled:
        entities.extend(Entity(e.entity, e.start + offset, e.end + offset, e.value,
                               e.object_type) for e in own)
        offset += len(text) + 1
    return entities


def _after_from(text: str, start: int) -> bool:
    """Whether a word of _FROM_WORDS ends within _FROM_WINDOW tokens before ``start``."""
    before = " ".join(text[:start].lower().split()[-_FROM_WINDOW:])
    words = before.replace(",", " ").split()
    for phrase in _FROM_WORDS:
        parts = phrase.split()
        for i in range(len(words) - len(parts) + 1):
            if words[i:i + len(parts)] == parts:
                return True
    return False
