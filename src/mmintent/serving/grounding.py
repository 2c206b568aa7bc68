"""Grounding: which objects of the room the command's words mean.

Two steps, both documented rules:

1. **Entities** (``find_entities``): the names table (``mmintent.data.object_names``) finds the
   mentions of object types in the text; each mention gets a role from the words before it:
   after "from", "off", "out of", "by", "near", "next to", "beside" it is the ``origin`` (where
   the target is); after "on", "in", "into", "onto", "inside", "to", "at" it is the
   ``receptacle`` once the target is named (or while holding) in a command that places
   something ("put", "place", "set", "move", "bring", ...), and the ``origin`` in one that
   does not ("pick up the keys on the end table", "walk to the desk"); otherwise the first
   mention is the ``target``, and a later one of the target's type is the target again. A
   name of several types keeps those the room holds. These entities have Rasa's shape and
   ``extractor: "NamesTable"``. A model with an entity head (DIET-M's defaults) finds them
   instead (``typed_entities``: its mentions and roles, ``extractor: "DIETClassifier"``);
   the names table then says which types a mention's words name, and where the head names
   no target or no receptacle at all, the rules' mentions of that role are added. Whoever
   tagged it, a place right after "from", "off" or "out of" is the origin ("bring me the
   remote from the couch"), and where the words send the target to the person who speaks
   ("bring me", "hand it to me", "i need the book") the receptacle is that person: the
   mention "me" of type ``PERSON_TYPE``, the room's ``Person`` object (``to_speaker``).
2. **Objects** (``ground``):
   - the target: while the agent holds an object, the held object is the target unless the
     words name a target of another type ("it", "put it in the drawer", an unnamed target all
     mean the held object); otherwise the objects of the named type;
   - the receptacle: the objects of the type the placing mention names (``placed_receptacle``:
     in the last sentence naming one, the last mention that is no landmark: "the cabinet
     below the microwave" goes into a cabinet, and the microwave tells which), the target
     left out;
   - a name of several types ("the table") spoken of again after a mention of one of them
     ("the side table") keeps that one's type (``narrowed``);
   - among several objects of one type: the words' cues first, then the nearest to the
     agent, the baseline: a person asking for "the mug" without saying which usually means
     the one in front of them, and walking to the nearest is the cheapest mistake to
     correct. The target's cue is its origin: the candidates within ``ORIGIN_RADIUS_M`` of
     an object of the origin's type ("the mug on the counter": every mug on or by a counter,
     a counter's position being its middle). The receptacle's cues are its landmarks (the
     candidates nearest to an object of that type: "the cabinet below the microwave") and its
     words: "top"/"upper"/"highest" and "bottom"/"lower"/"lowest" by height,
     "left"/"right" by the side the agent sees them on, "far"/"farthest". The target takes no
     word cues: in ALFRED's instructions those beside a target's name are said along the
     route, from a pose the robot has not reached ("turn left ... the mug on the right"), or
     belong to its place ("on top of the toilet"), and on the valid split they chose worse
     than the nearest (``docs/grounding.md``). Two candidates within ``TIE_MARGIN_M`` of
     each other in distance to the agent are a tie, and the decision is then ``ask``, unless
     they stand side by side (within ``SIDE_BY_SIDE_M`` of each other on the floor plan and at
     one level, ``SAME_LEVEL_M``: one place to go to, both in reach from it, nothing words
     could tell apart).
   - A step for an object the words do not name (a GoToLocation or RotateAgent) goes to the
     place they name instead: the origin, else the last place named (``Grounding.place``:
     "turn left and walk over to the wood desk").
   - No object of the named type in the room, or an unnamed object the plan needs: ``ask``,
     with a question-ready reason ("no Book in the scene") and the candidates. The reasons are
     kept per role (``Grounding.reasons``): the answer asks only about the objects its plan
     acts on (``mmintent.serving.plans.room_decision``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from mmintent.core.geometry import scene_features, signed_turn_deg
from mmintent.core.scene_features import SceneFeatureValues
from mmintent.data.object_names import ObjectNames, default_names, token_spans
from mmintent.serving.scene import RoomObject, Scene

EXTRACTOR = "NamesTable"
PLACE_ROLE = "place"  # the role of a place the words send the robot to (no entity label)
MODEL_EXTRACTOR = "DIETClassifier"  # the entity head of the model (Rasa's extractor name)
ORIGIN_RADIUS_M = 1.5  # an object lies on or by an origin object at most this far (x, z)
TIE_MARGIN_M = 0.1  # two candidates this close in distance to the agent are a tie
# tied candidates at most this far apart on the floor plan, and at one level, stand side by
# side, as two spray bottles on one counter or two pillows on one bed: one place to go to,
# both within reach from it, and nothing the words could tell apart, so no tie
SIDE_BY_SIDE_M = 1.0
SAME_LEVEL_M = 0.3  # heights (where both are known) this close are one level: not a top and a
# bottom drawer
_WINDOW = 3  # words before a mention that decide its role
SENTENCE_STOPS = (".", "!", "?", ";")  # tokens that end a sentence
CUE_WINDOW = 3  # words on each side of a mention whose position cues apply to it
# names that are also verbs, and the words before them that make them the verb
_VERB_NAMES = frozenset({"stand"})
_VERB_BEFORE = frozenset({"to", "and", "then", "go", "you", "please", ","})
_FROM_CUES = ("from", "off", "out of")  # where a held object came from, not where it goes
PERSON_TYPE = "Person"  # the type of a person the robot sees; "me" is the one who speaks
# "bring me the remote", "hand the keys to me", "fetch my glasses for me", "bring it over here":
# the target goes to the person who speaks
_TO_SPEAKER = re.compile(
    r"\b(?:bring|give|hand|pass|get|fetch|grab|toss|throw|carry|take)\s+(me)\b"
    r"|\b(?:to|for)\s+(me)\b"
    r"|\b(?:bring|carry|hand|pass|give)\b(?:\s+[\w']+){1,5}?\s+((?:over\s+)?here)\b"
    # "i need the book", "can i have my keys": the lexicon's ways of asking for an object
    # (data/resources/spoken_forms.json), not "i need you to put the mug in the sink"
    r"|\b(?:can|could|may)\s+(i)\s+have\b"
    r"|\b(i)\s*(?:need|want|would like|'d like)\b(?!\s+(?:you|to)\b)")
# words of putting down: a place after one is where the target goes, even to a speaker
# ("fetch the cup for me and put it on the table")
_PUTTING = frozenset({"put", "place", "set", "drop", "leave", "hang", "lay", "stick", "insert",
                      "store", "stash", "deposit", "putting", "placing"})
_AWAY = frozenset({"away", "back"})  # "step away from the sink": no place a target lies on
# words that end a "from" phrase and begin another place's ("from the table to the couch")
_PLACE_WORDS = frozenset({"to", "on", "in", "into", "onto", "at", "toward", "towards", "and",
                          "then", "inside"})
_ORIGIN_CUES = ("from", "off", "out of", "by", "near", "next to", "beside", "besides",
                "behind", "left of", "right of", "in front of", "under")
# Words that relate a place to a landmark ("the cabinet below the microwave").
_RELATION_CUES = ("below", "above", "under", "underneath", "beneath", "over", "next to", "by",
                  "near", "beside", "besides", "behind", "left of", "right of", "in front of",
                  "closest to", "nearest to", "close to", "nearest", "closest", "of",
                  "across from", "opposite", "between", "with", "near to")
_RECEPTACLE_CUES = ("on", "in", "into", "onto", "inside", "to", "at", "on top of", "in to",
                    "on to", "inside of")
_PLACING = frozenset({"put", "place", "set", "drop", "leave", "throw", "toss", "insert", "move",
                      "bring", "carry", "return", "hang", "dump", "deposit", "lay", "store",
                      "stick", "stash", "deliver", "transfer", "relocate", "take", "putting",
                      "placing", "moving", "bringing", "taking", "carrying"})
_PICKING = frozenset({"pick", "grab", "take", "get", "lift", "remove", "retrieve", "collect",
                      "picking", "grabbing", "taking", "holding", "hold", "carry", "carrying"})
# Words of moving on: after them a place is no longer where the target is.
_MOTION = frozenset({"walk", "go", "turn", "head", "move", "carry", "bring", "take", "put",
                     "place", "set", "then", "and", "face", "proceed", "cross", "step", "drop"})
_TOP = ("top", "upper", "highest", "high", "above")
_BOTTOM = ("bottom", "lower", "lowest", "low", "below")
_LEFT, _RIGHT, _FAR = ("left", "leftmost"), ("right", "rightmost"), ("far", "farthest",
                                                                      "furthest", "farther")


@dataclass(frozen=True)
class Entity:
    """A mention of an object, in the shape of Rasa's ``/model/parse`` entities."""

    entity: str  # target, receptacle or origin
    start: int
    end: int
    value: str
    object_type: str | None  # the ALFRED type it names (the room's, where the name has
    # several); None where the words are no name of the table (a misheard word)
    object_types: tuple[str, ...]  # every type it may name
    confidence_entity: float = 1.0
    extractor: str = EXTRACTOR

    def to_dict(self) -> dict[str, Any]:
        return {"entity": self.entity, "start": self.start, "end": self.end,
                "value": self.value, "object_type": self.object_type,
                "confidence_entity": self.confidence_entity, "extractor": self.extractor}


