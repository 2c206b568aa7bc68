"""Reading JSON files with errors that name the file and what is wrong with it.

A JSON file is input like any other, so reading one is bounded: only a regular file is read
(never a FIFO, which would block, or a device such as /dev/zero, which never ends), at most
``max_bytes`` of it, and a document nested too deeply for the parser or with an integer of
hundreds of digits is refused like invalid JSON.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any

from mmintent.core.errors import DataError, MmintentError

MAX_JSON_BYTES = 256 * 2**20  # the largest JSON file read (a model's vocabulary is ~1 MB)


def _integer(text: str) -> int:
    if len(text.lstrip("-")) > 300:  # beyond any float; int() of thousands of digits is slow
        raise ValueError(f"an integer of {len(text.lstrip('-'))} digits is too large")
    return int(text)


def parse_json(text: str) -> Any:
    """``json.loads`` refusing integers of more than 300 digits (ValueError) and nesting too
    deep for the parser (RecursionError). NaN, Infinity and a decimal beyond float64
    (``1e400``, read as an infinity) pass, for every reader of numbers refuses them as not
    finite, naming the field."""
    return json.loads(text, parse_int=_integer)


def read_json(path: str | Path, what: str = "",
              error: type[MmintentError] = DataError, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """The parsed content of the JSON file at ``path``. A missing, unreadable, oversized or
    invalid file raises ``error`` with a message ``"[what ]<path>: <fault>"`` (e.g.
    ``what="scene file"``), with the line and column for invalid JSON."""
    path = Path(path)
    name = f"{what} {path}" if what else str(path)
    try:
        text = read_text_file(path, max_bytes)
    except FileNotFoundError:
        raise error(f"{name}: file not found") from None
    except IsADirectoryError:
        raise error(f"{name}: is a directory, expected a JSON file") from None
    except _NotRegular as fault:
        raise error(f"{name}: {fault}") from None
    except (OSError, UnicodeDecodeError) as fault:
        raise error(f"{name}: cannot read file ({fault})") from None
    try:
        return parse_json(text)
    except json.JSONDecodeError as fault:
        raise error(
            f"{name}: invalid JSON at line {fault.lineno} column {fault.colno} ({fault.msg})"
        ) from None
    except RecursionError:
        raise error(f"{name}: invalid JSON (nested too deeply)") from None
    except ValueError as fault:  # an integer of hundreds of digits
        raise error(f"{name}: invalid JSON ({fault})") from None


class _NotRegular(OSError):
    """The path is not a regular file, or one too large to read."""


def read_text_file(path: Path, max_bytes: int) -> str:
    """The UTF-8 text of the regular file ``path``, at most ``max_bytes``; _NotRegular for a
    FIFO, a device, a socket or a larger file (opened without blocking, so a FIFO never
    hangs the reader)."""
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        info = os.fstat(descriptor)
        if stat.S_ISDIR(info.st_mode):
            raise IsADirectoryError(path)
        if not stat.S_ISREG(info.st_mode):
            raise _NotRegular("not a regular file (a pipe, a device or a socket)")
        if info.st_size > max_bytes:
            raise _NotRegular(f"{info.st_size:,} bytes, more than the {max_bytes:,} read")
        with os.fdopen(descriptor, "rb", closefd=False) as stream:
            data = stream.read(max_bytes + 1)
    finally:
        os.close(descriptor)
    if len(data) > max_bytes:
        raise _NotRegular(f"more than the {max_bytes:,} bytes read")
    return data.decode("utf-8")
