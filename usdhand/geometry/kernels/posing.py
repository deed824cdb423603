"""The posing of a batch of frames (paper sections 2.1, 2.2 and 2.6): the skeleton's bones
(:func:`posed_bones`), the sweep keys (:func:`posed_keys`) and the slerp between consecutive
key frames of the orientation curves (:func:`slerp_basis`), each a numpy body and a numba
body behind its function. The three numba bodies share this module's compiled 3x3 helpers
(numba's cache of a body is invalidated only by a change of its own file, so they live here).

The bones: each joint j turns its bone, and everything distal, about its rest position p_j by
the local rotation R_j = Rot(flex axis, flex) Rot(abduction axis, abd) Rot(twist axis, twist)
in rest-world axes (the twist factor only where its angle is not 0),
G_j(x) = G_parent(p_j + R_j (x - p_j)), parents first. The keys: a key moves rigidly with its
joint's bone (joint -1: the forearm, fixed); a key with blend b != 1 turns only the fraction b
of the way (slerp) from the parent bone's rotation to its joint's. The slerp: between keys a
and b the orientation curve is R_a exp(s w), w = log(R_a^T R_b) (shortest arc), i.e.
R_a + sin(s|w|) R_a [n]x + (1 - cos(s|w|)) R_a [n]x^2 with w = |w| n, formed once per key
pair and frame (:mod:`usdhand.geometry.kernels.sampled_rotations` samples it).

The compiled rotation log map is taken from the quaternion (largest-component branch, w >= 0:
the shortest arc), valid at every angle; the numpy bodies use the trace and skew part and
scipy within 0.3 rad of a half turn (:mod:`usdhand.geometry.rotations`). The two agree to
rounding except exactly at a half turn, where the axis sign is arbitrary.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from usdhand.geometry.kernels.backend import available, jit
from usdhand.geometry.kinematics import forward_kinematics, local_rotations
from usdhand.geometry.rotations import axis_angle, skew, slerp_matrices


class Skeleton(NamedTuple):
    """The rest skeleton: ``parents`` (J,) (-1 at a root, parents before children), the
    joints' rest ``positions`` (J, 3) and unit ``flex_axes``, ``abd_axes`` and ``twist_axes``
    (J, 3) (zero rows where a joint has no such DOF)."""

    parents: np.ndarray
    positions: np.ndarray
    flex_axes: np.ndarray
    abd_axes: np.ndarray
    twist_axes: np.ndarray


class Bones(NamedTuple):
    """Posed bone transforms x' = R x + t: ``rotations`` (F, J, 3, 3), ``translations``
    (F, J, 3)."""

    rotations: np.ndarray
    translations: np.ndarray


class Keys(NamedTuple):
    """Sweep keys at rest: each key's ``joints`` (K,) (-1: the forearm), rest ``positions``
    (K, 3), rest ``frames`` (K, 3, 3) and ``blend`` (K,); the skeleton's ``parents`` (J,)."""

    joints: np.ndarray
    positions: np.ndarray
    frames: np.ndarray
    blend: np.ndarray
    parents: np.ndarray


class Basis(NamedTuple):
    """The slerp of each key pair: ``left`` R_a, ``a1`` R_a [n]x, ``a2`` R_a [n]x^2
    (..., P, 3, 3) and ``angle`` |w| (..., P)."""

    left: np.ndarray
    a1: np.ndarray
    a2: np.ndarray
    angle: np.ndarray


def posed_bones(skeleton: Skeleton, flex: np.ndarray, abd: np.ndarray,
                twist: np.ndarray) -> Bones:
    """The bones posed by flexion, abduction and axial rotation angles in degrees (F, J):
    the compiled body when the kernels run (:mod:`.backend`), else the numpy one."""
    if not available():
        return skeleton_numpy(skeleton, flex, abd, twist)
    frames, joints = flex.shape
    rot, trans = np.empty((frames, joints, 3, 3)), np.empty((frames, joints, 3))
    skeleton_numba(np.asarray(skeleton.parents, np.int64), _float64(skeleton.positions),
                   _float64(skeleton.flex_axes), _float64(skeleton.abd_axes),
                   _float64(skeleton.twist_axes), np.radians(flex), np.radians(abd),
                   np.radians(twist), rot, trans)
    return Bones(rot, trans)


def skeleton_numpy(skeleton: Skeleton, flex: np.ndarray, abd: np.ndarray,
                   twist: np.ndarray) -> Bones:
    """:func:`posed_bones` in numpy: the local rotations of every frame and joint at once,
    then the tree a level at a time (:mod:`usdhand.geometry.kinematics`)."""
    local = local_rotations(skeleton.flex_axes, skeleton.abd_axes, flex, abd,
                            skeleton.twist_axes, twist)
    return Bones(*forward_kinematics(skeleton.parents, skeleton.positions, local))