def find_entities(text: str, scene: Scene | None = None,
                  names: ObjectNames | None = None) -> list[Entity]:
    """The mentions of objects in ``text`` with their roles (the module's rules)."""
    names = names or default_names()
    room = scene is not None and scene.is_room
    room_types = {o.type for o in scene.objects} if room else set()
    held = scene.held if room else None
    tokens = [t for t, _, _ in token_spans(text)]
    placing = bool(_PLACING & set(tokens)) or held is not None
    entities: list[Entity] = []
    target_types: tuple[str, ...] = (held.type,) if held is not None else ()
    picked = held is not None  # the words have had the target picked up (or it is held)
    last_target_end = -1  # token index after the last target mention
    placed_target = False  # a placing word came before the last target mention, in its sentence
    for mention in names.find(text):
        if _said_as_verb(mention, tokens):
            continue
        types = mention.in_room(room_types)
        before_tokens = tokens[max(0, mention.token_start - _WINDOW):mention.token_start]
        before = " ".join(before_tokens)
        since_target = tokens[last_target_end:mention.token_start] if last_target_end >= 0 else []
        describes_target = (0 <= last_target_end and not placed_target
                            and not (_MOTION & set(since_target)))
        if set(types) & set(target_types) and not _ends_with_cue(before, _ORIGIN_CUES):
            role = "target"
        elif _ends_with_cue(before, _ORIGIN_CUES) and (target_types or held is None):
            role = "origin"
        elif _ends_with_cue(before, _RECEPTACLE_CUES):
            role = ("receptacle" if (picked or placing) and target_types
                    and not describes_target else "origin")
        elif not target_types:
            role = "target"
        else:  # no cue word: where the words go next, unless the place describes the target
            role = ("receptacle" if (picked or placing) and not describes_target
                    else "origin")
        if role == "target":
            target_types = target_types or types
            last_target_end = mention.token_end
            sentence = tokens[:mention.token_start]
            for stop in SENTENCE_STOPS:
                if stop in sentence:
                    sentence = sentence[len(sentence) - sentence[::-1].index(stop):]
            placed_target = bool(_PLACING & set(sentence))
            picked = picked or bool(_PICKING & set(tokens[:mention.token_start]))
        entities.append(Entity(role, mention.start, mention.end, mention.value, types[0], types))
    return to_speaker(text, entities)


