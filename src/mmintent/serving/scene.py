"""The scene a robot perceives, as a validated contract, and its scene features.

A scene is the agent's pose and the objects around it, all in ALFRED's horizontal plane (x, z
in metres, heading in degrees, 0 facing +z, 90 facing +x; see ``mmintent.core.geometry``), in
one of two forms:

- a room: ``objects``, every object the robot sees (``{"id", "type", "x", "z"}``, optional
  ``"y"``), and ``holding``, null or the id of the held object; which objects a command means
  is found from its words (``mmintent.serving.grounding``);
- the two objects of the command: ``target`` and ``receptacle`` (types and positions) and
  ``holding``, true or false.

``Scene.features()`` turns the two-object form into the model's scene features
(``mmintent.core.scene_features``) with the same ``geometry.scene_features`` as the dataset, so
training and serving cannot drift apart; a room gets them once its objects are grounded.

The pydantic models here are the single source of the format: the HTTP service validates
request bodies with them, ``load_scene`` validates files with them, and the shipped JSON
Schema (``schemas/scene.schema.json``) is generated from them (``mmintent.serving.schema``).
Numbers must be finite JSON numbers (no NaN, no infinity, no strings, no booleans); unknown
fields are refused so that a misspelt field never passes silently.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    AfterValidator, BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

from mmintent.core.errors import DataError
from mmintent.core.geometry import scene_features
from mmintent.core.inputs import MAX_COORDINATE_M, MAX_HEADING_DEG
from mmintent.core.jsonfiles import read_json
from mmintent.core.scene_features import (
    FEATURE_NAMES,
    SCENE_DIM,
    SceneFeatureValues,
    check_feature_values,
    features_text,
    range_problem,
)
from mmintent.serving.messages import describe_errors, summarize_errors

__all__ = ["DEFAULT_MAX_OBJECTS", "FEATURE_NAMES", "Agent", "FiniteNumber", "ObjectType",
           "RoomObject", "Scene", "SceneFeatures", "SceneObject", "load_scene", "parse_features",
           "parse_scene", "scene_model"]

DEFAULT_MAX_OBJECTS = 500  # objects a room may hold (mmintent serve --max-objects changes it)

# A finite JSON number: an int or a float, never NaN, an infinity, a string or a boolean.
FiniteNumber = Annotated[float, Field(strict=True, allow_inf_nan=False)]

# A position coordinate in metres within +-MAX_COORDINATE_M.
Coordinate = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-MAX_COORDINATE_M,
                                    le=MAX_COORDINATE_M)]

# An ALFRED object type such as ``Book``, ``CounterTop`` or ``ButterKnife``.
ObjectType = Annotated[
    str,
    Field(
        strict=True,
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z][A-Za-z0-9_]*$",
        description="ALFRED object type, e.g. Book, Shelf, CounterTop (letters, digits, _)",
        examples=["Book"],
    ),
]


# An object's id in a room: any short string without spaces, unique in the room.
ObjectIdText = Annotated[
    str,
    Field(
        strict=True,
        min_length=1,
        max_length=128,
        pattern=r"^[^\s]+$",
        description="the object's id, unique in the room (1 to 128 characters, no spaces), "
                    "e.g. Pen_3 or the robot's own id",
        examples=["Pen_3"],
    ),
]


def _in_range(values: list[float]) -> SceneFeatureValues:
    """Refuse feature vectors that no scene can produce (the ranges of the feature table);
    the checked vector goes on by name, so nothing after the entry checks it again."""
    problem = range_problem(values)
    if problem is not None:
        raise ValueError(problem)
    return SceneFeatureValues(*values)


# The scene features given directly, in the order of the feature table.
SceneFeatures = Annotated[
    list[FiniteNumber],
    Field(
        strict=True,
        min_length=SCENE_DIM,
        max_length=SCENE_DIM,
        description=features_text(),
        examples=[[0.3, 2.1, 2.0, 95.0]],
    ),
    AfterValidator(_in_range),
]


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", frozen=True)


class Agent(_Strict):
    """The agent's pose."""

    x: Coordinate = Field(description="x position, metres (ALFRED coordinates)")
    z: Coordinate = Field(description="z position, metres (ALFRED coordinates)")
    heading_deg: FiniteNumber = Field(
        ge=-MAX_HEADING_DEG, le=MAX_HEADING_DEG,
        description="heading in degrees: 0 faces +z, 90 faces +x (ALFRED rotation); "
                    "taken modulo 360",
    )

    @property
    def position(self) -> tuple[float, float]:
        return (self.x, self.z)


