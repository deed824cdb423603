"""Forward kinematics of the hand skeleton, batched over frames (paper section 2.1, 2.6).

Each joint j rotates its bone (and everything distal) about its rest position p_j by a local
rotation given in rest-world axes (flexion, abduction and the bone's axial rotation,
:func:`local_rotations`): G_j(x) = G_parent(p_j + R_j (x - p_j)). Transforms are
returned as (rotation, translation) pairs with x' = rotation @ x + translation.
"""
from __future__ import annotations

import numpy as np

from usdhand.geometry.rotations import axis_angle_matrices


def local_rotations(flex_axes: np.ndarray, abd_axes: np.ndarray, flex_deg: np.ndarray,
                    abd_deg: np.ndarray, twist_axes: np.ndarray, twist_deg: np.ndarray
                    ) -> np.ndarray:
    """R_j = Rot(flex axis, flex) @ Rot(abduction axis, abd) @ Rot(twist axis, twist) per frame
    and joint -> (F, J, 3, 3): the bone turns about its own long axis (the twist axis, at
    rest) first, so its direction depends on flexion and abduction alone. The twist factor is
    applied only where its angle is not 0 (a pose without it costs no float change)."""
    rf = axis_angle_matrices(np.broadcast_to(flex_axes, flex_deg.shape + (3,)),
                             np.radians(flex_deg))
    ra = axis_angle_matrices(np.broadcast_to(abd_axes, abd_deg.shape + (3,)),
                             np.radians(abd_deg))
    local = rf @ ra
    turned = twist_deg != 0.0
    if np.any(turned):
        axes = np.broadcast_to(twist_axes, twist_deg.shape + (3,))[turned]
        local[turned] = local[turned] @ axis_angle_matrices(axes, np.radians(twist_deg[turned]))
    return local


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
    pivot = positions - np.einsum("fjab,jb->fja", local, positions)  # p_j - R_j p_j
    depth = np.zeros(joints, dtype=np.int64)
    for j in range(joints):
        depth[j] = 0 if parents[j] < 0 else depth[parents[j]] + 1
    for d in range(depth.max() + 1 if joints else 0):  # a level of the tree at a time
        js = np.flatnonzero(depth == d)
        if d == 0:
            rot[:, js], trans[:, js] = local[:, js], pivot[:, js]
            continue
        ps = parents[js]
        rp = rot[:, ps]
        rot[:, js] = rp @ local[:, js]
        trans[:, js] = np.einsum("fjab,fjb->fja", rp, pivot[:, js]) + trans[:, ps]
    return rot, trans