def typed_entities(text: str, tagged: Sequence[Any], scene: Scene | None = None,
                   names: ObjectNames | None = None) -> list[Entity]:
    """The entity head's mentions (``TaggedEntity``: role, span, confidence) with the types
    their words name: those of the names table's last mention inside the span (the head noun
    of "the pen from the desk"), narrowed to the types the room holds where it holds some.

    Each mention's span is that name's, as the dataset's labels are (a label is a mention of
    the names table): "statue" of the head's "dog statue", "coffee mug" of its "mug", "box"
    of its "paper box". A span that overlaps no name ("the thingamajig") stays the head's.
    The confidence stays the head's, that of the words it tagged.

    In a room, what the robot holds decides what the words alone cannot:

    - holding an object, a place the words name is where it goes: where the head tags no
      receptacle, its origins (a place not after "from", "off" or "out of") are the
      receptacle; where it tags nothing at all, the rules' receptacles are taken ("take a step
      to the right to face the sink");
    - holding nothing, a command the head tags nothing in is a route, and the place it goes to
      (``placed_receptacle``: the last sentence's last mention that is no landmark) is where
      the target lies, the origin ("turn left to face the small night stand"); and a
      receptacle the words go to before they name a target or any word of picking up or
      placing is the origin too ("walk to the night stand by the bed").

    A name said as a verb ("turn around and stand in front of the toilet") is no mention."""
    room = scene is not None and scene.is_room
    held = scene.held if room else None
    if not tagged:
        if held is not None:
            return [e for e in find_entities(text, scene, names) if e.entity == "receptacle"]
        mentions = find_entities(text, scene, names) if room else []
        if not mentions:
            return []
        place, _ = placed_receptacle(token_spans(text), mentions)
        return [replace(place, entity="origin")]
    names = names or default_names()
    room_types = {o.type for o in scene.objects} if room else set()
    mentions = names.find(text)
    words = [t for t, _, _ in token_spans(text)]
    entities = []
    seen: set[tuple[str, int, int]] = set()
    for found in tagged:
        inside = [m for m in mentions if m.start < found.end and m.end > found.start]
        if inside and _said_as_verb(inside[-1], words):
            continue  # "turn around and stand in front of the toilet"
        types = inside[-1].in_room(room_types) if inside else ()
        name = inside[-1] if inside else found
        if (found.entity, name.start, name.end) in seen:
            continue  # two tagged pieces of one name ("coffee" and "mug"): one mention
        seen.add((found.entity, name.start, name.end))
        entities.append(Entity(found.entity, name.start, name.end, name.value,
                               types[0] if types else None, types,
                               round(float(found.confidence), 4), MODEL_EXTRACTOR))
    # a place the target is taken from is where it lies, whatever the head saw: "bring me
    # the remote from the couch", "i need the keys off the side table"
    entities = [replace(e, entity="origin") if e.entity == "receptacle"
                and _taken_from(text[:e.start].lower()) else e for e in entities]
    # A role the head named nowhere: the rules' mentions of that role that overlap none of
    # the head's, with the rules' extractor name ("move the pen from the night stand to the
    # desk" where the head saw no receptacle)
    absent = {"target", "receptacle"} - {e.entity for e in entities}
    if absent:
        taken = [(e.start, e.end) for e in entities]
        extra = [e for e in find_entities(text, scene, names) if e.entity in absent
                 and not any(e.start < end and e.end > start for start, end in taken)]
        entities = sorted(entities + extra, key=lambda e: e.start)
    entities = to_speaker(text, entities)
    if held is not None and not any(e.entity == "receptacle" for e in entities):
        entities = [replace(e, entity="receptacle") if e.entity == "origin"
                    and not _ends_with_cue(text[:e.start].lower(), _FROM_CUES) else e
                    for e in entities]
    elif held is None and room:
        entities = [replace(e, entity="origin") if e.entity == "receptacle"
                    and not _is_person(e)
                    and _goes_to_target(text, e, entities) else e for e in entities]
    return entities


