"""The scene a robot perceives, as a validated contract, and its scene features.

A scene is the agent's pose, whether it holds the target, and the target and receptacle with
their ALFRED types and positions, all in ALFRED's horizontal plane (x, z in metres, heading in
degrees, 0 facing +z, 90 facing +x; see ``mmintent.core.geometry``). ``Scene.features()``
turns it into the model's scene features (``mmintent.core.scene_features``) with the same
``geometry.scene_features`` as the dataset, so training and serving cannot drift apart.

The pydantic models here are the single source of the format: the HTTP service validates
request bodies with them, ``load_scene`` validates files with them, and the shipped JSON
Schema (``schemas/scene.schema.json``) is generated from them (``mmintent.serving.schema``).
Numbers must be finite JSON numbers (no NaN, no infinity, no strings, no booleans); unknown
fields are refused so that a misspelt field never passes silently.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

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

__all__ = ["FEATURE_NAMES", "Agent", "FiniteNumber", "ObjectType", "Scene", "SceneFeatures",
           "SceneObject", "load_scene", "parse_features", "parse_scene"]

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


class Scene(_Strict):
    """What the robot perceives when the command is given."""

    model_config = ConfigDict(
        strict=True,
        extra="forbid",
        frozen=True,
        title="mmintent scene",
        json_schema_extra={
            "examples": [
                {
                    "agent": {"x": 0.0, "z": 0.0, "heading_deg": 0.0},
                    "holding": False,
                    "target": {"type": "Book", "x": 0.3, "z": -0.1},
                    "receptacle": {"type": "Shelf", "x": -1.5, "z": 2.0},
                }
            ]
        },
    )

    agent: Agent
    holding: bool = Field(
        strict=True,
        description="whether the agent holds the target; a held target is at the agent's "
                    "position, whatever target.x and target.z say",
    )
    target: SceneObject = Field(description="the object to pick up (or being carried)")
    receptacle: SceneObject = Field(description="the object to put the target on or in")

    def features(self) -> SceneFeatureValues:
        """The scene features of the dataset (``mmintent.core.scene_features``), computed by
        the same ``geometry.scene_features`` as the dataset builder."""
        return scene_features(
            self.agent.position,
            self.agent.heading_deg,
            self.target.position,
            self.receptacle.position,
            self.holding,
        )


def parse_scene(data: Any, source: str = "scene") -> Scene:
    """Validate an already-decoded JSON value as a scene; DataError names ``source`` and the
    fields at fault."""
    try:
        return Scene.model_validate(data)
    except ValidationError as error:
        described = describe_errors(error.errors(), root="")
        raise DataError(f"{source}: {summarize_errors(described)}") from None


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene JSON file; DataError names the file, the field and what
    was expected (a missing file, invalid JSON with its line and column, a bad field)."""
    path = Path(path)
    data = read_json(path, what="scene file")
    return parse_scene(data, source=f"scene file {path}")




def parse_features(values: Any, source: str = "features") -> SceneFeatureValues:
    """Validate scene features given directly (``SCENE_DIM`` finite numbers, each in the range
    of the feature table); DataError names ``source``, the feature and the value."""
    if isinstance(values, SceneFeatureValues):
        return values
    return check_feature_values(values, source)
