"""The direction solution: each joint's flexion and abduction from the tracked direction of
its bone, expressed in the rig's own frame of the parent bone, batched over frames.

A rig joint j turns its rest bone direction b by R_j = Rot(f, theta) Rot(a, phi) (flexion
axis f, abduction axis a, both perpendicular to each other,
:func:`usdhand.geometry.kinematics.local_rotations`). For the tracked direction v of the bone,
seen from the posed parent (v = R_parent^T u), the component along f is untouched by the
flexion: f.v = sin(phi) f.(a x b) gives phi, then theta is the angle about f from Rot(a, phi) b
to v. One-DOF joints have phi = 0. Each solved joint, clamped to its limits, becomes the
parent rotation of the next, from the palm outward, so nothing depends on the hand's size.
"""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import FINGERS, chain
from usdhand.geometry.rotations import axis_angle_matrices
from usdhand.tracking.rigjoints import bone_directions


def _signed_angle(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angle (radians, F) about ``axis`` (3,) from ``a`` to ``b`` (F, 3), both projected onto
    the plane perpendicular to the axis."""
    a = a - (a @ axis)[:, None] * axis
    b = b - (b @ axis)[:, None] * axis
    return np.arctan2(np.cross(a, b) @ axis, np.einsum("fi,fi->f", a, b))


def direction_angles(rig, targets: np.ndarray) -> np.ndarray:
    """In-limit angles (F, 24) in ``rig.dofs.names`` order from target joint positions
    (F, 25, 3) in the rig's rest hand space; the wrist DOFs stay 0. A joint the recording
    lacks (NaN: MediaPipe's metacarpal bases) is taken at its rest place."""
    names = list(rig.joint_names)
    dofs = rig.dofs
    rest = np.asarray(rig.joint_positions, np.float64)
    x = np.where(np.isnan(targets), rest[None], targets)
    bones = bone_directions(rig)
    nf = len(x)
    out = np.zeros((nf, len(dofs.names)))
    joint_dofs: dict[int, dict[str, int]] = {}
    for d, (j, flex) in enumerate(zip(dofs.joints, dofs.is_flex)):
        joint_dofs.setdefault(int(j), {})["flex" if flex else "abd"] = d
    for finger in FINGERS:
        parent = np.broadcast_to(np.eye(3), (nf, 3, 3))
        ids = [names.index(n) for n in chain(finger)]
        for j, child in zip(ids[:-1], ids[1:]):
            kinds = joint_dofs.get(j, {})
            if not kinds:
                continue  # no DOF: the bone moves with its parent
            u = x[:, child] - x[:, j]
            u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
            v = np.einsum("fba,fb->fa", parent, u)
            b = bones[j]
            f_axis, a_axis = rig.axes.flex[j], rig.axes.abd[j]
            phi = np.zeros(nf)
            if "abd" in kinds:
                da = kinds["abd"]
                lever = float(np.cross(a_axis, b) @ f_axis)
                phi = np.arcsin(np.clip((v @ f_axis) / lever, -1.0, 1.0))
                phi = np.radians(np.clip(np.degrees(phi), dofs.lower[da], dofs.upper[da]))
                out[:, da] = np.degrees(phi)
            local_a = axis_angle_matrices(np.broadcast_to(a_axis, (nf, 3)), phi)
            w = local_a @ b
            df = kinds["flex"]
            theta = np.clip(np.degrees(_signed_angle(w, v, f_axis)), dofs.lower[df],
                            dofs.upper[df])
            out[:, df] = theta
            local_f = axis_angle_matrices(np.broadcast_to(f_axis, (nf, 3)), np.radians(theta))
            parent = parent @ local_f @ local_a
    return out