class SceneObject(_Strict):
    """An object of the scene: its ALFRED type and position."""

    type: ObjectType
    x: Coordinate = Field(description="x position, metres (ALFRED coordinates)")
    z: Coordinate = Field(description="z position, metres (ALFRED coordinates)")

    @property
    def position(self) -> tuple[float, float]:
        return (self.x, self.z)


class RoomObject(_Strict):
    """One object of a room: its id, ALFRED type and position."""

    id: ObjectIdText
    type: ObjectType
    x: FiniteNumber = Field(description="x position, metres (ALFRED coordinates)")
    z: FiniteNumber = Field(description="z position, metres (ALFRED coordinates)")
    y: FiniteNumber | None = Field(
        default=None, description="height, metres (optional; 'top' and 'bottom' use it)")

    @property
    def position(self) -> tuple[float, float]:
        return (self.x, self.z)


_BOTH_FORMS = ("give either objects (a room) or target and receptacle (the command's two "
               "objects), not both")


class Scene(_Strict):
    """What the robot perceives when the command is given: a room (``objects``) or the
    command's two objects (``target`` and ``receptacle``)."""

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        frozen=True,
        title="mmintent scene",
        json_schema_extra={
            # The two forms (ids unique and holding one of them are checked beyond the schema)
            "oneOf": [
                {"title": "a room", "required": ["objects"],
                 "properties": {"holding": {"type": ["string", "null"]}},
                 "not": {"anyOf": [{"required": ["target"]}, {"required": ["receptacle"]}]}},
                {"title": "the command's two objects",
                 "required": ["target", "receptacle", "holding"],
                 "properties": {"holding": {"type": "boolean"}},
                 "not": {"required": ["objects"]}},
            ],
            "examples": [
                {
                    "agent": {"x": 0.0, "z": 0.0, "heading_deg": 0.0},
                    "holding": None,
                    "objects": [
                        {"id": "Book_1", "type": "Book", "x": 0.3, "z": -0.1},
                        {"id": "Book_2", "type": "Book", "x": 2.1, "z": 1.4},
                        {"id": "Shelf_1", "type": "Shelf", "x": -1.5, "z": 2.0, "y": 1.2},
                    ],
                },
                {
                    "agent": {"x": 0.0, "z": 0.0, "heading_deg": 0.0},
                    "holding": False,
                    "target": {"type": "Book", "x": 0.3, "z": -0.1},
                    "receptacle": {"type": "Shelf", "x": -1.5, "z": 2.0},
                },
            ]
        },
    )

    agent: Agent
    objects: list[RoomObject] | None = Field(
        default=None, max_length=DEFAULT_MAX_OBJECTS,
        description=f"every object the robot sees, ids unique (a room; at most "
                    f"{DEFAULT_MAX_OBJECTS} by default); or give target and receptacle")
    target: SceneObject | None = Field(
        default=None, description="the object to pick up (or being carried); with receptacle, "
                                  "instead of objects")
    receptacle: SceneObject | None = Field(
        default=None, description="the object to put the target on or in; with target")
    holding: bool | ObjectIdText | None = Field(
        default=None,
        description="in a room: null, or the id of the object the agent holds; with target "
                    "and receptacle: whether the agent holds the target (true or false), a held "
                    "target being at the agent's position whatever target.x and target.z say")

    @model_validator(mode="after")
    def _one_form(self) -> Scene:
        """The checks across fields, each error at the field it is about."""
        problems: list[tuple[tuple, str, str, dict]] = []  # (loc, type, message, context)
        if self.objects is not None:
            for role in ("target", "receptacle"):
                if getattr(self, role) is not None:
                    problems.append(((role,), "both_forms", _BOTH_FORMS, {}))
            first: dict[str, int] = {}
            for index, room_object in enumerate(self.objects):
                if room_object.id in first:
                    problems.append((("objects", index, "id"), "duplicate_id",
                                     "duplicate id '{id}' (also objects[{first}])",
                                     {"id": room_object.id, "first": first[room_object.id]}))
                first.setdefault(room_object.id, index)
            if isinstance(self.holding, bool):
                problems.append((("holding",), "holding_form",
                                 "in a room, holding is null or the id of the held object, "
                                 "not {value}", {"value": str(self.holding).lower()}))
            elif self.holding is not None and self.holding not in first:
                problems.append((("holding",), "unknown_id",
                                 "'{id}' is not the id of an object in objects",
                                 {"id": self.holding}))
        elif self.target is None and self.receptacle is None:
            problems.append(((), "no_objects", "the scene has no objects: give objects (a "
                             "room), or target and receptacle", {}))
        else:
            for role in ("target", "receptacle"):
                if getattr(self, role) is None:
                    problems.append(((role,), "missing", "field required", {}))
            if self.holding is None:
                problems.append((("holding",), "missing", "field required", {}))
            elif not isinstance(self.holding, bool):
                problems.append((("holding",), "holding_form",
                                 "with target and receptacle, holding is true or false, not "
                                 "'{value}'", {"value": self.holding}))
        if problems:
            raise ValidationError.from_exception_data("Scene", [
                InitErrorDetails(type=PydanticCustomError(kind, message, context), loc=loc,
                                 input=None)
                for loc, kind, message, context in problems])
        return self

    @property
    def is_room(self) -> bool:
        """Whether the scene is a room (``objects``) rather than the command's two objects."""
        return self.objects is not None

    @property
    def held(self) -> RoomObject | None:
        """In a room, the object the agent holds, or None."""
        if not self.is_room or self.holding is None:
            return None
        return next(o for o in self.objects if o.id == self.holding)

    def features(self) -> SceneFeatureValues:
        """The scene features of the dataset (``mmintent.core.scene_features``), computed by
        the same ``geometry.scene_features`` as the dataset builder. A room has none until its
        objects are grounded (``mmintent.serving.grounding``)."""
        if self.is_room:
            raise DataError("a room's scene features need the command's objects: ground the "
                            "command first (mmintent.serving.grounding)")
        return scene_features(
            self.agent.position,
            self.agent.heading_deg,
            self.target.position,
            self.receptacle.position,
            self.holding,
        )


