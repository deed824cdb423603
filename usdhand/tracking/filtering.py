"""Smoothing and resampling of tracked signals over time.

The One Euro filter (Casiez, Roussel and Vogel, "1 Euro Filter: A Simple Speed-based Low-pass
Filter for Noisy Input in Interactive Systems", CHI 2012): an exponential smoother whose
cutoff rises with the signal's speed, f_c = min_cutoff + beta |dx/dt| (eq. 4 and the
algorithm of its figure), each sample smoothed with alpha = 1 / (1 + tau / T_e), tau =
1 / (2 pi f_c) (eq. 2-3); the speed itself is smoothed at the fixed cutoff ``d_cutoff``.
Vectorized over channels (every angle of a frame at once), it works with irregular sample
times. Each output is a convex blend of the previous output and the new sample, so angles
within the rig's limits stay within them.

Resampling to a fixed frame rate: positions, radii and angles linearly, orientations by
slerp (scipy's ``Slerp``).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from usdhand.errors import TrackingError
from usdhand.tracking.sequence import HandSequence

D_CUTOFF = 1.0
"""Cutoff (Hz) of the speed estimate, the paper's recommended 1 Hz."""


def _alpha(cutoff: np.ndarray, dt: float) -> np.ndarray:
    tau = 1.0 / (2.0 * np.pi * cutoff)
    return 1.0 / (1.0 + tau / dt)


def check_one_euro(min_cutoff: float, beta: float, d_cutoff: float = D_CUTOFF) -> None:
    """Refuse One Euro parameters the filter cannot run with (checked before any work)."""
    if not (np.isfinite(min_cutoff) and min_cutoff > 0 and np.isfinite(beta) and beta >= 0
            and np.isfinite(d_cutoff) and d_cutoff > 0):
        raise TrackingError(f"One Euro parameters must be min_cutoff > 0, beta >= 0, "
                            f"d_cutoff > 0; got {min_cutoff}, {beta}, {d_cutoff}")


def one_euro(times: np.ndarray, values: np.ndarray, min_cutoff: float, beta: float,
             d_cutoff: float = D_CUTOFF) -> np.ndarray:
    """One Euro filtered ``values`` (F, ...) sampled at ``times`` (F,) seconds.

    ``min_cutoff`` (Hz) sets the smoothing of a slow signal (lower: smoother, more lag),
    ``beta`` (1 / value unit) how fast the cutoff rises with speed (higher: less lag in fast
    motion), ``d_cutoff`` (Hz) the smoothing of the speed.
    """
    check_one_euro(min_cutoff, beta, d_cutoff)
    t = np.asarray(times, dtype=np.float64)
    x = np.asarray(values, dtype=np.float64)
    out = np.empty_like(x)
    if len(x) == 0:
        return out
    out[0] = x[0]
    speed = np.zeros_like(x[0])
    for i in range(1, len(x)):
        dt = t[i] - t[i - 1]
        if not dt > 0:
            raise TrackingError(f"One Euro filter: times must strictly increase (frame {i}, "
                                f"time {t[i]:g} s)")
        raw_speed = (x[i] - out[i - 1]) / dt
        speed = speed + _alpha(d_cutoff, dt) * (raw_speed - speed)
        a = _alpha(min_cutoff + beta * np.abs(speed), dt)
        out[i] = out[i - 1] + a * (x[i] - out[i - 1])
    return out


def is_regular(times: np.ndarray, tolerance: float = 0.01) -> bool:
    """True when every frame step is within ``tolerance`` (a fraction) of the median step."""
    steps = np.diff(np.asarray(times, dtype=np.float64))
    if len(steps) == 0:
        return True
    med = np.median(steps)
    return bool(np.all(np.abs(steps - med) <= tolerance * med))


def fixed_times(times: np.ndarray, fps: float) -> np.ndarray:
    """Times at ``fps`` frames per second from the first time to the last (inclusive)."""
    if not (np.isfinite(fps) and fps > 0):
        raise TrackingError(f"frame rate must be a positive number, got {fps}")
    t0, t1 = float(times[0]), float(times[-1])
    n = int(np.floor((t1 - t0) * fps + 1e-9)) + 1
    return t0 + np.arange(n) / fps


def resample_angles(times: np.ndarray, angles: np.ndarray,
                    fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Angles (F, D) at ``times`` resampled linearly to ``fps``: (new times, new angles)."""
    new = fixed_times(times, fps)
    out = np.stack([np.interp(new, times, angles[:, d]) for d in range(angles.shape[1])],
                   axis=1)
    return new, out


def resample(seq: HandSequence, fps: float) -> HandSequence:
    """``seq`` at ``fps`` frames per second: positions and radii linear in time, orientations
    slerped; a new frame's joint is tracked when both frames around it tracked it."""
    t = seq.times
    new = fixed_times(t, fps)
    nj = len(seq.joints)
    hi = np.clip(np.searchsorted(t, new, side="right"), 0, len(t) - 1)
    lo = np.maximum(hi - 1, 0)
    on_lo = np.isclose(new, t[lo], rtol=0.0, atol=1e-9)
    on_hi = np.isclose(new, t[hi], rtol=0.0, atol=1e-9)
    tracked = np.where(on_lo[:, None], seq.tracked[lo],
                       np.where(on_hi[:, None], seq.tracked[hi],
                                seq.tracked[lo] & seq.tracked[hi]))

    def linear(v: np.ndarray) -> np.ndarray:
        flat = v.reshape(len(t), -1)
        return np.stack([np.interp(new, t, flat[:, c]) for c in range(flat.shape[1])],
                        axis=1).reshape((len(new),) + v.shape[1:])

    quats = None
    if seq.orientations is not None:
        if len(t) == 1:
            quats = np.broadcast_to(seq.orientations, (len(new), nj, 4)).copy()
        else:
            quats = np.stack([Slerp(t, Rotation.from_quat(seq.orientations[:, j]))(
                np.clip(new, t[0], t[-1])).as_quat() for j in range(nj)], axis=1)
    radii = linear(seq.radii) if seq.radii is not None else None
    return HandSequence(seq.family, seq.joints, new, linear(seq.positions), tracked,
                        seq.handedness, quats, radii, seq.source)