def to_speaker(text: str, entities: list[Entity]) -> list[Entity]:
    """``entities`` with the person who speaks as the receptacle where the words send the
    target to them ("bring me the remote", "hand the keys to me", "bring it over here"): the
    receptacle is then the mention "me" (or "here") of type ``PERSON_TYPE``, and a place
    named as the receptacle is where the target lies, its origin ("give me the book on the
    table"), unless a word of putting down comes before it ("fetch the cup for me and put it
    on the table": the table, and no speaker)."""
    match = _TO_SPEAKER.search(text.lower())
    if match is None or any(_is_person(e) for e in entities):
        return entities
    tokens = token_spans(text)

    def put_before(entity: Entity) -> bool:
        return bool(_PUTTING & {t.lower() for t, _, end in tokens if end <= entity.start})

    if any(e.entity == "receptacle" and put_before(e) for e in entities):
        return entities
    group = next(i for i in range(1, 6) if match.group(i) is not None)
    start, end = match.span(group)
    speaker = Entity("receptacle", start, end, text[start:end], PERSON_TYPE, (PERSON_TYPE,))
    moved = [replace(e, entity="origin") if e.entity == "receptacle" else e for e in entities]
    return sorted(moved + [speaker], key=lambda e: e.start)


def _is_person(entity: Entity) -> bool:
    """Whether ``entity`` is the person who speaks ("me" of ``to_speaker``)."""
    return entity.object_types == (PERSON_TYPE,)


def _goes_to_target(text: str, place: Entity, entities: Sequence[Entity]) -> bool:
    """Whether the words go to ``place`` before anything is taken: no target named before
    it and no word of picking up or placing ("turn around and walk to the bed", with nothing
    held, goes to where the target lies)."""
    if any(e.entity == "target" and e.start < place.start for e in entities):
        return False
    before = {token for token, _, end in token_spans(text) if end <= place.start}
    return not (_PICKING | _PLACING) & before


