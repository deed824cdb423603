"""The direction solution: each joint's flexion and abduction from the tracked direction of
its bone, expressed in the rig's own frame of the parent bone, and the thumb metacarpal's
axial rotation, batched over frames.

A rig joint j turns its rest bone direction b by R_j = Rot(f, theta) Rot(a, phi) Rot(t, psi)
(flexion axis f, abduction axis a, both perpendicular to each other, and the axial rotation
about the bone's own axis t = b where the joint has one,
:func:`usdhand.geometry.kinematics.local_rotations`). For the tracked direction v of the bone,
seen from the posed parent (v = R_parent^T u), the component along f is untouched by the
flexion: f.v = sin(phi) f.(a x b) gives phi, then theta is the angle about f from Rot(a, phi) b
to v. One-DOF joints have phi = 0. The axial rotation leaves b where it is, so it is read from
what it turns:

* with orientations, from the bone's tracked frame: psi is the angle about t from a
  direction across the bone (f) to where (Rot(f, theta) Rot(a, phi))^T R_tracked carries it;
* from positions only, from the digit's joints beyond it: the psi whose direction solution of
  the next joints (flexion-only joints bend in their own planes, which the twist turns) leaves
  the smallest misfit of their bones, found on a grid over the limits and refined twice by
  the parabola through the best three values.

Each solved joint, clamped to its limits, becomes the parent rotation of the next, from the
palm outward, so nothing depends on the hand's size.
"""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import FINGERS, chain
from usdhand.geometry.rotations import axis_angle_matrices
from usdhand.tracking.rigjoints import bone_directions

GRID_STEP = 1.0
"""Degrees between the axial rotations tried first (positions only)."""
REFINE_STEP = 0.05
"""Degrees either side of the first parabola's minimum for the second."""


def _signed_angle(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angle (radians, (...)) about ``axis`` (3,) from ``a`` to ``b`` (..., 3), both projected
    onto the plane perpendicular to the axis."""
    a = a - (a @ axis)[..., None] * axis
    b = b - (b @ axis)[..., None] * axis
    return np.arctan2(np.cross(a, b) @ axis, np.einsum("...i,...i->...", a, b))


def _turn(axis: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) by ``deg`` (...) degrees about one ``axis`` (3,)."""
    return axis_angle_matrices(np.broadcast_to(axis, deg.shape + (3,)), np.radians(deg))


class _Joints:
    """The rig's joints as the direction solution reads them: per joint, its DOFs by kind
    ({kind: DOF index}), rest bone direction and axes."""

    def __init__(self, rig) -> None:
        self.rig = rig
        self.dofs = rig.dofs
        self.bones = bone_directions(rig)
        self.kinds: dict[int, dict[str, int]] = {}
        for d, (j, kind) in enumerate(zip(rig.dofs.joints, rig.dofs.kinds)):
            self.kinds.setdefault(int(j), {})[str(kind)] = d

    def clip(self, d: int, deg: np.ndarray) -> np.ndarray:
        return np.clip(deg, self.dofs.lower[d], self.dofs.upper[d])

    def bend(self, j: int, v: np.ndarray) -> tuple[dict[int, np.ndarray], np.ndarray]:
        """Flexion and abduction of joint ``j`` for its bone's direction ``v`` (..., 3) in the
        posed parent's frame: ({DOF: in-limit degrees}, Rot(f, theta) Rot(a, phi))."""
        kinds, axes = self.kinds[j], self.rig.axes
        b, f_axis, a_axis = self.bones[j], axes.flex[j], axes.abd[j]
        out = {}
        phi = np.zeros(v.shape[:-1])
        if "abd" in kinds:
            lever = float(np.cross(a_axis, b) @ f_axis)
            phi = np.degrees(np.arcsin(np.clip((v @ f_axis) / lever, -1.0, 1.0)))
            phi = out[kinds["abd"]] = self.clip(kinds["abd"], phi)
        local_a = _turn(a_axis, phi)
        theta = self.clip(kinds["flex"], np.degrees(_signed_angle(local_a @ b, v, f_axis)))
        out[kinds["flex"]] = theta
        return out, _turn(f_axis, theta) @ local_a


def _unit_dirs(x: np.ndarray, a: int, b: int) -> np.ndarray:
    u = x[:, b] - x[:, a]
    return u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)


