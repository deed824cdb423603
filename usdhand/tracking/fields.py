"""Checks of the fields every tracking reader reads: numbers, vectors, times, handedness,
the frame list; each failure one :class:`TrackingError` line naming the place."""
from __future__ import annotations

import numpy as np

from usdhand.errors import TrackingError
from usdhand.tracking.bounds import MAX_FRAMES, located, shown

_NUMBER = (int, float)


def is_number(v: object) -> bool:
    """A JSON number (not a boolean)."""
    return type(v) in _NUMBER


def vector(value: object, n: int, what: str, where: str) -> list:
    """``value`` as a list of ``n`` numbers, else a :class:`TrackingError` at ``where``."""
    if type(value) is not list or len(value) != n or not all(type(v) in _NUMBER
                                                                for v in value):
        raise TrackingError(f"{where}: {what} must be {n} numbers, got {shown(value)}")
    return value


def frame_list(path: str, doc: dict, key: str = "frames") -> list:
    """The file's list of frames (1 to :data:`MAX_FRAMES`)."""
    frames = doc.get(key)
    if type(frames) is not list:
        raise TrackingError(f"{path}: {key!r} must be a list of frames, got {shown(frames)}")
    if not frames:
        raise TrackingError(f"{path}: no frames")
    if len(frames) > MAX_FRAMES:
        raise TrackingError(f"{path}: {len(frames)} frames, more than the {MAX_FRAMES} "
                            "usdhand reads")
    return frames


def frame_time(path: str, index: int, frame: object, previous: float | None) -> float:
    """The time of frame ``index`` (a finite number after ``previous``)."""
    if type(frame) is not dict:
        raise TrackingError(f"{located(path, index)}: a frame must be an object, got "
                            f"{shown(frame)}")
    t = frame.get("time")
    if not is_number(t) or not np.isfinite(t):
        raise TrackingError(f"{located(path, index)}: 'time' must be a finite number of "
                            f"seconds, got {shown(t)}")
    check_time(path, index, float(t), previous)
    return float(t)


def check_time(path: str, index: int, t: float, previous: float | None) -> None:
    """Times strictly increase from frame to frame."""
    if previous is not None and not t > previous:
        raise TrackingError(f"{located(path, index, t)}: time goes backwards or repeats "
                            f"(the frame before is at {previous:g} s); times must strictly "
                            "increase")


def handedness(path: str, value: object, mirrored: bool = False) -> str:
    """``"left"``/``"right"`` from a file's handedness label (any case); ``mirrored`` swaps
    it (a label of a mirrored image names the other hand)."""
    side = value.lower() if isinstance(value, str) else None
    if side not in ("left", "right"):
        raise TrackingError(f"{path}: 'handedness' must be 'left' or 'right', got "
                            f"{shown(value)}")
    if mirrored:
        side = "left" if side == "right" else "right"
    return side


def first_bad(bad: np.ndarray) -> tuple[int, ...] | None:
    """The first (frame, joint, ...) index where ``bad`` is True, or None."""
    hit = np.argwhere(bad)
    return tuple(int(i) for i in hit[0]) if len(hit) else None


def check_finite(path: str, times: np.ndarray, joints: tuple[str, ...],
                 arrays: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    """No NaN or infinity in any ``arrays[name] = (values (F, J, ...), present (F, J))``."""
    for name, (values, present) in arrays.items():
        finite = np.isfinite(values).reshape(values.shape[0], values.shape[1], -1).all(axis=2)
        at = first_bad(present & ~finite)
        if at is not None:
            f, j = at
            raise TrackingError(f"{located(path, f, times[f], joints[j])}: {name} holds NaN "
                                f"or infinity ({np.asarray(values[f, j]).tolist()})")