def _said_as_verb(mention: Any, tokens: Sequence[str]) -> bool:
    """Whether a mention of a name that is also a verb is the verb: "stand" after "to", "and",
    "then" or at a sentence's start ("go to stand in front of the sink", "stand the goblet in
    the sink"), not "the night stand" or "the black stand"."""
    if mention.value.lower() not in _VERB_NAMES:
        return False
    before = tokens[mention.token_start - 1].lower() if mention.token_start > 0 else "."
    return before in _VERB_BEFORE or before in SENTENCE_STOPS


def _taken_from(before: str) -> bool:
    """Whether the words just before a mention say the target is taken from it: "from the",
    "off my", "out of the small", not "from the table to" (the couch of "from the table to
    the couch") nor "away from" or "back from" (the robot steps away from where it puts)."""
    words = before.replace(",", " ").split()
    for cue in _FROM_CUES:
        parts = cue.split()
        for skip in range(0, 3):
            end = len(words) - skip
            begin = end - len(parts)
            if begin < 0 or words[begin:end] != parts:
                continue
            if _AWAY & set(words[max(0, begin - 2):begin]):  # "away slightly from"
                return False
            return not any(w in _PLACE_WORDS for w in words[end:])
    return False


def _ends_with_cue(before: str, cues: Sequence[str]) -> bool:
    words = before.split()
    for cue in cues:
        parts = cue.split()
        for skip in range(0, 3):  # "on the", "in a", "from the small"
            end = len(words) - skip
            if end >= len(parts) and words[end - len(parts):end] == parts and all(
                    w in ("the", "a", "an", "this", "that", "your", "my", "its") or w.isalpha()
                    for w in words[end:]):
                return True
    return False


@dataclass(frozen=True)
class Grounding:
    """The objects a command means in a room, and whether to act or ask."""

    target: RoomObject | None
    receptacle: RoomObject | None
    origin: RoomObject | None  # where the words say the target is, if they say
    # role -> why that role's object needs asking, ready to be said to the person; an answer
    # asks only about the objects its plan acts on (``mmintent.serving.plans.room_decision``)
    reasons: dict[str, str] = field(default_factory=dict)
    candidates: dict[str, list[str]] = field(default_factory=dict)  # role -> ids to choose from
    rules: dict[str, str] = field(default_factory=dict)  # role -> the rule that chose
    notes: tuple[str, ...] = ()
    # where the words send the robot when they name no object a step is for and no origin
    # ("walk over to the desk"): the stand-in of a GoToLocation or RotateAgent
    # (``mmintent.serving.plans.plan_for_room``)
    place: RoomObject | None = None

    @property
    def decision(self) -> str:
        """``ask`` where any role's object is in doubt, else ``act``."""
        return "ask" if self.reasons else "act"

    @property
    def reason(self) -> str:
        """Every role's reason to ask, joined ('' for act)."""
        return "; ".join(self.reasons.values())

    def to_dict(self) -> dict[str, Any]:
        def brief(room_object: RoomObject | None) -> dict[str, str] | None:
            return None if room_object is None else {"id": room_object.id,
                                                    "type": room_object.type}
        return {"target": brief(self.target), "receptacle": brief(self.receptacle),
                "origin": brief(self.origin), "decision": self.decision, "reason": self.reason,
                "candidates": {k: list(v) for k, v in self.candidates.items()},
                "rules": dict(self.rules)}


def ground(text: str, scene: Scene, entities: Sequence[Entity] | None = None,
           cues: bool = True) -> Grounding:
    """The target, receptacle and origin of ``text`` in the room ``scene``; ``cues=False``
    leaves out the words' cues among several objects of one type (the nearest-object
    baseline)."""
    if entities is None:
        entities = find_entities(text, scene)
    spans = token_spans(text)
    by_role = {role: [e for e in entities if e.entity == role]
               for role in ("target", "receptacle", "origin")}
    agent = scene.agent.position
    reasons: dict[str, str] = {}
    candidates: dict[str, list[str]] = {}
    rules: dict[str, str] = {}

    held = scene.held
    target = None
    named_target = by_role["target"][0] if by_role["target"] else None
    if held is not None and (named_target is None or held.type in named_target.object_types):
        target, rules["target"] = held, "the held object"
    elif named_target is not None:
        named_target = narrowed(named_target, entities)
        # the target by its origin, then the nearest; no word cues (see the module's text)
        target = _choose("target", named_target, scene, set(),
                         origin_types_of(by_role) if cues else set(), reasons, candidates,
                         rules, on_or_by=True)
    receptacle = None
    if by_role["receptacle"]:
        named_receptacle, landmarks = placed_receptacle(spans, by_role["receptacle"])
        receptacle = _choose_placed("receptacle", narrowed(named_receptacle, entities),
                                    landmarks, entities, spans, scene, cues, reasons,
                                    candidates, rules, target)
    origin = None
    origin_types = origin_types_of(by_role)
    origins = [o for o in scene.objects if o.type in origin_types]
    if origins:  # the origin object nearest to the target (or to the agent)
        near = target.position if target is not None else agent
        origin = min(origins, key=lambda o: (math.dist(o.position, near), o.id))
    place = None
    if origin is None and (target is None or receptacle is None):
        place = _named_place(text, spans, scene, target, cues, reasons, candidates, rules)
    return Grounding(target, receptacle, origin, reasons, candidates, rules, place=place)


