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

    Closed form from the trace and the skew part (cheaper than scipy's Rotation on small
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


def nearest_rotations(m: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """The rotation nearest each matrix (..., 3, 3): the orthogonal factor of its polar
    decomposition (SVD), a proper rotation even for a reflection. Matrices already
    orthonormal with det +1 (within ``tol``) are returned unchanged, bit for bit."""
    m = np.array(m, dtype=np.float64)
    gram = np.swapaxes(m, -1, -2) @ m
    rigid = (np.abs(gram - np.eye(3)).max(axis=(-2, -1)) <= tol) & (np.linalg.det(m) > 0)
    if not np.all(rigid):
        u, _, vt = np.linalg.svd(m[~rigid])
        fix = np.ones(u.shape[:-1])
        fix[..., 2] = np.sign(np.linalg.det(u @ vt))
        m[~rigid] = (u * fix[..., None, :]) @ vt
    return m


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a b of quaternions (..., 4) as (w, x, y, z), broadcast: the rotation
    b followed by a, like the matrix product A @ B."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugates (the inverse rotations of unit quaternions) of (..., 4) (w, x, y, z)."""
    return np.asarray(q, dtype=np.float64) * np.array([1.0, -1.0, -1.0, -1.0])


def euler_z(q: np.ndarray) -> np.ndarray:
    """The third angle c (radians) of the intrinsic X-Y-Z Euler decomposition of unit
    quaternions (..., 4) (w, x, y, z), R(q) = Rx(a) Ry(b) Rz(c) (:func:`euler_xy` gives a
    and b): the first row of Rx(a) Ry(b) Rz(c) is (cos b cos c, -cos b sin c, sin b), so
    c = atan2(-R01, R00) in [-pi, pi]; 0 at gimbal lock (cos b < 1e-9), as scipy takes it."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r00 = 1.0 - 2.0 * (y * y + z * z)
    r01 = 2.0 * (x * y - w * z)
    r12 = 2.0 * (y * z - w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    return np.where(np.hypot(r12, r22) < 1e-9, 0.0, np.arctan2(-r01, r00))


def euler_xy(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First two angles (radians) of the intrinsic X-Y-Z Euler decomposition of unit
    quaternions (..., 4) (w, x, y, z): R(q) = Rx(a) Ry(b) Rz(c); c is dropped.

    Expressed in a joint's frame (X its flexion axis, Y its abduction axis, Z the bone:
    ``q = conj(q_frame) q_rot q_frame``), a is the flexion, b the abduction and c the twist
    about the bone, which the rig has not. Closed form: the third column of Rx(a) Ry(b) Rz(c)
    is (sin b, -sin a cos b, cos a cos b), so a = atan2(-R12, R22) and
    b = atan2(R02, hypot(R12, R22)) (no arcsin, no clipping), with R's entries the
    quaternion's quadratic forms; a in [-pi, pi], b in [-pi/2, pi/2], scipy's
    ``Rotation.as_euler("XYZ")`` ranges. At gimbal lock (cos b < 1e-9) c is taken as 0, as
    scipy does, and a = atan2(R21, R11).
    """
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r02 = 2.0 * (x * z + w * y)
    r12 = 2.0 * (y * z - w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    cos_b = np.hypot(r12, r22)
    a = np.arctan2(-r12, r22)
    b = np.arctan2(r02, cos_b)
    lock = cos_b < 1e-9
    if np.any(lock):
        a = np.where(lock, np.arctan2(2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + z * z)), a)
    return a, b
