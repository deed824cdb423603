"""Linear blend and dual-quaternion skinning of points, batched over frames (no pxr).

The baselines usdhand is measured against: what UsdSkel's ``classicLinear`` and
``dualQuaternion`` skinning methods compute (``UsdSkelSkinPoints``, pxr/usd/usdSkel/utils.cpp),
here for a batch of frames at once. Joint transforms are the rig's posed joints as
``pose_skeleton`` returns them: per frame and joint a rotation ``R`` (3, 3) and translation
``t`` with x' = R x + t (delta transforms from the rest pose, so the rest points are the bind
points). Influences are (N, K) joint indices and weights; weights are used as given (UsdSkel
does not renormalize them either).
"""
from __future__ import annotations

import numpy as np
from scipy import sparse

from usdhand.geometry.rotations import matrices_to_quats, quat_multiply

SCALE_TOL = 1e-6
"""A joint's non-rigid part counts as identity within this (UsdSkel: ``GfIsClose(.., 1e-6)``)."""
MIN_LENGTH = 1e-10
"""A blended rotation quaternion shorter than this gives the identity (GfDualQuat::Normalize)."""


def influence_matrix(indices: np.ndarray, weights: np.ndarray, columns: int,
                     offsets: np.ndarray | None = None) -> sparse.csr_matrix:
    """The (N, K) influences as a sparse (N, ``columns``) matrix of weights, so blending joint
    data is one sparse product W @ table; ``offsets`` (N,) shift each row's columns (the DQS
    pivot block). Repeated joints of a vertex add up, as in a sum over its influences."""
    n, k = indices.shape
    cols = indices.astype(np.int64)
    if offsets is not None:
        cols = cols + offsets[:, None]
    return sparse.csr_matrix((weights.astype(np.float64).ravel(),
                              (np.repeat(np.arange(n), k), cols.ravel())), shape=(n, columns))


def _blend(w: sparse.csr_matrix, table: np.ndarray) -> np.ndarray:
    """W (N, C) @ table (F, C, D) -> (N, D, F): per vertex, each blended component over the
    frames contiguous (the frames-last layout of :func:`usdhand.stages.base.frames_last`)."""
    frames, cols, d = table.shape
    return (w @ table.transpose(1, 2, 0).reshape(cols, d * frames)).reshape(-1, d, frames)


def _apply(m: np.ndarray, points: np.ndarray, out: np.ndarray) -> np.ndarray:
    """(N, 9+, F) row-major 3x3 matrices (components first) times points (N, 3) -> out
    (N, 3, F), added to what ``out`` holds."""
    x, y, z = (points[:, i, None] for i in range(3))
    for i in range(3):
        out[:, i] += m[:, 3 * i] * x + m[:, 3 * i + 1] * y + m[:, 3 * i + 2] * z
    return out


