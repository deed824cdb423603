"""Compiled twins (numba) of the per-batch posing: the skeleton's forward kinematics, the
sweep keys' poses and the slerp basis of the orientation curves.

Imported only when the kernels run (:mod:`usdhand.geometry.kernels`); each function fills
preallocated float64 outputs with what its numpy twin returns:

- :func:`skeleton_kernel`: :func:`usdhand.rig.pose.pose_skeleton` after the angles are
  split per joint (:func:`~usdhand.geometry.kinematics.local_rotations` and
  :func:`~usdhand.geometry.kinematics.forward_kinematics`);
- :func:`keys_kernel`: :func:`usdhand.rig.pose.pose_keys`;
- :func:`slerp_basis_kernel`: :func:`usdhand.geometry.sweep.slerp_basis`.

The rotation log map is taken from the quaternion (largest-component branch, w >= 0: the
shortest arc), valid at every angle; the numpy twin uses the trace and skew part and scipy
within 0.3 rad of a half turn. The two agree to rounding except exactly at a half turn,
where the axis sign is arbitrary. They run without the GIL, so two deforming threads
overlap here too (the numpy twins are many small array operations that hold it).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def _log(m):  # pragma: no cover - compiled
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


@njit(cache=True, nogil=True)
def _matmul(out, a, b):  # pragma: no cover - compiled
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@njit(cache=True, nogil=True)
def _matmul_tn(out, a, b):  # pragma: no cover - compiled
    """out = a^T b."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[0, i] * b[0, j] + a[1, i] * b[1, j] + a[2, i] * b[2, j]


@njit(cache=True, nogil=True)
def skeleton_kernel(parents, positions, flex_axes, abd_axes, flex, abd, rot, trans
                    ):  # pragma: no cover - compiled
    """Joint rotations ``rot`` (F, J, 3, 3) and translations ``trans`` (F, J, 3) for flex and
    abduction angles in radians (F, J) about the joints' rest axes (J, 3): local
    R_j = Rot(flex) Rot(abd), then G_j = G_parent o (p_j + R_j (x - p_j)), parents first."""
    rf = np.empty((3, 3))
    ra = np.empty((3, 3))
    local = np.empty((3, 3))
    pivot = np.empty(3)
    for f in range(flex.shape[0]):
        for j in range(parents.shape[0]):
            _rodrigues(rf, flex_axes[j, 0], flex_axes[j, 1], flex_axes[j, 2], flex[f, j])
            _rodrigues(ra, abd_axes[j, 0], abd_axes[j, 1], abd_axes[j, 2], abd[f, j])
            _matmul(local, rf, ra)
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


@njit(cache=True, nogil=True)
def keys_kernel(rot, trans, joints, parents, positions, frames, blend, pos_out, frames_out
                ):  # pragma: no cover - compiled
    """Posed key positions (F, K, 3) and frames (F, K, 3, 3): each key moves with its joint's
    bone (-1: the forearm, fixed); a key with ``blend`` != 1 turns by that fraction of the
    way (slerp) from the parent bone's rotation to its joint's."""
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
                x, y, z, angle = _log(rel)
                _rodrigues(step, x, y, z, angle * blend[k])
                _matmul(r, a, step)
            else:
                r[:, :] = bone
            _matmul(frames_out[f, k], r, frames[k])


@njit(cache=True, nogil=True)
def slerp_basis_kernel(key_frames, left, frames_a, a1, a2, angle):  # pragma: no cover
    """R_a, R_a [n]x, R_a [n]x^2 (F, P, 3, 3) and |w| (F, P) of the slerp from key
    ``left[p]`` to the next, w = log(R_a^T R_b) = |w| n, for key frames (F, K, 3, 3)."""
    rel = np.empty((3, 3))
    k = np.zeros((3, 3))
    for f in range(key_frames.shape[0]):
        for p in range(left.shape[0]):
            ra = key_frames[f, left[p]]
            _matmul_tn(rel, ra, key_frames[f, left[p] + 1])
            x, y, z, phi = _log(rel)
            k[0, 1], k[0, 2], k[1, 2] = -z, y, -x
            k[1, 0], k[2, 0], k[2, 1] = z, -y, x
            frames_a[f, p] = ra
            _matmul(a1[f, p], ra, k)
            _matmul(a2[f, p], a1[f, p], k)
            angle[f, p] = phi
