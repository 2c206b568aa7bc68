"""Reading JSON files with errors that name the file and what is wrong with it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mmintent.core.errors import DataError, MmintentError


def read_json(path: str | Path, what: str = "",
              error: type[MmintentError] = DataError) -> Any:
    """The parsed content of the JSON file at ``path``. A missing, unreadable or invalid file
    raises ``error`` with a message ``"[what ]<path>: <fault>"`` (e.g. ``what="scene file"``),
    with the line and column for invalid JSON."""
    path = Path(path)
    name = f"{what} {path}" if what else str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{name}: file not found") from None
    except IsADirectoryError:
        raise error(f"{name}: is a directory, expected a JSON file") from None
    except (OSError, UnicodeDecodeError) as fault:
        raise error(f"{name}: cannot read file ({fault})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as fault:
        raise error(
            f"{name}: invalid JSON at line {fault.lineno} column {fault.colno} ({fault.msg})"
        ) from None
