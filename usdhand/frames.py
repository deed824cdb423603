"""The bound on frame ranges, checked from the range's ends before any per-frame list or
array exists.

A time range comes from a file (a stage's ``startTimeCode``/``endTimeCode``) or an argument
(``--frames A:B``); ``endTimeCode = 1e8`` would otherwise make ``bake`` build a 10^8-frame
list, and 1e15 a 7 PiB array. Every verb that takes frames (bake, animate, render) passes its
range through :func:`check_frame_range`; ``--max-frames N`` raises the bound.
"""
from __future__ import annotations

import math

from usdhand.errors import UsdhandError

MAX_FRAMES = 1_000_000
"""Default bound on the frames of one range (11.6 hours at 24 fps)."""


def _time(t: float) -> str:
    return str(int(t)) if math.isfinite(t) and t.is_integer() else f"{t:g}"


def frame_count(a: float, b: float) -> int:
    """Frames of the inclusive range ``a:b`` in whole steps from ``a`` (1 when b <= a)."""
    return math.floor(b - a + 0.5) + 1 if b > a else 1


def check_frame_range(a: float, b: float, where: str, max_frames: int = MAX_FRAMES,
                      hint: str = "give a shorter range with --frames A:B") -> int:
    """The frame count of ``a:b``, or a one-line :class:`UsdhandError` naming ``where`` (the
    file and what the range is, e.g. "fist.usda: the stage's time range") when an end is
    not finite or the range holds more than ``max_frames`` frames."""
    span = f"{_time(a)}:{_time(b)}"
    if not (math.isfinite(a) and math.isfinite(b)):
        raise UsdhandError(f"{where} {span} is not finite")
    n = frame_count(a, b)
    if n > max_frames:
        raise UsdhandError(f"{where} {span} is {n:,} frames, more than the limit of "
                        f"{max_frames:,}; {hint}, or raise the limit with --max-frames N")
    return n

