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

from usdhand.geometry.rotations import matrices_to_quats, quats_to_matrices

SCALE_TOL = 1e-6
"""A joint's non-rigid part counts as identity within this (UsdSkel: ``GfIsClose(.., 1e-6)``)."""
MIN_LENGTH = 1e-10
"""A blended rotation quaternion shorter than this gives the identity (GfDualQuat::Normalize)."""


def lbs(points: np.ndarray, rotations: np.ndarray, translations: np.ndarray,
        indices: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Linear blend skinning, x' = sum_k w_k (R_jk x + t_jk), UsdSkel's ``classicLinear``.

    points (N, 3); rotations (F, J, 3, 3); translations (F, J, 3); indices, weights (N, K)
    -> (F, N, 3). The blended matrix is accumulated one influence at a time, so memory stays
    (F, N, 3, 3) whatever K is.
    """
    frames, n = rotations.shape[0], len(points)
    blend_r = np.zeros((frames, n, 3, 3))
    blend_t = np.zeros((frames, n, 3))
    for k in range(indices.shape[1]):
        w = weights[:, k].astype(np.float64)
        blend_r += w[None, :, None, None] * rotations[:, indices[:, k]]
        blend_t += w[None, :, None] * translations[:, indices[:, k]]
    return np.einsum("fnij,nj->fni", blend_r, points) + blend_t


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions (w, x, y, z)."""
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    return np.concatenate([aw * bw - np.sum(av * bv, axis=-1, keepdims=True),
                           aw * bv + bw * av + np.cross(av, bv)], axis=-1)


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
    dual = _quat_mul(half_t, real)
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
    -> (F, N, 3).
    """
    real, dual, scale = joint_dual_quaternions(rotations, translations)
    frames, n = rotations.shape[0], len(points)
    w = weights.astype(np.float64)
    pivot = indices[np.arange(n), np.argmax(w, axis=1)]  # (N,)
    pivot_q = real[:, pivot]  # (F, N, 4)
    sum_r = np.zeros((frames, n, 4))
    sum_d = np.zeros((frames, n, 4))
    for k in range(indices.shape[1]):
        qr, qd = real[:, indices[:, k]], dual[:, indices[:, k]]
        sign = np.where(np.sum(qr * pivot_q, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
        wk = sign * w[None, :, k, None]
        sum_r += wk * qr
        sum_d += wk * qd
    length = np.linalg.norm(sum_r, axis=-1, keepdims=True)
    degenerate = length < MIN_LENGTH
    safe = np.where(degenerate, 1.0, length)
    sum_r, sum_d = sum_r / safe, sum_d / safe
    sum_d -= np.sum(sum_r * sum_d, axis=-1, keepdims=True) * sum_r
    sum_r = np.where(degenerate, np.array([1.0, 0.0, 0.0, 0.0]), sum_r)
    sum_d = np.where(degenerate, 0.0, sum_d)

    eye = np.eye(3)
    has_scale = np.any(np.abs(scale - eye) > SCALE_TOL, axis=(1, 2, 3))  # per frame
    scaled = np.broadcast_to(points, (frames, n, 3)).astype(np.float64)
    if np.any(has_scale):
        blend_s = np.zeros((frames, n, 3, 3))
        for k in range(indices.shape[1]):
            blend_s += w[None, :, k, None, None] * scale[:, indices[:, k]]
        scaled = np.where(has_scale[:, None, None],
                          np.einsum("fnij,nj->fni", blend_s, points), scaled)

    rw, rv = sum_r[..., :1], sum_r[..., 1:]
    dw, dv = sum_d[..., :1], sum_d[..., 1:]
    moved = 2.0 * (rw * dv - dw * rv - np.cross(dv, rv))  # 2 (dual * conj(real)).imaginary
    return np.einsum("fnij,fnj->fni", quats_to_matrices(sum_r), scaled) + moved