def scene_model(max_objects: int = DEFAULT_MAX_OBJECTS) -> type[Scene]:
    """The scene model whose rooms hold at most ``max_objects`` objects (``Scene`` itself for
    the default)."""
    if max_objects == DEFAULT_MAX_OBJECTS:
        return Scene
    if not isinstance(max_objects, int) or isinstance(max_objects, bool) or max_objects < 1:
        raise DataError(f"max objects must be a positive integer, got {max_objects!r}")
    return _limited_scene(max_objects)


def _limited_scene(max_objects: int) -> type[Scene]:
    return create_model(
        "Scene", __base__=Scene,
        objects=(list[RoomObject] | None, Field(
            default=None, max_length=max_objects,
            description=f"every object the robot sees, ids unique (a room; at most "
                        f"{max_objects}); or give target and receptacle")))


def parse_scene(data: Any, source: str = "scene",
                max_objects: int = DEFAULT_MAX_OBJECTS) -> Scene:
    """Validate an already-decoded JSON value as a scene; DataError names ``source`` and the
    fields at fault."""
    try:
        return scene_model(max_objects).model_validate(data)
    except ValidationError as error:
        described = describe_errors(error.errors(), root="")
        raise DataError(f"{source}: {summarize_errors(described)}") from None


def load_scene(path: str | Path, max_objects: int = DEFAULT_MAX_OBJECTS) -> Scene:
    """Read and validate a scene JSON file; DataError names the file, the field and what
    was expected (a missing file, invalid JSON with its line and column, a bad field)."""
    path = Path(path)
    data = read_json(path, what="scene file")
    return parse_scene(data, source=f"scene file {path}", max_objects=max_objects)




def parse_features(values: Any, source: str = "features") -> SceneFeatureValues:
    """Validate scene features given directly (``SCENE_DIM`` finite numbers, each in the range
    of the feature table); DataError names ``source``, the feature and the value."""
    if isinstance(values, SceneFeatureValues):
        return values
    return check_feature_values(values, source)
