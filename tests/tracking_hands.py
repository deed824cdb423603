"""The sample hand's rig and recordings of it for the hand-tracking tests (built once)."""
from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np
from scipy.optimize import least_squares

import usdhand
from usdhand.anatomy import chain
from usdhand.rig.pose import pose_skeleton
from usdhand.tracking import joints_from_rig
from usdhand.tracking.rigjoints import posed_joints


@functools.lru_cache(maxsize=None)
def small_rig(side: str = "right"):
    """The sample hand at 1,500 vertices, rigged."""
    return usdhand.build_rig(usdhand.make_sample_hand(1500, side))


def random_angles(rig, frames: int, seed: int) -> np.ndarray:
    """(frames, 25) uniform random angles within the rig's limits."""
    rng = np.random.default_rng(seed)
    return rng.uniform(rig.dofs.lower, rig.dofs.upper, size=(frames, len(rig.dofs.names)))


def smooth_angles(rig, frames: int, fps: float, seed: int) -> np.ndarray:
    """(frames, 25) sinusoids at 0.3-0.8 Hz over 60% of each DOF's range (wrist still)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    lo, hi = rig.dofs.lower, rig.dofs.upper
    phase, freq = rng.uniform(0, 2 * np.pi, len(lo)), rng.uniform(0.3, 0.8, len(lo))
    a = (lo + hi) / 2 + 0.3 * (hi - lo) * np.sin(2 * np.pi * freq * t[:, None] + phase)
    a[:, -2:] = 0.0
    return a


def recording(family: str = "webxr", frames: int = 4, seed: int = 0):
    """A short recording of the sample rig in random poses."""
    rig = small_rig()
    return joints_from_rig(rig, random_angles(rig, frames, seed), family)


def dump(path, doc) -> str:
    path.write_text(json.dumps(doc))
    return str(path)


def proportions(rig, factors: dict[str, float], first_bone: int = 0):
    """The rig's skeleton with each digit's bones scaled by ``factors`` (directions kept):
    from its ``first_bone`` on (0: the metacarpal too, 1: the phalanges only)."""
    names = list(rig.joint_names)
    p = np.asarray(rig.joint_positions, dtype=np.float64)
    new = p.copy()
    for f, k in factors.items():
        ids = [names.index(n) for n in chain(f)]
        for i, (a, b) in enumerate(zip(ids[:-1], ids[1:])):
            new[b] = new[a] + (p[b] - p[a]) * (k if i >= first_bone else 1.0)
    return dataclasses.replace(rig, joint_positions=new)


def pinch_pose(rig, index_pose) -> tuple[np.ndarray, float]:
    """Thumb angles putting the thumb tip on the index tip of ``index_pose`` (MP flex, MP
    abduction, PIP, DIP), within the limits: (angles (25,), the gap left in mm)."""
    d = rig.dofs
    names = list(rig.joint_names)
    thumb = [d.index(n) for n in ("thumb_cmc_flex", "thumb_cmc_abd", "thumb_mp_flex",
                                  "thumb_ip_flex")]
    base = np.zeros(len(rig.dofs.names))
    base[[d.index(f"index_{k}") for k in ("mp_flex", "mp_abd", "pip_flex", "dip_flex")]] = \
        index_pose
    ti, ii = names.index("thumb_tip"), names.index("index_tip")

    def gap(x):
        a = base.copy()
        a[thumb] = x
        p = posed_joints(rig, a[None])[0][0]
        return p[ti] - p[ii]

    starts = np.random.default_rng(0).uniform(d.lower[thumb], d.upper[thumb], (10, 4))
    best = min((least_squares(gap, x0, bounds=(d.lower[thumb], d.upper[thumb]))
                for x0 in starts), key=lambda r: r.cost)
    base[thumb] = best.x
    return base, float(np.linalg.norm(best.fun) * rig.meters_per_unit * 1e3)


def tip_gap(rig, angles) -> np.ndarray:
    """(F,) thumb tip to index tip distance (mm) of the rig posed by ``angles``."""
    names = list(rig.joint_names)
    p = posed_joints(rig, angles)[0]
    gap = p[:, names.index("thumb_tip")] - p[:, names.index("index_tip")]
    return np.linalg.norm(gap, axis=1) * rig.meters_per_unit * 1e3


PINCH_SAMPLE = "pinch-mediapipe.json"
"""The sample recording in ``samples/`` (:func:`pinch_recording`)."""


def pinch_recording(fps: float = 30.0, seconds: float = 1.5, noise_m: float = 0.0015,
                    seed: int = 17):
    """A MediaPipe recording of an "OK" pinch and its release on a hand of other proportions
    than the sample rig's (thumb 10% longer, index 7% shorter), with Gaussian noise on every
    landmark, positions rounded to 0.1 mm: the sample file ``samples/pinch-mediapipe.json``."""
    rig = small_rig()
    other = proportions(rig, {"thumb": 1.1, "index": 0.93})
    peak, _ = pinch_pose(other, (55, 0, 60, 30))
    for f in ("middle", "ring", "little"):
        peak[rig.dofs.index(f"{f}_mp_flex")] = 10.0
    t = np.arange(int(round(seconds * fps)) + 1) / fps
    s = np.sin(np.pi * t / seconds) ** 2  # rest -> pinch at half time -> rest
    seq = joints_from_rig(other, s[:, None] * peak[None], "mediapipe", times=t)
    rng = np.random.default_rng(seed)
    seq.positions = np.round(seq.positions + rng.normal(0.0, noise_m, seq.positions.shape), 4)
    return seq


def _distal(rig, finger: str) -> tuple[int, int]:
    """The joints at the two ends of ``finger``'s distal phalanx (thumb: IP, tip)."""
    names = list(rig.joint_names)
    return tuple(names.index(f"{finger}_{k}") for k in
                 ("ip" if finger == "thumb" else "dip", "tip"))


