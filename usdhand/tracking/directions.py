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

* from positions, from the digit's joints beyond it: the psi whose direction solution of
  the next joints (flexion-only joints bend in their own planes, which the twist turns) leaves
  the smallest misfit of their bones, found on a grid over the limits (and
  :data:`GRID_MARGIN` beyond) and refined twice by the parabola through the best three
  values;
* with orientations, from the bone's tracked frame: the third angle of the tracked joint
  rotation's X-Y-Z decomposition in the frame (f, a, f x a) (t is f x a or its opposite),
  plus one constant over the recording, the weighted median of the positions' psi minus it
  (each frame weighted by how sharply its positions tell psi): the frames carry the
  frame-to-frame motion (exact where the positions are noisy), the constant removes the
  runtime's own convention for the roll of its joint frames about the bone (a real hand's is
  not the rig's).

Each solved joint, clamped to its limits, becomes the parent rotation of the next, from the
palm outward, so nothing depends on the hand's size.
"""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import FINGERS, chain
from usdhand.geometry.rotations import axis_angle_matrices, euler_z, matrices_to_quats
from usdhand.tracking.rigjoints import bone_directions

GRID_STEP = 1.0
"""Degrees between the axial rotations tried first (from positions)."""
GRID_MARGIN = 30.0
"""Degrees the grid reaches beyond the limits (so a rotation beyond them is told, not cut)."""
TWIST_CHUNK = 1024
"""Frames whose grid is evaluated together (bounds the memory)."""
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


def _twist_from_frame(joints: _Joints, j: int, parent: np.ndarray, bone: np.ndarray
                      ) -> np.ndarray:
    """Axial rotation (F,) degrees of joint ``j`` from its tracked bone rotation ``bone``
    (F, 3, 3), its parent's posed rotation being ``parent``: the third angle of the joint's
    rotation Rot(f, theta) Rot(a, phi) Rot(t, psi) in the frame (f, a, f x a), whatever the
    bone's tracked direction (the frame alone, not the noisier positions)."""
    axes = joints.rig.axes
    f, a = axes.flex[j], axes.abd[j]
    basis = np.stack([f, a, np.cross(f, a)], axis=1)
    local = basis.T @ np.swapaxes(parent, 1, 2) @ bone @ basis
    along = np.sign(basis[:, 2] @ axes.twist[j])
    return along * np.degrees(euler_z(matrices_to_quats(local)))


def _twist_from_positions(joints: _Joints, j: int, swing: np.ndarray, x: np.ndarray,
                          after: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Axial rotation (F,) degrees of joint ``j`` from the bones ``after`` it ((joint, child)
    pairs) of the tracked positions ``x`` (F, J, 3), the least misfit of their direction
    solution (see the module doc), not yet clamped to the limits; and how sharply the misfit
    rises about it (F,), its curvature (0 where the least lies at the grid's end), which
    weighs the frames in :func:`_frame_offset`."""
    d = joints.kinds[j]["rot"]
    lo, hi = joints.dofs.lower[d] - GRID_MARGIN, joints.dofs.upper[d] + GRID_MARGIN
    axis = joints.rig.axes.twist[j]
    grid = np.linspace(lo, hi, max(int(np.ceil((hi - lo) / GRID_STEP)) + 1, 3))
    h = REFINE_STEP
    psi, weight = np.empty(len(x)), np.empty(len(x))
    for s in range(0, len(x), TWIST_CHUNK):  # the grid's arrays grow with frames x grid
        part = slice(s, s + TWIST_CHUNK)
        dirs = [_unit_dirs(x[part], a, b) for a, b in after]

        def misfit(turns: np.ndarray) -> np.ndarray:  # (f, G) -> (f, G)
            parent = swing[part, None] @ _turn(axis, turns)
            cost = np.zeros(turns.shape)
            for (a, _), u in zip(after, dirs):
                if a not in joints.kinds:
                    continue
                v = np.einsum("fgba,fb->fga", parent, u)
                _, local = joints.bend(a, v)
                cost += np.sum((local @ joints.bones[a] - v) ** 2, axis=-1)
                parent = parent @ local
            return cost

        n = len(dirs[0])
        cost = misfit(np.broadcast_to(grid, (n, len(grid))))
        k = np.argmin(cost, axis=1)
        inside = (k > 0) & (k < len(grid) - 1)
        k = np.clip(k, 1, len(grid) - 2)
        rows = np.arange(n)
        best = grid[k] + _parabola(cost[rows, k - 1], cost[rows, k], cost[rows, k + 1],
                                   grid[1] - grid[0])
        below, at, above = misfit(best[:, None] + np.array([-h, 0.0, h])).T
        psi[part] = best + _parabola(below, at, above, h)
        weight[part] = np.where(inside, np.maximum(below - 2.0 * at + above, 0.0), 0.0) \
            / (2.0 * h * h)
    return psi, weight


def _frame_offset(from_frames: np.ndarray, from_positions: np.ndarray, weight: np.ndarray
                  ) -> float:
    """The constant (degrees) that carries a tracker's axial rotations, read from its own
    joint frames, onto the rig's, read from the positions: the weighted median over the
    recording of their difference, each frame weighted by how sharply its positions tell the
    rotation (robust to the frames whose positions mislead; 0 when none tells it)."""
    diff = (from_positions - from_frames + 180.0) % 360.0 - 180.0
    order = np.argsort(diff)
    cum = np.cumsum(weight[order])
    if not cum[-1] > 0:
        return 0.0
    return float(diff[order][np.searchsorted(cum, 0.5 * cum[-1])])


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
            above, parent = parent, parent @ local
            if "rot" in kinds:
                psi, weight = _twist_from_positions(joints, j, parent, x, pairs[i + 1:])
                frame = None if bones is None else bones[:, j]
                if frame is not None and not np.isnan(frame).any():
                    tracked = _twist_from_frame(joints, j, above, frame)
                    psi = tracked + _frame_offset(tracked, psi, weight)
                psi = joints.clip(kinds["rot"], psi)
                out[:, kinds["rot"]] = psi
                parent = parent @ _turn(rig.axes.twist[j], psi)
    return out
