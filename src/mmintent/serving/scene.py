"""The scene a robot perceives, as a validated contract, and its 4-d scene features.

A scene is the agent's pose, whether it holds the target, and the target and receptacle with
their ALFRED types and positions, all in ALFRED's horizontal plane (x, z in metres, heading in
degrees, 0 facing +z, 90 facing +x; see ``mmintent.core.geometry``). ``Scene.features()`` turns it
into the model's 4 scene features with the same ``geometry.scene_features`` as the dataset, so
training and serving cannot drift apart.

The pydantic models here are the single source of the format: the HTTP service validates
request bodies with them, ``load_scene`` validates files with them, and the shipped JSON
Schema (``schemas/scene.schema.json``) is generated from them (``python -m mmintent.serving.scene``).
Numbers must be finite JSON numbers (no NaN, no infinity, no strings, no booleans); unknown
fields are refused so that a misspelt field never passes silently.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from mmintent.core.errors import DataError
from mmintent.core.geometry import scene_features
from mmintent.core.inputs import (FEATURE_NAMES, MAX_COORDINATE_M, MAX_HEADING_DEG,
                                  features_problem)
from mmintent.core.jsonfiles import read_json

SCHEMA_FILE = Path(__file__).parent / "schemas" / "scene.schema.json"
SCHEMA_ID = "https://mmintent.invalid/schemas/scene.schema.json"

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


def check_features(values: list[float]) -> list[float]:
    """Refuse feature vectors that no scene can produce (``core.inputs.features_problem``):
    negative distances or distances over MAX_DISTANCE_M, a bearing outside [0, 180]."""
    problem = features_problem(values)
    if problem is not None:
        raise ValueError(problem)
    return values


# The 4 scene features given directly: [d(agent, target), d(agent, receptacle),
# d(target, receptacle), bearing to the next object], metres and degrees.
SceneFeatures = Annotated[
    list[FiniteNumber],
    Field(
        strict=True,
        min_length=4,
        max_length=4,
        description="[agent_target_m, agent_receptacle_m, target_receptacle_m, bearing_deg]",
        examples=[[0.3, 2.1, 2.0, 95.0]],
    ),
    AfterValidator(check_features),
]
_FEATURES = TypeAdapter(SceneFeatures)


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

    def features(self) -> tuple[float, float, float, float]:
        """The 4 scene features of the dataset (DATASET.md): distances agent-target,
        agent-receptacle, target-receptacle, and the bearing to the next object."""
        return scene_features(
            self.agent.position,
            self.agent.heading_deg,
            self.target.position,
            self.receptacle.position,
            self.holding,
        )


def field_path(loc: Iterable[Any]) -> str:
    """A pydantic error location as a dotted field path: ``("scene", "agent", "x")`` ->
    ``scene.agent.x``, list indices in brackets: ``items[2].text``."""
    path = ""
    for part in loc:
        if isinstance(part, int):
            path += f"[{part}]"
        else:
            path += f".{part}" if path else str(part)
    return path


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


# Plain-words messages for pydantic's error types; the rest keep pydantic's message.
_MESSAGES = {
    "missing": "field required",
    "extra_forbidden": "unknown field (not part of the format)",
    "float_type": "expected a number",
    "finite_number": "expected a finite number (not NaN or infinity)",
    "bool_type": "expected true or false",
    "string_type": "expected a string",
    "int_type": "expected an integer",
    "list_type": "expected a list",
    "model_type": "expected a JSON object",
    "model_attributes_type": "expected a JSON object",
    "dict_type": "expected a JSON object",
    "string_pattern_mismatch": "expected an ALFRED object type such as Book or CounterTop "
                               "(a letter, then letters, digits or _)",
}


def describe_errors(
    errors: Sequence[Mapping[str, Any]], skip_prefix: int = 0, root: str = "body"
) -> list[dict[str, str]]:
    """Turn pydantic's errors into ``{"field", "message", "type"}`` items a person can act
    on: the dotted field, what was expected and the offending value. ``skip_prefix`` drops
    leading location parts (FastAPI's ``body``); ``root`` names the whole input."""
    described = []
    for error in errors:
        loc = tuple(error.get("loc", ()))[skip_prefix:]
        # pydantic puts union branch names in the location (e.g. ``list[...]``); drop them
        loc = tuple(p for p in loc if not (isinstance(p, str) and ("[" in p or "(" in p)))
        field = field_path(loc) or root
        kind = str(error.get("type", ""))
        message = _MESSAGES.get(kind) or str(error.get("msg", "invalid value"))
        message = message.removeprefix("Value error, ").replace(" after validation", "")
        given = error.get("input")
        ctx = error.get("ctx") or {}
        if kind in ("too_short", "too_long") and field.endswith("features"):
            count = len(given) if isinstance(given, (list, tuple)) else "?"
            message = (f"expected exactly 4 numbers [{', '.join(FEATURE_NAMES)}], "
                       f"got {count}")
        elif kind == "string_too_long" and isinstance(given, str):
            message = (f"has {len(given)} characters, at most {ctx.get('max_length')} "
                       f"are accepted")
        elif kind not in ("missing", "extra_forbidden", "value_error", "too_short",
                          "too_long") and "input" in error:
            message = f"{message}, got {_shown(given)}"
        described.append({"field": field, "message": message, "type": kind})
    return described


def summarize_errors(described: Sequence[Mapping[str, str]]) -> str:
    """One line for a list of described errors: ``field: message; field: message``."""
    return "; ".join(
        f"{item['field']}: {item['message']}" if item["field"] else item["message"]
        for item in described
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


def parse_features(values: Sequence[Any], source: str = "features") -> tuple[float, ...]:
    """Validate 4 scene features given directly (finite, distances >= 0, bearing in
    [0, 180]); DataError names ``source``."""
    try:
        data = list(values) if isinstance(values, (list, tuple)) else values
        checked = _FEATURES.validate_python(data)
    except ValidationError as error:
        described = describe_errors(error.errors(), root=source)
        for item in described:
            if item["field"].startswith("["):
                item["field"] = source + item["field"]
        raise DataError(summarize_errors(described)) from None
    return tuple(checked)


def parse_features_text(text: str) -> tuple[float, ...]:
    """Parse ``--features a,b,c,d``: 4 comma-separated finite numbers."""
    parts = [part.strip() for part in text.split(",")]
    if len(parts) != 4:
        raise DataError(
            f"--features: expected 4 comma-separated numbers "
            f"({','.join(FEATURE_NAMES)}), got {len(parts)} in {text!r}"
        )
    values = []
    for name, part in zip(FEATURE_NAMES, parts):
        try:
            value = float(part)
        except ValueError:
            raise DataError(f"--features: {name} must be a number, got {part!r}") from None
        if not math.isfinite(value):
            raise DataError(f"--features: {name} must be a finite number, got {part!r}")
        values.append(value)
    return parse_features(values, source="--features")


def scene_json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of the scene format, generated from ``Scene``."""
    schema = Scene.model_json_schema()
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        **schema,
        "description": (
            "The scene a robot perceives when a command is given, in ALFRED's horizontal "
            "plane: positions (x, z) in metres, heading in degrees (0 faces +z, 90 faces +x). "
            f"Numbers must be finite, positions within +-{MAX_COORDINATE_M:g} m. See "
            "docs/scene-format.md."
        ),
    }


def schema_text() -> str:
    """The shipped schema file's exact content."""
    return json.dumps(scene_json_schema(), indent=2, sort_keys=False) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m mmintent.serving.scene [--check]``: write (or check) schemas/scene.schema.json."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args == ["--check"]:
        current = SCHEMA_FILE.read_text(encoding="utf-8") if SCHEMA_FILE.exists() else ""
        if current != schema_text():
            print(f"{SCHEMA_FILE} is out of date: run python -m mmintent.serving.scene", file=sys.stderr)
            return 1
        print(f"{SCHEMA_FILE} is up to date")
        return 0
    if args:
        print("usage: python -m mmintent.serving.scene [--check]", file=sys.stderr)
        return 2
    SCHEMA_FILE.parent.mkdir(parents=True, exist_ok=True)
    SCHEMA_FILE.write_text(schema_text(), encoding="utf-8")
    print(f"wrote {SCHEMA_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