def pad_skin(rig, finger: str) -> tuple[np.ndarray, float]:
    """The pad of ``finger`` on the rig's rest mesh: the vertices (a mask) on the palm side
    of the middle of its distal phalanx, and the pad's depth from the bone (rig units)."""
    from conftest import finger_vertex_mask

    a, b = _distal(rig, finger)
    p = np.asarray(rig.joint_positions)
    bone = p[b] - p[a]
    length = np.linalg.norm(bone)
    rel = rig.rest_points - 0.5 * (p[a] + p[b])
    side = rig.axes.palm_side[a]
    mid = finger_vertex_mask(rig, finger) & (np.abs(rel @ bone / length) < 0.3 * length)
    depth = float(np.median((rel @ side)[mid & (rel @ side > 0)]))
    return mid & (rel @ side > 0.5 * depth), depth


def pad_pinch_pose(rig, skin) -> tuple[np.ndarray, float, float]:
    """Thumb and index angles (within the limits, the index in a pinch's range) putting the
    thumb's pad on the index finger's pad of ``rig``, the pads facing as nearly as the rig
    lets them; the pads' depths from the bones are those of the rig ``skin`` (a rig of the
    same mesh): (angles (25,), the pads' gap in mm, the angle between their normals and
    facing, degrees)."""
    d = rig.dofs
    free = [d.index(n) for n in ("thumb_cmc_flex", "thumb_cmc_abd", "thumb_cmc_rot",
                                 "thumb_mp_flex", "thumb_ip_flex", "index_mp_flex",
                                 "index_mp_abd", "index_pip_flex", "index_dip_flex")]
    lo, hi = d.lower[free].copy(), d.upper[free].copy()
    lo[5:], hi[5:] = np.maximum(lo[5:], [30, -10, 30, 0]), np.minimum(hi[5:], [80, 10, 90, 45])
    p = np.asarray(rig.joint_positions)
    pads = [(*_distal(rig, f), pad_skin(skin, f)[1]) for f in ("thumb", "index")]

    def posed(x):
        a = np.zeros(len(d.names))
        a[free] = x
        rot, trans = pose_skeleton(rig, a[None])
        out = []
        for j, k, depth in pads:
            r = rot[0, j]
            side = r @ rig.axes.palm_side[j]
            out.append((r @ (0.5 * (p[j] + p[k])) + trans[0, j] + depth * side, side))
        return out

    def residual(x):
        (pt, nt), (pi, ni) = posed(x)
        return np.concatenate([100.0 * (pt - pi) / rig.frame.length, nt + ni])

    starts = np.random.default_rng(0).uniform(lo, hi, (4, len(free)))
    best = min((least_squares(residual, x0, bounds=(lo, hi), x_scale=10.0) for x0 in starts),
               key=lambda r: r.cost)
    (pt, nt), (pi, ni) = posed(best.x)
    angles = np.zeros(len(d.names))
    angles[free] = best.x
    return (angles, float(np.linalg.norm(pt - pi) * rig.meters_per_unit * 1e3),
            float(np.degrees(np.arccos(np.clip(-nt @ ni, -1.0, 1.0)))))
