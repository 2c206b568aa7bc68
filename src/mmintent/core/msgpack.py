"""A small msgpack reader: enough of the format for the files of a spaCy pipeline package
(thinc's model serialisation, spaCy's lookups), read without importing spaCy or srsly.

``unpack(data)`` gives dicts, lists, str, bytes, int, float, bool and None; a map with the keys
msgpack-numpy writes for an array (``nd``, ``type``, ``shape``, ``data``) becomes a read-only
``numpy.ndarray``. Extension types are refused (ValueError), as is anything truncated.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

_ARRAY_KEYS = {b"nd", b"type", b"kind", b"shape", b"data"}


def unpack(data: bytes) -> Any:
    """The value ``data`` encodes; ValueError if it is not msgpack this reader knows."""
    try:
        value, end = _value(memoryview(data), 0)
    except (IndexError, struct.error, UnicodeDecodeError) as error:
        raise ValueError(f"not a readable msgpack value ({error})") from None
    if end != len(data):
        raise ValueError(f"{len(data) - end} bytes after the msgpack value")
    return value


def _value(b: memoryview, i: int) -> tuple[Any, int]:
    c = b[i]
    i += 1
    if c <= 0x7F:
        return c, i
    if c >= 0xE0:
        return c - 0x100, i
    if c <= 0x8F:
        return _map(b, i, c & 0x0F)
    if c <= 0x9F:
        return _array(b, i, c & 0x0F)
    if c <= 0xBF:
        return _text(b, i, c & 0x1F)
    if c == 0xC0:
        return None, i
    if c in (0xC2, 0xC3):
        return c == 0xC3, i
    if c in (0xC4, 0xC5, 0xC6):
        size = 1 << (c - 0xC4)
        n = int.from_bytes(b[i:i + size], "big")
        i += size
        if i + n > len(b):
            raise IndexError("truncated bytes")
        return bytes(b[i:i + n]), i + n
    if c == 0xCA:
        return struct.unpack(">f", b[i:i + 4])[0], i + 4
    if c == 0xCB:
        return struct.unpack(">d", b[i:i + 8])[0], i + 8
    if 0xCC <= c <= 0xD3:
        size = 1 << ((c - 0xCC) % 4)
        if i + size > len(b):
            raise IndexError("truncated number")
        return int.from_bytes(b[i:i + size], "big", signed=c >= 0xD0), i + size
    if c in (0xD9, 0xDA, 0xDB):
        size = 1 << (c - 0xD9)
        return _text(b, i + size, int.from_bytes(b[i:i + size], "big"))
    if c in (0xDC, 0xDD, 0xDE, 0xDF):
        size = 2 if c in (0xDC, 0xDE) else 4
        count = int.from_bytes(b[i:i + size], "big")
        return (_array if c <= 0xDD else _map)(b, i + size, count)
    raise ValueError(f"msgpack type 0x{c:02x} at byte {i - 1} is not read here")


def _text(b: memoryview, i: int, n: int) -> tuple[str, int]:
    if i + n > len(b):
        raise IndexError("truncated string")
    return str(b[i:i + n], "utf8"), i + n


def _array(b: memoryview, i: int, n: int) -> tuple[list, int]:
    out = []
    for _ in range(n):
        value, i = _value(b, i)
        out.append(value)
    return out, i


def _map(b: memoryview, i: int, n: int) -> tuple[Any, int]:
    out = {}
    for _ in range(n):
        key, i = _value(b, i)
        out[key], i = _value(b, i)
    if out.keys() >= {b"nd", b"type", b"shape", b"data"} and out.keys() <= _ARRAY_KEYS \
            and out[b"nd"] is True:
        array = np.frombuffer(out[b"data"], dtype=np.dtype(out[b"type"]))
        return array.reshape(out[b"shape"]), i
    return out, i
