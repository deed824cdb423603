"""Checks of the joint poses a tracking file holds: unit quaternions, rigid matrices, and the
agreement of the two when a joint carries both (vectorized over all joints of a file).

Each check returns the flat index of the first bad pose (or -1) so the reader can name its
frame and joint.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

UNIT_TOLERANCE = 1e-3
"""A quaternion is unit when its length is within this of 1 (as XRRigidTransform's are)."""
RIGID_TOLERANCE = 1e-3
"""A matrix is rigid when its 3x3 part is orthonormal with determinant +1 to this, and its
last row is (0, 0, 0, 1) to this."""
AGREE_ROTATION = 1e-3
"""Largest difference (matrix entries) between a joint's orientation and its matrix."""
AGREE_POSITION = 1e-4
"""Largest distance (metres, plus 1e-6 of the distance from the origin) between a joint's
position and its matrix's translation."""


def first(bad: np.ndarray) -> int:
    """Index of the first True in a flat boolean array, or -1."""
    hit = np.flatnonzero(bad)
    return int(hit[0]) if hit.size else -1


def bad_quaternion(q: np.ndarray) -> tuple[int, str]:
    """The first quaternion (N, 4) that is not unit within :data:`UNIT_TOLERANCE`, with why."""
    norm = np.linalg.norm(q, axis=-1)
    i = first(np.abs(norm - 1.0) > UNIT_TOLERANCE)
    return i, (f"orientation {np.round(q[i], 6).tolist()} is not a unit quaternion "
               f"(length {norm[i]:.6g})" if i >= 0 else "")


def split_matrices(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Column-major 4x4 matrices as 16 numbers (N, 16) -> rotation (N, 3, 3) acting on
    column vectors, translation (N, 3), last row (N, 4)."""
    cols = m.reshape(-1, 4, 4)  # cols[n, c] = column c
    full = np.swapaxes(cols, 1, 2)  # full[n, r, c]
    return full[:, :3, :3], full[:, :3, 3], full[:, 3, :]


def bad_matrix(m: np.ndarray) -> tuple[int, str]:
    """The first matrix (N, 16) that is not a rigid transform, with why."""
    rot, _, last = split_matrices(m)
    ortho = np.abs(np.swapaxes(rot, 1, 2) @ rot - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(rot)
    row = np.abs(last - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    bad = (ortho > RIGID_TOLERANCE) | (np.abs(det - 1.0) > RIGID_TOLERANCE) \
        | (row > RIGID_TOLERANCE)
    i = first(bad)
    if i < 0:
        return -1, ""
    if row[i] > RIGID_TOLERANCE:
        why = f"its last row is {np.round(last[i], 6).tolist()}, not [0, 0, 0, 1]"
    elif ortho[i] > RIGID_TOLERANCE:
        why = f"its 3x3 part is not orthonormal (off by {ortho[i]:.3g}: scale or shear)"
    else:
        why = f"its 3x3 part has determinant {det[i]:.6g} (a mirror), not +1"
    return i, f"matrix is not a rigid transform: {why}"


def matrix_quaternions(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) (N, 4) of rigid column-major matrices (N, 16)."""
    rot, _, _ = split_matrices(m)
    return Rotation.from_matrix(rot).as_quat()


def quaternion_matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) (x, y, z, w)."""
    shape = q.shape[:-1]
    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(shape + (3, 3))


def disagreement(position: np.ndarray, quat: np.ndarray, m: np.ndarray) -> tuple[int, str]:
    """The first joint (N) whose position (N, 3) and orientation (N, 4) differ from its
    matrix (N, 16), with by how much."""
    rot, move, _ = split_matrices(m)
    dist = np.linalg.norm(position - move, axis=1)
    turn = np.abs(quaternion_matrices(quat) - rot).max(axis=(1, 2))
    far = dist > AGREE_POSITION + 1e-6 * np.linalg.norm(move, axis=1)
    i = first(far | (turn > AGREE_ROTATION))
    if i < 0:
        return -1, ""
    if far[i]:
        return i, f"position and matrix disagree by {dist[i]:.3g} m"
    return i, f"orientation and matrix disagree (by {turn[i]:.3g} in a matrix entry)"
