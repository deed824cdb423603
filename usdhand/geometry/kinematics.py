"""Forward kinematics of the hand skeleton, batched over frames (paper section 2.1, 2.6).

Each joint j rotates its bone (and everything distal) about its rest position p_j by a local
rotation given in rest-world axes: G_j(x) = G_parent(p_j + R_j (x - p_j)). Transforms are
returned as (rotation, translation) pairs with x' = rotation @ x + translation.
"""
from __future__ import annotations

import numpy as np

from usdhand.geometry.rotations import axis_angle_matrices


def local_rotations(flex_axes: np.ndarray, abd_axes: np.ndarray, flex_deg: np.ndarray,
                    abd_deg: np.ndarray) -> np.ndarray:
    """R_j = Rot(flex axis, flex) @ Rot(abduction axis, abd) per frame and joint -> (F, J, 3, 3)."""
    rf = axis_angle_matrices(np.broadcast_to(flex_axes, flex_deg.shape + (3,)),
                             np.radians(flex_deg))
    ra = axis_angle_matrices(np.broadcast_to(abd_axes, abd_deg.shape + (3,)),
                             np.radians(abd_deg))
    return rf @ ra


def forward_kinematics(parents: np.ndarray, positions: np.ndarray,
                       local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World transforms of every joint's bone for a batch of frames.

    Parameters
    ----------
    parents : (J,) parent index per joint, -1 for the root; parents precede children.
    positions : (J, 3) rest positions (the pivots).
    local : (F, J, 3, 3) local rotations in rest-world axes.

    Returns
    -------
    rotation (F, J, 3, 3) and translation (F, J, 3).
    """
    frames, joints = local.shape[:2]
    rot = np.empty_like(local)
    trans = np.empty((frames, joints, 3))
    for j in range(joints):
        p = positions[j]
        pivot = p - local[:, j] @ p
        if parents[j] < 0:
            rot[:, j] = local[:, j]
            trans[:, j] = pivot
        else:
            rp, tp = rot[:, parents[j]], trans[:, parents[j]]
            rot[:, j] = rp @ local[:, j]
            trans[:, j] = np.einsum("fij,fj->fi", rp, pivot) + tp
    return rot, trans
