"""Validation errors in words a person can act on: pydantic's errors as ``{"field",
"message", "type"}`` items naming the dotted field, what was expected and the value given.

The HTTP service answers 422 with them; ``parse_scene`` words a bad scene file with them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from mmintent.core.scene_features import SCENE_DIM, features_text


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


# pydantic's names of a union's branches, which it puts in an error's location
_UNION_TAGS = frozenset({"bool", "str", "int", "float", "none", "constrained-str"})
# The scene's own checks, whose messages already say what is wrong with which value.
_OWN_MESSAGES = ("duplicate_id", "both_forms", "holding_form", "unknown_id", "no_objects",
                 "missing_pair")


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
        loc = tuple(p for p in loc if not (isinstance(p, str) and (
            "[" in p or "(" in p or p in _UNION_TAGS)))
        field = field_path(loc) or root
        kind = str(error.get("type", ""))
        message = _MESSAGES.get(kind) or str(error.get("msg", "invalid value"))
        message = message.removeprefix("Value error, ").replace(" after validation", "")
        given = error.get("input")
        ctx = error.get("ctx") or {}
        if kind in ("too_short", "too_long") and field.endswith("features"):
            count = len(given) if isinstance(given, (list, tuple)) else "?"
            message = f"expected exactly {SCENE_DIM} numbers {features_text()}, got {count}"
        elif kind == "string_pattern_mismatch" and field.endswith(".id"):
            message = f"expected an id of 1 to 128 characters without spaces, got {_shown(given)}"
        elif kind == "too_long" and field.endswith("objects"):
            count = len(given) if isinstance(given, (list, tuple)) else "?"
            message = f"has {count} objects, at most {ctx.get('max_length')} are accepted"
        elif kind == "string_too_long" and isinstance(given, str):
            message = (f"has {len(given)} characters, at most {ctx.get('max_length')} "
                       f"are accepted")
        elif kind not in ("missing", "extra_forbidden", "value_error", "too_short",
                          "too_long", *_OWN_MESSAGES) and "input" in error:
            message = f"{message}, got {_shown(given)}"
        described.append({"field": field, "message": message, "type": kind})
    return described


def summarize_errors(described: Sequence[Mapping[str, str]]) -> str:
    """One line for a list of described errors: ``field: message; field: message``."""
    return "; ".join(
        f"{item['field']}: {item['message']}" if item["field"] else item["message"]
        for item in described
    )