def _named_place(text: str, spans: list[tuple[str, int, int]], scene: Scene,
                 target: RoomObject | None, cues: bool, reasons: dict[str, str],
                 candidates: dict[str, list[str]], rules: dict[str, str]
                 ) -> RoomObject | None:
    """Where the words send the robot when they name neither the object a step is for nor
    its origin: "turn left and walk over to the wood desk", "face the toilet" while holding.
    Of every object the names table finds in the words (a type the room holds, not the
    target's), the place ``placed_receptacle`` picks (the last sentence naming one, its last
    mention that is no landmark), chosen among the room's objects of that type as any
    mention is; None where the words name no such object."""
    room_types = {o.type for o in scene.objects}
    mentions = []
    for mention in default_names().find(text):
        types = tuple(t for t in mention.in_room(room_types) if t in room_types)
        if types and not (target is not None and target.type in types):
            mentions.append(Entity(PLACE_ROLE, mention.start, mention.end, mention.value,
                                   types[0], types))
    if not mentions:
        return None
    named, landmarks = placed_receptacle(spans, mentions)
    return _choose_placed(PLACE_ROLE, named, landmarks, mentions, spans, scene, cues, reasons,
                          candidates, rules, target)


def _choose_placed(role: str, named: Entity, landmarks: Sequence[Entity],
                   mentions: Sequence[Entity], spans: list[tuple[str, int, int]], scene: Scene,
                   cues: bool, reasons: dict[str, str], candidates: dict[str, list[str]],
                   rules: dict[str, str], exclude: RoomObject | None) -> RoomObject | None:
    """The object of a place mention (the receptacle, or the place a route names) among the
    room's objects of its types: by its words' cues among ``mentions`` and by ``landmarks``
    (both left out without ``cues``), then the nearest; never ``exclude`` (the target)."""
    return _choose(role, named, scene, _near_words(spans, named, mentions) if cues else set(),
                   {t for m in landmarks for t in m.object_types} if cues else set(),
                   reasons, candidates, rules, exclude=exclude)


def placed_receptacle(spans: list[tuple[str, int, int]], mentions: Sequence[Entity]
                      ) -> tuple[Entity, list[Entity]]:
    """The receptacle mention that says where the object goes, and the landmarks that say
    which one: the last sentence with a receptacle mention holds it (a command walks past
    places before it names where the object goes); in that sentence a mention that follows
    another one after a relation ("the cabinet below the microwave", "the bin to the left of
    the toilet", "the desk, closest to the garbage can") is a landmark of the one before it,
    not the place; the place is the last mention that is no landmark."""
    sentence_of = _sentence_index(spans)
    last = max(sentence_of(m.start) for m in mentions)
    in_sentence = [m for m in mentions if sentence_of(m.start) == last]
    place, landmarks = in_sentence[0], []
    for previous, mention in zip(in_sentence, in_sentence[1:]):
        between = [w for w, start, _ in spans if previous.end <= start < mention.start]
        if _ends_with_cue(" ".join(w for w in between if w.isalpha()), _RELATION_CUES) \
                and not (_PLACING & set(between)):
            landmarks.append(mention)
        else:
            place, landmarks = mention, []
    return place, landmarks


def narrowed(entity: Entity, entities: Sequence[Entity]) -> Entity:
    """A name of several types ("the table") narrowed to the type an earlier mention named
    alone ("walk to the side table ... put the racket on the table"): the same object spoken
    of again, not any table of the room."""
    if len(entity.object_types) < 2:
        return entity
    for earlier in reversed([e for e in entities if e.end <= entity.start]):
        if len(earlier.object_types) == 1 and earlier.object_types[0] in entity.object_types:
            return replace(entity, object_type=earlier.object_types[0],
                           object_types=earlier.object_types)
    return entity


