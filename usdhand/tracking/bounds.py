"""How much of a tracking file is read, how it is read, and how its errors name a place.

A recording is refused before it is read when the file is larger than
:data:`MAX_FILE_BYTES`, before it is parsed when its JSON nests deeper than
:data:`MAX_DEPTH` (counted on the bytes), and while it is read when it holds more than
:data:`MAX_FRAMES` frames (or CSV rows than :data:`MAX_ROWS`). The bytes are read with
:func:`usdhand.io.confine.read_regular` (a regular file only, never a FIFO or a device, at
most the size it had when opened).
"""
from __future__ import annotations

import json
import os
import reprlib
from pathlib import Path

import numpy as np

from usdhand.errors import TrackingError
from usdhand.io.confine import ConfinementError, read_regular

MAX_FILE_BYTES = 1 << 29
"""Largest tracking file read: 512 MiB (a quarter of an hour of 90 Hz OpenXR JSON, about
5 kB a frame)."""
MAX_FRAMES = 400_000
"""Most frames a recording may hold (74 minutes at 90 Hz): what bounds the arrays of a
compact CSV or MediaPipe file."""
MAX_ROWS = MAX_FRAMES * 26
"""Most data rows of a CSV recording (26 OpenXR joints per frame)."""
MAX_DEPTH = 8
"""Deepest JSON nesting accepted (the formats need 6: the file, its frames, a frame, its
joints, a joint, a vector)."""
POSITION_RANGE = 1e4
"""Largest coordinate (metres) of a joint: a tracker's reference space is a room, not a
planet; farther is a broken recording (and would overflow the fit's squares)."""
MAX_NAME = 60
"""Characters of a name shown in a message (longer ones are cut)."""


def shown(value: object) -> str:
    """A value from the file for a one-line message: printable, at most :data:`MAX_NAME`
    characters."""
    text = value if isinstance(value, str) else reprlib.repr(value)
    text = text if text.isprintable() else repr(text)
    return text if len(text) <= MAX_NAME else text[:MAX_NAME - 3] + "..."


def located(path: str, frame: int | None = None, time: float | None = None,
            joint: str | None = None) -> str:
    """The start of a message naming the file, the frame (index and time) and the joint."""
    parts = [str(path)]
    if frame is not None:
        parts.append(f"frame {frame}" + (f" (time {time:g} s)" if time is not None else ""))
    if joint is not None:
        parts.append(f"joint {shown(joint)}")
    return ": ".join(parts)


def read_bytes(path: str | os.PathLike) -> bytes:
    """The bytes of the tracking file ``path`` (a regular file of at most
    :data:`MAX_FILE_BYTES`), else a :class:`TrackingError` naming it."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    try:
        return read_regular(p, str(p), limit=MAX_FILE_BYTES)
    except ConfinementError as exc:
        raise TrackingError(str(exc)) from None


def _no_duplicates(pairs: list[tuple[str, object]]) -> dict:
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        key = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise _Duplicate(key)
    return out


class _Duplicate(Exception):
    def __init__(self, key: str):
        self.key = key


_STRUCTURE = np.zeros(256, dtype=bool)
_STRUCTURE[list(b'"[]{}')] = True
_CHUNK = 1 << 24


def json_depth(data: bytes) -> int:
    """The deepest nesting of arrays and objects in the JSON text ``data``, counted on its
    bytes (brackets inside strings ignored: escaped backslashes and quotes are blanked
    first) in chunks, so no parser recursion and a few times :data:`_CHUNK` of memory."""
    if b"\\" in data:
        data = data.replace(b"\\\\", b"__").replace(b'\\"', b"__")
    deepest, depth, in_string = 0, 0, False
    for start in range(0, len(data), _CHUNK):
        chunk = np.frombuffer(data, np.uint8, min(_CHUNK, len(data) - start), start)
        b = chunk[_STRUCTURE[chunk]]  # quotes and brackets only
        if not len(b):
            continue
        inside = (np.cumsum(b == ord('"')) % 2 == 1) != in_string
        folded = b | 0x20  # '[' -> '{', ']' -> '}'
        step = (folded == ord("{")).astype(np.int64) - (folded == ord("}"))
        step[inside] = 0
        level = depth + np.cumsum(step)
        deepest, depth = max(deepest, int(level.max())), int(level[-1])
        in_string = bool(inside[-1])
    return deepest


def load_json(path: str | os.PathLike, data: bytes) -> dict:
    """The JSON object in ``data`` (read from ``path``), refusing bad UTF-8, bad JSON,
    duplicate keys and nesting deeper than :data:`MAX_DEPTH`, each as one line."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise TrackingError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") \
            from None
    if json_depth(data) > MAX_DEPTH:
        raise TrackingError(f"{path}: JSON nested deeper than {MAX_DEPTH} levels")
    try:
        doc = json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as exc:
        raise TrackingError(f"{path}: not a JSON file (line {exc.lineno} column "
                            f"{exc.colno}: {exc.msg})") from None
    except RecursionError:
        raise TrackingError(f"{path}: JSON nested deeper than {MAX_DEPTH} levels") from None
    except _Duplicate as exc:
        raise TrackingError(f"{path}: key {shown(repr(exc.key))} appears twice in one JSON "
                            "object") from None
    if not isinstance(doc, dict):
        raise TrackingError(f"{path}: not a hand-tracking JSON file (the top level is not an "
                            "object)")
    return doc
