"""The position fit: a few bounded least-squares steps on the tracked joint and fingertip
positions, all frames in one sparse problem (each frame's block independent), started from
the direction solution.

The unknowns are the rig's DOFs except the wrist's (the palm is already aligned), bounded by
the rig's limits (scipy's trust-region reflective method keeps every iterate inside them, so
nothing is clamped afterwards). The residuals are w_k (x_k(angles) - target_k) for the
tracked joints the DOFs move, fingertips weighted more, so a contact the recording shows
(a pinch) is what the fit keeps when the rig's proportions differ. The Jacobian is analytic:
a revolute DOF with posed axis w through the posed joint c moves a joint x below it by
w x (x - c) per radian (the flexion axis turns with the parent bone, the abduction axis with
the joint's own, :func:`usdhand.geometry.kinematics.local_rotations`).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

from usdhand.io.asset import FINGERS
from usdhand.tracking.rigjoints import posed_joints

FIXED_DOFS = ("wrist_flex", "wrist_dev")
"""DOFs the fit leaves at 0: no hand tracker sees the forearm they turn the hand against."""
TIP_WEIGHT = 1.0
JOINT_WEIGHT = 0.5
MAX_STEPS = 12
"""Function evaluations per fit (the direction solution starts it close)."""


def _descendants(parents: np.ndarray) -> np.ndarray:
    """(J, J) bool: below[j, k] when k is a strict descendant of j."""
    n = len(parents)
    below = np.zeros((n, n), dtype=bool)
    for k in range(n):
        p = parents[k]
        while p >= 0:
            below[p, k] = True
            p = parents[p]
    return below


class PositionFit:
    """The fit problem of one rig and one set of tracked joints (see the module doc)."""

    def __init__(self, rig, targets: np.ndarray, observed: np.ndarray,
                 tip_weight: float = TIP_WEIGHT, joint_weight: float = JOINT_WEIGHT):
        self.rig = rig
        dofs = rig.dofs
        self.free = np.array([d for d, n in enumerate(dofs.names) if n not in FIXED_DOFS])
        self.n_frames = len(targets)
        below = _descendants(np.asarray(rig.parents))
        dof_joint = dofs.joints[self.free]
        moved = below[dof_joint].any(axis=0)
        self.rows = np.flatnonzero(observed & moved)  # residual joints
        tips = {list(rig.joint_names).index(f"{f}_tip") for f in FINGERS}
        self.weights = np.array([tip_weight if j in tips else joint_weight
                                 for j in self.rows])
        self.targets = targets[:, self.rows]
        # sparsity of one frame's block: residual (joint r, axis) x free DOF c
        r_idx, c_idx = np.nonzero(below[dof_joint][:, self.rows].T)
        self.pattern = (r_idx, c_idx)
        self.lower = np.tile(dofs.lower[self.free], self.n_frames)
        self.upper = np.tile(dofs.upper[self.free], self.n_frames)
        nr, nc = len(self.rows) * 3, len(self.free)
        per = len(r_idx) * 3
        f = np.repeat(np.arange(self.n_frames), per)
        rr = np.tile((r_idx[:, None] * 3 + np.arange(3)).ravel(), self.n_frames)
        cc = np.tile(np.repeat(c_idx, 3), self.n_frames)
        self._jac_rows = f * nr + rr
        self._jac_cols = f * nc + cc
        self._shape = (self.n_frames * nr, self.n_frames * nc)

    def full(self, x: np.ndarray) -> np.ndarray:
        """All DOFs (F, 24) from the free ones, flattened."""
        a = np.zeros((self.n_frames, len(self.rig.dofs.names)))
        a[:, self.free] = x.reshape(self.n_frames, -1)
        return a

    def residuals(self, x: np.ndarray) -> np.ndarray:
        pos, _ = posed_joints(self.rig, self.full(x))
        return ((pos[:, self.rows] - self.targets) * self.weights[:, None]).ravel()

    def jacobian(self, x: np.ndarray) -> csr_matrix:
        rig = self.rig
        a = self.full(x)
        pos, rot = posed_joints(rig, a)
        dofs = rig.dofs
        j = dofs.joints[self.free]
        parent = np.asarray(rig.parents)[j]
        flex = dofs.is_flex[self.free]
        axis_rest = np.where(flex[:, None], rig.axes.flex[j], rig.axes.abd[j])
        turn = np.where(flex[None, :, None, None], rot[:, np.maximum(parent, 0)], rot[:, j])
        axes = np.einsum("fdab,db->fda", turn, axis_rest)  # (F, D, 3)
        r_idx, c_idx = self.pattern
        lever = pos[:, self.rows[r_idx]] - pos[:, j[c_idx]]  # (F, nnz, 3)
        d = np.cross(axes[:, c_idx], lever) * (np.pi / 180.0) * self.weights[r_idx, None]
        return csr_matrix((d.ravel(), (self._jac_rows, self._jac_cols)), shape=self._shape)

    def solve(self, start: np.ndarray, max_steps: int = MAX_STEPS) -> np.ndarray:
        """In-limit angles (F, 24) fitted from ``start`` (F, 24)."""
        x0 = np.clip(start[:, self.free].ravel(), self.lower, self.upper)
        res = least_squares(self.residuals, x0, jac=self.jacobian,
                            bounds=(self.lower, self.upper), method="trf",
                            tr_solver="lsmr", max_nfev=max_steps, x_scale=1.0)
        return self.full(np.clip(res.x, self.lower, self.upper))