def _sentence_index(spans: list[tuple[str, int, int]]):
    """A function: character offset -> the index of its sentence in ``spans``' text."""
    stops = [start for w, start, _ in spans if w in SENTENCE_STOPS]
    return lambda offset: sum(1 for s in stops if s < offset)


def _near_words(spans: list[tuple[str, int, int]], entity: Entity,
                entities: Sequence[Entity] = ()) -> set[str]:
    """The words of the phrase of a mention where "top", "left" or "far" tell its objects
    apart: up to CUE_WINDOW words before it ("the top drawer"), and a phrase right after it
    that ends before any other mention ("the cabinet on the left", not the "top" of "the mug
    in the top drawer")."""
    inside = [i for i, (_, start, end) in enumerate(spans)
              if start >= entity.start and end <= entity.end]
    if not inside:
        return set()
    first, last = inside[0], inside[-1]
    others = {i for i, (_, start, _) in enumerate(spans)
              for e in entities if e is not entity and e.start == start}
    before = [w for w, _, _ in spans[max(0, first - CUE_WINDOW):first]]
    after = []
    for i in range(last + 1, min(len(spans), last + 1 + CUE_WINDOW)):
        if i in others or not spans[i][0].isalpha():
            break
        after.append(spans[i][0])
    else:
        if last + 1 + CUE_WINDOW in others:
            after = []
    if after and (last + 1 + len(after)) in others:
        after = []
    return set(before) | set(after)


def origin_types_of(by_role: dict[str, list[Entity]]) -> set[str]:
    """The types every origin mention may name."""
    return {t for entity in by_role["origin"] for t in entity.object_types}


def _named_types(entity: Entity) -> str:
    """The types a mention names, for a question: "Cart or Shelf" for "shelf"; a sliced type
    beside its whole one is left out ("apple" is "Apple", not "Apple or AppleSliced")."""
    types = [t for t in entity.object_types
             if not (t.endswith("Sliced") and t[:-len("Sliced")] in entity.object_types)]
    if len(types) <= 1:
        return types[0] if types else entity.object_type
    return ", ".join(types[:-1]) + " or " + types[-1]


def _choose(role: str, entity: Entity, scene: Scene, words: set[str], origin_types: set[str],
            reasons: dict[str, str], candidates: dict[str, list[str]], rules: dict[str, str],
            exclude: RoomObject | None = None, on_or_by: bool = False) -> RoomObject | None:
    """One object of the types ``entity`` names, by the module's rules. ``origin_types``
    are an origin's with ``on_or_by`` (every candidate on or by one of its objects counts), else
    landmarks' (the candidates nearest to one of their objects)."""
    agent = scene.agent.position
    pool = [o for o in scene.objects if o.type in entity.object_types and o is not exclude]
    if not entity.object_types:
        reasons[role] = f"which object is {entity.value!r}?"
        candidates[role] = []
        return None
    if not pool:
        reasons[role] = (f"no {PERSON_TYPE} in the scene: where should it go?"
                         if _is_person(entity) else f"no {_named_types(entity)} in the scene")
        candidates[role] = []
        return None
    if len(pool) == 1:
        rules[role] = (f"the person who speaks ({pool[0].id})" if pool[0].type == PERSON_TYPE
                       else f"the only {pool[0].type}")
        return pool[0]
    if _is_person(entity):  # no rule tells which of them spoke
        reasons[role] = (f"{len(pool)} people are in the scene: which one is "
                         f"{entity.value!r} ({', '.join(o.id for o in pool)})?")
        candidates[role] = [o.id for o in pool]
        return min(pool, key=lambda o: (math.dist(o.position, agent), o.id))
    chosen, rule = pool, ""
    origins = [o for o in scene.objects if o.type in origin_types and o.type not in
               entity.object_types]
    if origins:
        def to_origin(candidate: RoomObject) -> float:
            return min(math.dist(candidate.position, o.position) for o in origins)
        if on_or_by:
            # every candidate on or by an object of the origin's type, not only the nearest
            # to one: a counter's or a table's position is its middle, and a mug at one end
            # of it is as much on it as one at the middle
            near = [c for c in chosen if to_origin(c) <= ORIGIN_RADIUS_M]
        else:  # a landmark: "the cabinet below the microwave" is the one nearest to it
            nearest = min(to_origin(c) for c in chosen)
            near = [c for c in chosen if to_origin(c) <= min(nearest + TIE_MARGIN_M,
                                                              ORIGIN_RADIUS_M)]
        if near and len(near) < len(chosen):
            chosen, rule = near, f"the one by the {origins[0].type}"
            if len(near) == 1:
                rules[role] = rule
                return near[0]
    if len(chosen) > 1:
        cue = _word_cue(words, chosen, scene)
        if cue is not None:
            cue_rule, picked = cue
            rules[role] = (f"{rule}, " if rule else "") + cue_rule
            return picked
    ordered = sorted(chosen, key=lambda o: (math.dist(o.position, agent), o.id))
    nearest = math.dist(ordered[0].position, agent)
    tied = [o for o in ordered if math.dist(o.position, agent) - nearest < TIE_MARGIN_M]
    if len(tied) > 1 and not all(_side_by_side(o, ordered[0]) for o in tied):
        reasons[role] = (f"{len(tied)} {ordered[0].type} objects are equally near: which one "
                         f"({', '.join(o.id for o in tied)})?")
        candidates[role] = [o.id for o in tied]
        return ordered[0]
    rules[role] = (f"{rule}, " if rule else "") + (
        f"the nearest of {len(tied)} {ordered[0].type} side by side" if len(tied) > 1
        else f"the nearest of {len(ordered)} {ordered[0].type}")
    return ordered[0]


