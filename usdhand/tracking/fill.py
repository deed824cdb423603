"""From the arrays a reader collected to a :class:`HandSequence`: the value checks, and the
filling of the joints a recording did not track from the frames around them.

Positions (and radii) are interpolated linearly in time between the nearest tracked frames
of the same joint and held before the first and after the last; orientations are slerped
the same way. One warning per recording says how many frames were filled.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from usdhand.errors import TrackingError
from usdhand.tracking.bounds import POSITION_RANGE, located
from usdhand.tracking.fields import check_finite, first_bad
from usdhand.tracking.poses import bad_quaternion
from usdhand.tracking.sequence import HandSequence


def _interpolate(times: np.ndarray, known: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Values (F, C) at every time from the rows where ``known``: linear, held at the ends."""
    out = values.copy()
    for c in range(values.shape[1]):
        out[:, c] = np.interp(times, times[known], values[known, c])
    return out


def _slerp(times: np.ndarray, known: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """Quaternions (F, 4) at every time from the rows where ``known``: slerp, held at the
    ends."""
    t = times[known]
    if len(t) == 1:
        return np.broadcast_to(quats[known][0], quats.shape).copy()
    slerp = Slerp(t, Rotation.from_quat(quats[known]))
    return slerp(np.clip(times, t[0], t[-1])).as_quat()


def fill_untracked(path: str, joints: tuple[str, ...], times: np.ndarray,
                   tracked: np.ndarray, positions: np.ndarray,
                   orientations: np.ndarray | None, radii: np.ndarray | None,
                   warn: bool = True) -> None:
    """Fill, in place, every joint where ``tracked`` (F, J) is False. A joint tracked in no
    frame at all is a :class:`TrackingError`; a recording with a filled frame warns once."""
    if not tracked.any():
        raise TrackingError(f"{path}: no frame tracks the hand")
    never = np.flatnonzero(~tracked.any(axis=0))
    if never.size:
        raise TrackingError(f"{located(path, joint=joints[never[0]])}: not tracked in any "
                            f"frame ({never.size} joint(s) never tracked)")
    gaps = np.flatnonzero(~tracked.all(axis=0))
    for j in gaps:
        known = tracked[:, j]
        positions[:, j] = _interpolate(times, known, positions[:, j])
        if radii is not None:
            radii[:, j] = _interpolate(times, known, radii[:, j][:, None])[:, 0]
        if orientations is not None:
            orientations[:, j] = _slerp(times, known, orientations[:, j])
    filled = int(np.count_nonzero(~tracked.all(axis=1)))
    if filled and warn:
        warnings.warn(f"{path}: {filled} of {len(times)} frames had untracked joints, filled "
                      "from the neighbouring frames (held at the ends)", stacklevel=3)


def assemble(path: str, family: str, joints: tuple[str, ...], handedness: str,
             times: np.ndarray, tracked: np.ndarray, positions: np.ndarray,
             orientations: np.ndarray | None = None, radii: np.ndarray | None = None,
             warn: bool = True) -> HandSequence:
    """The :class:`HandSequence` of a reader's arrays: values of tracked joints finite,
    quaternions unit (then normalized), radii not negative, untracked joints filled."""
    arrays = {"position": (positions, tracked)}
    if orientations is not None:
        arrays["orientation"] = (orientations, tracked)
    if radii is not None:
        arrays["radius"] = (radii, tracked)
    check_finite(path, times, joints, arrays)
    at = first_bad(tracked & (np.abs(positions) > POSITION_RANGE).any(axis=-1))
    if at is not None:
        f, j = at
        raise TrackingError(f"{located(path, f, times[f], joints[j])}: position "
                            f"{positions[f, j].tolist()} is out of range (beyond "
                            f"{POSITION_RANGE:g} m)")
    if orientations is not None:
        flat = np.where(tracked[..., None], orientations, [0.0, 0.0, 0.0, 1.0]).reshape(-1, 4)
        i, why = bad_quaternion(flat)
        if i >= 0:
            f, j = divmod(i, len(joints))
            raise TrackingError(f"{located(path, f, times[f], joints[j])}: {why}")
        orientations = flat.reshape(orientations.shape)
        orientations /= np.linalg.norm(orientations, axis=-1, keepdims=True)
    if radii is not None:
        at = first_bad(tracked & (radii < 0))
        if at is not None:
            f, j = at
            raise TrackingError(f"{located(path, f, times[f], joints[j])}: radius "
                                f"{radii[f, j]:g} is negative")
    positions = np.where(tracked[..., None], positions, 0.0)
    if radii is not None:
        radii = np.where(tracked, radii, 0.0)
    fill_untracked(path, joints, times, tracked, positions, orientations, radii, warn)
    return HandSequence(family, joints, times, positions, tracked, handedness, orientations,
                        radii, str(path))