@jit(cache=True, nogil=True)
def skeleton_numba(parents, positions, flex_axes, abd_axes, twist_axes, flex, abd, twist, rot,
                   trans):  # pragma: no cover - compiled
    """Fills ``rot`` (F, J, 3, 3) and ``trans`` (F, J, 3) for flex, abduction and twist
    angles in radians (F, J) about the joints' rest axes (J, 3), frame by frame and joint by
    joint (the twist factor only where its angle is not 0)."""
    rf = np.empty((3, 3))
    ra = np.empty((3, 3))
    rt = np.empty((3, 3))
    turned = np.empty((3, 3))
    local = np.empty((3, 3))
    pivot = np.empty(3)
    for f in range(flex.shape[0]):
        for j in range(parents.shape[0]):
            _rodrigues(rf, flex_axes[j, 0], flex_axes[j, 1], flex_axes[j, 2], flex[f, j])
            _rodrigues(ra, abd_axes[j, 0], abd_axes[j, 1], abd_axes[j, 2], abd[f, j])
            _matmul(local, rf, ra)
            if twist[f, j] != 0.0:
                _rodrigues(rt, twist_axes[j, 0], twist_axes[j, 1], twist_axes[j, 2],
                           twist[f, j])
                _matmul(turned, local, rt)
                local[:, :] = turned
            p = positions[j]
            for i in range(3):
                pivot[i] = p[i] - (local[i, 0] * p[0] + local[i, 1] * p[1] + local[i, 2] * p[2])
            k = parents[j]
            if k < 0:
                rot[f, j] = local
                trans[f, j] = pivot
            else:
                _matmul(rot[f, j], rot[f, k], local)
                rp = rot[f, k]
                for i in range(3):
                    trans[f, j, i] = (rp[i, 0] * pivot[0] + rp[i, 1] * pivot[1]
                                      + rp[i, 2] * pivot[2] + trans[f, k, i])


def posed_keys(keys: Keys, bones: Bones) -> tuple[np.ndarray, np.ndarray]:
    """Posed key positions (F, K, 3) and frames (F, K, 3, 3) for posed ``bones``: the
    compiled body when the kernels run (:mod:`.backend`), else the numpy one."""
    if not available():
        return keys_numpy(keys, bones)
    frames, n = len(bones.rotations), len(keys.joints)
    pos, out = np.empty((frames, n, 3)), np.empty((frames, n, 3, 3))
    keys_numba(_float64(bones.rotations), _float64(bones.translations),
               np.asarray(keys.joints, np.int64), np.asarray(keys.parents, np.int64),
               _float64(keys.positions), _float64(keys.frames), _float64(keys.blend), pos, out)
    return pos, out


def keys_numpy(keys: Keys, bones: Bones) -> tuple[np.ndarray, np.ndarray]:
    """:func:`posed_keys` in numpy: every key's bone gathered at once (the forearm as an
    identity bone appended), the blended keys slerped together."""
    rot, trans = bones
    frames = rot.shape[0]
    eye = np.broadcast_to(np.eye(3), (frames, 1, 3, 3))
    rot_ext = np.concatenate([rot, eye], axis=1)  # index -1 -> identity (forearm)
    trans_ext = np.concatenate([trans, np.zeros((frames, 1, 3))], axis=1)
    r = keys.joints
    rk = rot_ext[:, r]
    pos = np.einsum("fkij,kj->fki", rk, keys.positions) + trans_ext[:, r]
    half = keys.blend != 1.0
    if np.any(half):
        parent = np.where(r[half] >= 0, keys.parents[np.maximum(r[half], 0)], -1)
        rk = rk.copy()
        rk[:, half] = slerp_matrices(rot_ext[:, parent], rk[:, half], keys.blend[half])
    return pos, rk @ keys.frames


@jit(cache=True, nogil=True)
def keys_numba(rot, trans, joints, parents, positions, frames, blend, pos_out, frames_out
               ):  # pragma: no cover - compiled
    """Fills ``pos_out`` (F, K, 3) and ``frames_out`` (F, K, 3, 3) from the bones ``rot``
    (F, J, 3, 3) and ``trans`` (F, J, 3), key by key: the slerp of a blended key as the
    rotation log of parent^T bone, scaled by the blend."""
    r = np.empty((3, 3))
    rel = np.empty((3, 3))
    step = np.empty((3, 3))
    eye = np.eye(3)
    for f in range(rot.shape[0]):
        for k in range(joints.shape[0]):
            j = joints[k]
            bone = rot[f, j] if j >= 0 else eye
            for i in range(3):
                t = trans[f, j, i] if j >= 0 else 0.0
                pos_out[f, k, i] = (bone[i, 0] * positions[k, 0] + bone[i, 1] * positions[k, 1]
                                    + bone[i, 2] * positions[k, 2] + t)
            if blend[k] != 1.0:
                parent = parents[j] if j >= 0 else -1
                a = rot[f, parent] if parent >= 0 else eye
                _matmul_tn(rel, a, bone)
                x, y, z, angle = _rotation_log(rel)
                _rodrigues(step, x, y, z, angle * blend[k])
                _matmul(r, a, step)
            else:
                r[:, :] = bone
            _matmul(frames_out[f, k], r, frames[k])


