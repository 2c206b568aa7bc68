"""The shipped JSON Schema of the scene format (``schemas/scene.schema.json``), generated from
the pydantic models of ``mmintent.serving.scene``: ``python -m mmintent.serving.schema`` writes
it, ``--check`` tells whether the shipped file is up to date."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mmintent.core.inputs import MAX_COORDINATE_M
from mmintent.serving.scene import Scene

SCHEMA_FILE = Path(__file__).parent / "schemas" / "scene.schema.json"
SCHEMA_ID = "https://mmintent.invalid/schemas/scene.schema.json"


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
    """``python -m mmintent.serving.schema [--check]``: write (or check)
    schemas/scene.schema.json."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args == ["--check"]:
        current = SCHEMA_FILE.read_text(encoding="utf-8") if SCHEMA_FILE.exists() else ""
        if current != schema_text():
            print(f"{SCHEMA_FILE} is out of date: run python -m mmintent.serving.schema",
                  file=sys.stderr)
            return 1
        print(f"{SCHEMA_FILE} is up to date")
        return 0
    if args:
        print("usage: python -m mmintent.serving.schema [--check]", file=sys.stderr)
        return 2
    SCHEMA_FILE.parent.mkdir(parents=True, exist_ok=True)
    SCHEMA_FILE.write_text(schema_text(), encoding="utf-8")
    print(f"wrote {SCHEMA_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