def _twist_from_frame(joints: _Joints, j: int, swing: np.ndarray, bone: np.ndarray
                      ) -> np.ndarray:
    """Axial rotation (F,) degrees of joint ``j`` from its tracked bone rotation ``bone``
    (F, 3, 3), its parent's posed rotation times its flexion and abduction being ``swing``."""
    axes = joints.rig.axes
    across = axes.flex[j]  # perpendicular to the bone, so to the twist axis
    turned = np.einsum("fba,fbc,c->fa", swing, bone, across)
    return np.degrees(_signed_angle(np.broadcast_to(across, turned.shape), turned,
                                    axes.twist[j]))


def _twist_from_positions(joints: _Joints, j: int, swing: np.ndarray, x: np.ndarray,
                          after: list[tuple[int, int]]) -> np.ndarray:
    """Axial rotation (F,) degrees of joint ``j`` from the bones ``after`` it ((joint, child)
    pairs) of the tracked positions ``x`` (F, J, 3): the least misfit of their direction
    solution (see the module doc)."""
    d = joints.kinds[j]["rot"]
    lo, hi = joints.dofs.lower[d], joints.dofs.upper[d]
    axis = joints.rig.axes.twist[j]
    dirs = [_unit_dirs(x, a, b) for a, b in after]

    def misfit(psi: np.ndarray) -> np.ndarray:  # psi (F, G) -> (F, G)
        parent = swing[:, None] @ _turn(axis, psi)
        cost = np.zeros(psi.shape)
        for (a, _), u in zip(after, dirs):
            if a not in joints.kinds:
                continue
            v = np.einsum("fgba,fb->fga", parent, u)
            _, local = joints.bend(a, v)
            cost += np.sum((local @ joints.bones[a] - v) ** 2, axis=-1)
            parent = parent @ local
        return cost

    n = len(x)
    grid = np.linspace(lo, hi, max(int(np.ceil((hi - lo) / GRID_STEP)) + 1, 2))
    cost = misfit(np.broadcast_to(grid, (n, len(grid))))
    k = np.clip(np.argmin(cost, axis=1), 1, len(grid) - 2)
    best = grid[k] + _parabola(cost[np.arange(n), k - 1], cost[np.arange(n), k],
                               cost[np.arange(n), k + 1], grid[1] - grid[0])
    h = REFINE_STEP
    around = misfit(np.clip(best[:, None] + np.array([-h, 0.0, h]), lo - h, hi + h))
    best = best + _parabola(*around.T, h)
    return joints.clip(d, best)


def _parabola(below: np.ndarray, at: np.ndarray, above: np.ndarray, h: float) -> np.ndarray:
    """Offset of the minimum of the parabola through (-h, below), (0, at), (h, above), kept
    within one step (a flat or concave triple: no offset)."""
    curve = below - 2.0 * at + above
    safe = np.where(curve > 0, curve, 1.0)
    return np.where(curve > 0, np.clip(0.5 * h * (below - above) / safe, -h, h), 0.0)


def direction_angles(rig, targets: np.ndarray, bones: np.ndarray | None = None) -> np.ndarray:
    """In-limit angles (F, 25) in ``rig.dofs.names`` order from target joint positions
    (F, 25, 3) in the rig's rest hand space and, when given, the tracked bone rotations
    (F, 25, 3, 3) in that space (:attr:`~usdhand.tracking.handspace.HandSpace.bones`); the
    wrist DOFs stay 0. A joint the recording lacks (NaN: MediaPipe's metacarpal bases) is
    taken at its rest place."""
    names = list(rig.joint_names)
    rest = np.asarray(rig.joint_positions, np.float64)
    x = np.where(np.isnan(targets), rest[None], targets)
    joints = _Joints(rig)
    nf = len(x)
    out = np.zeros((nf, len(rig.dofs.names)))
    for finger in FINGERS:
        parent = np.broadcast_to(np.eye(3), (nf, 3, 3))
        ids = [names.index(n) for n in chain(finger)]
        pairs = list(zip(ids[:-1], ids[1:]))
        for i, (j, child) in enumerate(pairs):
            kinds = joints.kinds.get(j, {})
            if not kinds:
                continue  # no DOF: the bone moves with its parent
            v = np.einsum("fba,fb->fa", parent, _unit_dirs(x, j, child))
            angles, local = joints.bend(j, v)
            for d, a in angles.items():
                out[:, d] = a
            parent = parent @ local
            if "rot" in kinds:
                frame = None if bones is None else bones[:, j]
                if frame is not None and not np.isnan(frame).any():
                    psi = joints.clip(kinds["rot"], _twist_from_frame(joints, j, parent, frame))
                else:
                    psi = _twist_from_positions(joints, j, parent, x, pairs[i + 1:])
                out[:, kinds["rot"]] = psi
                parent = parent @ _turn(rig.axes.twist[j], psi)
    return out
