"""The input rules every entry point applies alike: the HTTP service, ``predict``, the dataset
builder and ``evaluate``. A command or a scene that the service would refuse is refused (or,
in a dataset, skipped with its reason) everywhere, so that no model is trained or scored on
input it could never be asked about.

Numbers: no indoor scene is 10 km across. The bounds keep every derived distance and every
standardised feature far inside float32, where the models compute; a coordinate of 1e200 or
a feature of 1e39 would otherwise become infinite there and make NaN confidences.
"""

from __future__ import annotations

import math
from typing import Any

MAX_COORDINATE_M = 10_000.0  # |x|, |z| of a position, metres
MAX_DISTANCE_M = 30_000.0  # a distance feature; more than any two in-range positions are apart
MAX_HEADING_DEG = 1_000_000.0  # |heading| in degrees (taken modulo 360)
MAX_TEXT_CHARS = 1000  # the longest command, in characters (the service's default limit)


def command_problem(text: Any, max_chars: int | None = MAX_TEXT_CHARS) -> str | None:
    """What is wrong with ``text`` as a command (not a string, empty or whitespace only, no
    letter or digit, longer than ``max_chars``), or None when it is a usable command."""
    if not isinstance(text, str):
        return f"expected a string, got {type(text).__name__}"
    if not text.strip():
        return "the command is empty or whitespace only"
    if not any(character.isalnum() for character in text):
        return "the command has no words (no letter or digit)"
    if max_chars is not None and len(text) > max_chars:
        return f"the command has {len(text)} characters, at most {max_chars} are accepted"
    return None


def coordinate_problem(value: float) -> str | None:
    """What is wrong with ``value`` as a position coordinate in metres, or None."""
    if not math.isfinite(value):
        return f"{value} is not a finite number"
    if abs(value) > MAX_COORDINATE_M:
        return f"{value:g} m is beyond the +-{MAX_COORDINATE_M:g} m accepted"
    return None