def lbs(points: np.ndarray, rotations: np.ndarray, translations: np.ndarray,
        indices: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Linear blend skinning, x' = sum_k w_k (R_jk x + t_jk), UsdSkel's ``classicLinear``.

    points (N, 3); rotations (F, J, 3, 3); translations (F, J, 3); indices, weights (N, K)
    -> (F, N, 3), a transposed view of a C-contiguous (N, 3, F) array (the sweep stage's
    layout). The per-vertex blended matrix [sum w R | sum w t] is one sparse product with
    the joints' (F, J, 12) table.
    """
    frames, joints = rotations.shape[:2]
    table = np.concatenate([rotations.reshape(frames, joints, 9), translations], axis=2)
    m = _blend(influence_matrix(indices, weights, joints), table)
    return _apply(m, points, np.array(m[:, 9:])).transpose(2, 0, 1)


def joint_dual_quaternions(rotations: np.ndarray, translations: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each joint transform as a unit dual quaternion plus its non-rigid part, as UsdSkel's
    ``_ConvertToDualQuaternions`` does: the rotation is the orthogonal factor of the polar
    decomposition of ``R`` (``GfMatrix4d::Factor`` + ``Orthonormalize``), the dual part
    (0, t/2) q, and the remaining scale/shear ``S = Q^T R`` (identity for a rigid joint).

    -> real (F, J, 4), dual (F, J, 4), scale (F, J, 3, 3).
    """
    u, _, vt = np.linalg.svd(rotations)
    fix = np.ones(rotations.shape[:-1])
    fix[..., 2] = np.sign(np.linalg.det(u @ vt))  # a proper rotation even for a reflection
    q_mat = (u * fix[..., None, :]) @ vt
    real = matrices_to_quats(q_mat)
    half_t = np.concatenate([np.zeros(translations.shape[:-1] + (1,)), 0.5 * translations],
                            axis=-1)
    dual = quat_multiply(half_t, real)
    scale = np.swapaxes(q_mat, -1, -2) @ rotations
    return real, dual, scale


def dqs(points: np.ndarray, rotations: np.ndarray, translations: np.ndarray,
        indices: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Dual-quaternion skinning (Kavan et al. 2008) exactly as UsdSkel's ``dualQuaternion``
    method (``_SkinPointsDQS``): per vertex, the pivot is the influence of largest weight
    (the first on ties); every joint's dual quaternion whose rotation lies on the other
    hemisphere from the pivot's enters with a negated weight; the weighted sum is normalized
    (real part to unit length, dual part made orthogonal to it) and applied. A non-rigid part
    of the joints (scale, shear) is blended linearly (the same weights, unflipped) and applied
    before the rigid one, in frames where any joint has one.

    points (N, 3); rotations (F, J, 3, 3); translations (F, J, 3); indices, weights (N, K)
    -> (F, N, 3), a transposed view of an (N, 3, F) array. The hemisphere test depends only
    on (joint, pivot), so the flipped sum is one sparse product with a (pivot, joint) table
    of signed dual quaternions.
    """
    real, dual, scale = joint_dual_quaternions(rotations, translations)
    frames, joints = rotations.shape[:2]
    n = len(points)
    pivot = indices[np.arange(n), np.argmax(weights, axis=1)].astype(np.int64)
    sign = np.where(np.einsum("fjc,fpc->fpj", real, real) < 0.0, -1.0, 1.0)  # (F, P, J)
    dq = np.concatenate([real, dual], axis=2)  # (F, J, 8)
    table = (sign[..., None] * dq[:, None]).reshape(frames, joints * joints, 8)
    b = _blend(influence_matrix(indices, weights, joints * joints, pivot * joints), table)
    rw, rx, ry, rz, dw, dx, dy, dz = b.transpose(1, 0, 2)  # each (N, F)
    length = np.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    degenerate = length < MIN_LENGTH
    inv = 1.0 / np.where(degenerate, 1.0, length)
    rw, rx, ry, rz = rw * inv, rx * inv, ry * inv, rz * inv
    dw, dx, dy, dz = dw * inv, dx * inv, dy * inv, dz * inv
    dot = rw * dw + rx * dx + ry * dy + rz * dz
    dw, dx, dy, dz = dw - dot * rw, dx - dot * rx, dy - dot * ry, dz - dot * rz
    if np.any(degenerate):  # GfDualQuat::Normalize: the identity
        rw = np.where(degenerate, 1.0, rw)
        rx, ry, rz, dw, dx, dy, dz = (np.where(degenerate, 0.0, c)
                                      for c in (rx, ry, rz, dw, dx, dy, dz))

    has_scale = np.any(np.abs(scale - np.eye(3)) > SCALE_TOL, axis=(1, 2, 3))  # per frame
    px, py, pz = (np.broadcast_to(points[:, i, None], (n, frames)) for i in range(3))
    if np.any(has_scale):
        s = _apply(_blend(influence_matrix(indices, weights, joints),
                          scale.reshape(frames, joints, 9)), points, np.zeros((n, 3, frames)))
        px, py, pz = (np.where(has_scale, s[:, i], c) for i, c in enumerate((px, py, pz)))
    # rotate by the unit quaternion: p + 2 w (u x p) + 2 u x (u x p), u = (rx, ry, rz)
    cx, cy, cz = ry * pz - rz * py, rz * px - rx * pz, rx * py - ry * px
    out = np.empty((n, 3, frames))
    out[:, 0] = px + 2.0 * (rw * cx + ry * cz - rz * cy)
    out[:, 1] = py + 2.0 * (rw * cy + rz * cx - rx * cz)
    out[:, 2] = pz + 2.0 * (rw * cz + rx * cy - ry * cx)
    # plus the translation 2 (dual * conj(real)).imaginary = 2 (w_r d - w_d u - d x u)
    out[:, 0] += 2.0 * (rw * dx - dw * rx - (dy * rz - dz * ry))
    out[:, 1] += 2.0 * (rw * dy - dw * ry - (dz * rx - dx * rz))
    out[:, 2] += 2.0 * (rw * dz - dw * rz - (dx * ry - dy * rx))
    return out.transpose(2, 0, 1)