def _side_by_side(one: RoomObject, other: RoomObject) -> bool:
    """Whether two objects stand side by side: within ``SIDE_BY_SIDE_M`` of each other on the
    floor plan and, where both heights are known, at one level (a top and a bottom drawer are
    two places)."""
    if math.dist(one.position, other.position) > SIDE_BY_SIDE_M:
        return False
    return one.y is None or other.y is None or abs(one.y - other.y) <= SAME_LEVEL_M


def _word_cue(words: set[str], pool: list[RoomObject], scene: Scene
              ) -> tuple[str, RoomObject] | None:
    """The object the words' position cue picks among ``pool``, if they give one."""
    heights = [o for o in pool if o.y is not None]
    if words & set(_TOP) and len(heights) == len(pool):
        return "the highest (top)", max(pool, key=lambda o: (o.y, o.id))
    if words & set(_BOTTOM) and len(heights) == len(pool):
        return "the lowest (bottom)", min(pool, key=lambda o: (o.y, o.id))
    agent, heading = scene.agent.position, scene.agent.heading_deg
    if words & set(_LEFT) and not words & set(_RIGHT):
        return "the leftmost", min(pool, key=lambda o: (signed_turn_deg(agent, heading,
                                                                       o.position), o.id))
    if words & set(_RIGHT) and not words & set(_LEFT):
        return "the rightmost", max(pool, key=lambda o: (signed_turn_deg(agent, heading,
                                                                        o.position), o.id))
    if words & set(_FAR):
        return "the farthest", max(pool, key=lambda o: (math.dist(o.position, agent), o.id))
    return None


def grounded_features(scene: Scene, grounding: Grounding) -> tuple[SceneFeatureValues, list[str]]:
    """The scene features of a grounded room, with notes on what stood in for an object the
    words did not name: a target not named is taken at its origin if the words give one
    (where the person sends the robot), else at the agent; a receptacle not named, at the
    target (the model then sees it as near, which the commands that need no receptacle do
    not depend on)."""
    notes = []
    agent = scene.agent.position
    holding = scene.held is not None and grounding.target is scene.held
    if grounding.target is not None:
        target_at = grounding.target.position
    elif grounding.origin is not None:
        target_at = grounding.origin.position
        notes.append(f"no target named: its features are taken at {grounding.origin.id}, "
                     "where the words say it is")
    elif grounding.place is not None and not holding:
        target_at = grounding.place.position
        notes.append(f"no target named: its features are taken at {grounding.place.id}, "
                     "where the words send the robot")
    else:
        target_at = agent
        notes.append("no target named: its features are taken at the agent")
    if grounding.receptacle is not None:
        receptacle_at = grounding.receptacle.position
    elif grounding.place is not None and holding:
        receptacle_at = grounding.place.position
        notes.append(f"no receptacle named: its features are taken at {grounding.place.id}, "
                     "where the words send the robot")
    else:
        receptacle_at = agent if holding else target_at
        notes.append("no receptacle named: its features are taken at the target")
    return scene_features(agent, scene.agent.heading_deg, target_at, receptacle_at,
                          holding), notes
