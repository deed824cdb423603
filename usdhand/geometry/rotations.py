"""Rotation helpers: axis-angle matrices, bone frames and the piecewise-slerp orientation curve.

The orientation curve of a sweep (paper section 2.2) interpolates the key quaternions with a
degree-1 B-spline, i.e. slerp between consecutive keys. The log map is in closed form
(shortest arc, which keeps consecutive keys in one hemisphere; scipy's Rotation near a half
turn) and the exponential in Rodrigues form, vectorised over frames and keys.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rotvec_matrices(rv: np.ndarray) -> np.ndarray:
    """Rotation matrices from rotation vectors (..., 3) -> (..., 3, 3)."""
    rv = np.asarray(rv, dtype=np.float64)
    shape = rv.shape[:-1]
    return Rotation.from_rotvec(rv.reshape(-1, 3)).as_matrix().reshape(shape + (3, 3))


def axis_angle_matrices(axes: np.ndarray, angles_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices for unit ``axes`` (..., 3) and angles (...) -> (..., 3, 3)."""
    return rotvec_matrices(np.asarray(axes) * np.asarray(angles_rad)[..., None])


def frame_from_axes(z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Right-handed orthonormal frame (columns x, y, z) with z along ``z``, x nearest ``x_hint``."""
    z = np.asarray(z, dtype=np.float64)
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    x = x_hint - np.sum(x_hint * z, axis=-1, keepdims=True) * z
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def slerp_matrices(a: np.ndarray, b: np.ndarray, s: float | np.ndarray) -> np.ndarray:
    """Shortest-arc interpolation a -> b of rotation matrices (..., 3, 3) at fraction s (...):
    a exp(s log(a^T b)), in Rodrigues form."""
    axis, angle = axis_angle(np.swapaxes(a, -1, -2) @ b)
    phi = (angle * np.asarray(s, dtype=np.float64))[..., None, None]
    k = skew(axis)
    return a @ (np.eye(3) + np.sin(phi) * k + (1.0 - np.cos(phi)) * (k @ k))


def rotvecs(matrices: np.ndarray) -> np.ndarray:
    """Log map (rotation vectors, shortest arc) of rotation matrices (..., 3, 3)."""
    shape = matrices.shape[:-2]
    return Rotation.from_matrix(matrices.reshape(-1, 3, 3)).as_rotvec().reshape(shape + (3,))


def skew(u: np.ndarray) -> np.ndarray:
    """Cross-product matrices [u]x of vectors (..., 3) -> (..., 3, 3)."""
    z = np.zeros(u.shape[:-1])
    return np.stack([np.stack([z, -u[..., 2], u[..., 1]], -1),
                     np.stack([u[..., 2], z, -u[..., 0]], -1),
                     np.stack([-u[..., 1], u[..., 0], z], -1)], -2)


def axis_angle(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit axes (..., 3) and angles (...) of rotation matrices, shortest arc.

    Closed form from the trace and the skew part (10x cheaper than scipy's Rotation on small
    batches); rotations within 0.3 rad of a half turn, where the skew part vanishes, go
    through :func:`rotvecs`. A zero rotation gets axis 0.
    """
    skew = np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                     m[..., 1, 0] - m[..., 0, 1]], -1)
    two_sin = np.linalg.norm(skew, axis=-1)
    cos = (np.trace(m, axis1=-2, axis2=-1) - 1.0) / 2.0
    angle = np.arctan2(two_sin / 2.0, cos)
    axis = skew / np.where(two_sin > 1e-300, two_sin, 1.0)[..., None]
    near_half_turn = angle > np.pi - 0.3
    if np.any(near_half_turn):
        rv = rotvecs(m[near_half_turn])
        angle[near_half_turn] = np.linalg.norm(rv, axis=-1)
        axis[near_half_turn] = rv / angle[near_half_turn][..., None]
    return axis, angle


def rodrigues(rotvec: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v by rotation vectors (broadcast over leading axes), exactly."""
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    safe = np.where(angle > 1e-12, angle, 1.0)
    k = rotvec / safe
    cos, sin = np.cos(angle), np.sin(angle)
    kv = np.sum(k * v, axis=-1, keepdims=True)
    return v * cos + np.cross(k, v) * sin + k * kv * (1.0 - cos)


def matrices_to_quats(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 4) quaternions as (w, x, y, z), w >= 0 (USD's GfQuat order)."""
    shape = m.shape[:-2]
    q = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(shape + (4,))


def quats_to_matrices(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    shape = q.shape[:-1]
    return Rotation.from_quat(q.reshape(-1, 4), scalar_first=True).as_matrix().reshape(
        shape + (3, 3))