def slerp_basis(key_frames: np.ndarray, left: np.ndarray) -> Basis:
    """The slerp from key ``left[p]`` to the next, for key frames (..., K, 3, 3): the
    compiled body for a batch of frames (F, K, 3, 3) when the kernels run
    (:mod:`.backend`), else the numpy one."""
    if key_frames.ndim != 4 or not available():
        return slerp_basis_numpy(key_frames, left)
    shape = (len(key_frames), len(left))
    outs = [np.empty(shape + (3, 3)) for _ in range(3)] + [np.empty(shape)]
    slerp_basis_numba(_float64(key_frames), np.asarray(left, np.int64), *outs)
    return Basis(*outs)


def slerp_basis_numpy(key_frames: np.ndarray, left: np.ndarray) -> Basis:
    """:func:`slerp_basis` in numpy (:func:`usdhand.geometry.rotations.axis_angle`)."""
    frames_a = key_frames[..., left, :, :]
    axis, angle = axis_angle(np.swapaxes(frames_a, -1, -2) @ key_frames[..., left + 1, :, :])
    k = skew(axis)
    a1 = frames_a @ k
    return Basis(frames_a, a1, a1 @ k, angle)


@jit(cache=True, nogil=True)
def slerp_basis_numba(key_frames, left, frames_a, a1, a2, angle):  # pragma: no cover - compiled
    """Fills R_a, R_a [n]x, R_a [n]x^2 (F, P, 3, 3) and |w| (F, P) for key frames
    (F, K, 3, 3), w from the compiled rotation log."""
    rel = np.empty((3, 3))
    k = np.zeros((3, 3))
    for f in range(key_frames.shape[0]):
        for p in range(left.shape[0]):
            ra = key_frames[f, left[p]]
            _matmul_tn(rel, ra, key_frames[f, left[p] + 1])
            x, y, z, phi = _rotation_log(rel)
            k[0, 1], k[0, 2], k[1, 2] = -z, y, -x
            k[1, 0], k[2, 0], k[2, 1] = z, -y, x
            frames_a[f, p] = ra
            _matmul(a1[f, p], ra, k)
            _matmul(a2[f, p], a1[f, p], k)
            angle[f, p] = phi


def _float64(a: np.ndarray) -> np.ndarray:
    """``a`` as the compiled bodies read it: C-contiguous float64."""
    return np.ascontiguousarray(a, dtype=np.float64)


@jit(cache=True, nogil=True)
def _rodrigues(out, x, y, z, angle):  # pragma: no cover - compiled
    """out (3, 3) = the rotation by ``angle`` about the unit axis (x, y, z)."""
    s, c = np.sin(angle), np.cos(angle)
    v = 1.0 - c
    out[0, 0] = c + v * x * x
    out[0, 1] = v * x * y - s * z
    out[0, 2] = v * x * z + s * y
    out[1, 0] = v * x * y + s * z
    out[1, 1] = c + v * y * y
    out[1, 2] = v * y * z - s * x
    out[2, 0] = v * x * z - s * y
    out[2, 1] = v * y * z + s * x
    out[2, 2] = c + v * z * z


@jit(cache=True, nogil=True)
def _rotation_log(m):  # pragma: no cover - compiled
    """Unit axis (x, y, z) and angle in [0, pi] of the rotation matrix m (axis 0 at 0)."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr >= m[0, 0] and tr >= m[1, 1] and tr >= m[2, 2]:
        w = 0.5 * np.sqrt(max(1.0 + tr, 0.0))
        f = 0.25 / w
        x, y, z = (m[2, 1] - m[1, 2]) * f, (m[0, 2] - m[2, 0]) * f, (m[1, 0] - m[0, 1]) * f
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        x = 0.5 * np.sqrt(max(1.0 + 2.0 * m[0, 0] - tr, 0.0))
        f = 0.25 / x
        w, y, z = (m[2, 1] - m[1, 2]) * f, (m[0, 1] + m[1, 0]) * f, (m[0, 2] + m[2, 0]) * f
    elif m[1, 1] >= m[2, 2]:
        y = 0.5 * np.sqrt(max(1.0 + 2.0 * m[1, 1] - tr, 0.0))
        f = 0.25 / y
        w, x, z = (m[0, 2] - m[2, 0]) * f, (m[0, 1] + m[1, 0]) * f, (m[1, 2] + m[2, 1]) * f
    else:
        z = 0.5 * np.sqrt(max(1.0 + 2.0 * m[2, 2] - tr, 0.0))
        f = 0.25 / z
        w, x, y = (m[1, 0] - m[0, 1]) * f, (m[0, 2] + m[2, 0]) * f, (m[1, 2] + m[2, 1]) * f
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = np.sqrt(x * x + y * y + z * z)
    if n <= 1e-300:
        return 0.0, 0.0, 0.0, 0.0
    return x / n, y / n, z / n, 2.0 * np.arctan2(n, w)


@jit(cache=True, nogil=True)
def _matmul(out, a, b):  # pragma: no cover - compiled
    """out = a b."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@jit(cache=True, nogil=True)
def _matmul_tn(out, a, b):  # pragma: no cover - compiled
    """out = a^T b."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[0, i] * b[0, j] + a[1, i] * b[1, j] + a[2, i] * b[2, j]
