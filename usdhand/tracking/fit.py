"""The position fit: a few bounded Levenberg-Marquardt steps per frame on the tracked joint
and fingertip positions, all frames batched (each frame its own small dense problem and its
own damping), started from the direction solution.

The unknowns are the rig's DOFs except the wrist's (the palm is already aligned), kept inside
the rig's limits by a projected Levenberg-Marquardt method (Kanzow, Yamashita and Fukushima,
"Levenberg-Marquardt methods with strong local convergence properties for solving nonlinear
equations with convex constraints", J. Comput. Appl. Math. 2004): a DOF at a limit that the
gradient pushes outward is held, the damped Gauss-Newton step (J^T J + lambda diag(J^T J))
dx = -J^T r of the others is projected onto the limits, and a frame takes it only when its
cost falls (else its lambda grows), so every iterate is a pose the rig can make and nothing is
clamped afterwards.

The residuals (all in rig units, so one weighting fits any hand size) are

* positions: w_k (x_k(angles) - target_k) for the tracked joints the DOFs move, fingertips
  weighted more than the other joints;
* contacts: c_p ((x_thumb tip - x_tip) - (target_thumb tip - target_tip)) for the thumb tip
  and each fingertip, c_p = :data:`CONTACT_WEIGHT` exp(-(d / d0)^2) falling with their
  tracked distance d (d0 = :data:`CONTACT_DISTANCE` hand lengths): tips that touch or nearly
  touch in the recording (a pinch) keep their relative place on the rig however its
  proportions differ, where absolute positions alone would leave a gap;
* a prior: p (angles - direction solution), p = :data:`PRIOR` hand lengths per radian, so a
  finger whose proportions differ is not bent out of its tracked shape (a zig-zag of its
  joints) to chase an absolute fingertip position it cannot reach.

On exact data of the rig's own proportions every residual is 0 at the direction solution.
The Jacobian is analytic: a revolute DOF with
posed axis w through the posed joint c moves a joint x below it by w x (x - c) per radian
(:meth:`PositionFit.posed_axes`, :func:`usdhand.geometry.kinematics.local_rotations`).
"""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import FINGERS
from usdhand.geometry.rotations import axis_angle_matrices
from usdhand.rig.pose import joint_angles
from usdhand.tracking.rigjoints import posed_joints

FIXED_DOFS = ("wrist_flex", "wrist_dev")
"""DOFs the fit leaves at 0: no hand tracker sees the forearm they turn the hand against."""
TIP_WEIGHT = 1.0
"""Weight of a fingertip's position residual."""
JOINT_WEIGHT = 0.25
"""Weight of another tracked joint's position residual."""
CONTACT_WEIGHT = 10.0
"""Weight of the thumb-tip-to-fingertip residual of tips that touch in the recording."""
CONTACT_DISTANCE = 0.1
"""Tracked tip distance, in hand lengths (wrist to middle fingertip), at which the contact
weight has fallen to 1/e."""
PRIOR = 0.5
"""Weight of the angles' distance from the direction solution, in hand lengths per radian
(a lever of that length turning by the angle)."""
MAX_STEPS = 10
"""Levenberg-Marquardt steps per frame (the direction solution starts it close)."""
_LAMBDA = 1e-3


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
                 tip_weight: float = TIP_WEIGHT, joint_weight: float = JOINT_WEIGHT,
                 contact_weight: float = CONTACT_WEIGHT, prior: float = PRIOR):
        self.rig = rig
        dofs = rig.dofs
        self.free = np.array([d for d, n in enumerate(dofs.names) if n not in FIXED_DOFS])
        below = _descendants(np.asarray(rig.parents))
        dof_joint = dofs.joints[self.free]
        moved = below[dof_joint].any(axis=0)
        self.rows = np.flatnonzero(observed & moved)  # residual joints
        tips = {list(rig.joint_names).index(f"{f}_tip") for f in FINGERS}
        self.weights = np.array([tip_weight if j in tips else joint_weight
                                 for j in self.rows])
        self.targets = targets[:, self.rows]
        # one frame's Jacobian pattern: residual joint r x free DOF c
        self.pattern = np.nonzero(below[dof_joint][:, self.rows].T)
        self.lower = dofs.lower[self.free]
        self.upper = dofs.upper[self.free]
        rows = list(self.rows)
        names = list(rig.joint_names)
        thumb = rows.index(names.index("thumb_tip"))
        self.pairs = np.array([(thumb, rows.index(names.index(f"{f}_tip")))
                               for f in FINGERS[1:]])
        gap = np.linalg.norm(self.targets[:, self.pairs[:, 0]]
                             - self.targets[:, self.pairs[:, 1]], axis=2)
        d0 = CONTACT_DISTANCE * rig.frame.length
        self.contact = contact_weight * np.exp(-(gap / d0) ** 2)  # (F, P)
        self.prior = prior * rig.frame.length * np.pi / 180.0
        self.start = None

    def full(self, x: np.ndarray) -> np.ndarray:
        """All DOFs (F, 25) from the free ones (F, D)."""
        a = np.zeros((len(x), len(self.rig.dofs.names)))
        a[:, self.free] = x
        return a

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (F, R) and Jacobian (F, R, D) (per degree) at free angles x (F, D)."""
        rig = self.rig
        nf = len(x)
        pos, rot = posed_joints(rig, self.full(x))
        j = rig.dofs.joints[self.free]
        axes = self.posed_axes(x, rot)
        r_idx, c_idx = self.pattern
        lever = pos[:, self.rows[r_idx]] - pos[:, j[c_idx]]  # (F, nnz, 3)
        d = np.cross(axes[:, c_idx], lever) * (np.pi / 180.0)
        jac = np.zeros((nf, len(self.rows), 3, len(self.free)))
        jac[:, r_idx, :, c_idx] = np.swapaxes(d, 0, 1)
        err = pos[:, self.rows] - self.targets
        w = self.weights[:, None]
        a, b = self.pairs.T
        c = self.contact[:, :, None]
        res = [(err * w).reshape(nf, -1), (c * (err[:, a] - err[:, b])).reshape(nf, -1)]
        jacs = [(jac * w[:, :, None]).reshape(nf, -1, len(self.free)),
                (c[..., None] * (jac[:, a] - jac[:, b])).reshape(nf, -1, len(self.free))]
        if self.start is not None and self.prior > 0:
            res.append(self.prior * (x - self.start))
            jacs.append(np.broadcast_to(self.prior * np.eye(len(self.free)),
                                        (nf, len(self.free), len(self.free))))
        return np.concatenate(res, axis=1), np.concatenate(jacs, axis=1)

    def posed_axes(self, x: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """(F, D, 3) each free DOF's posed axis at free angles x (F, D) with bone rotations
        ``rot`` (F, J, 3, 3): R_j = Rot(f) Rot(a) Rot(t) turns the flexion axis with the
        parent bone, the abduction axis with the parent and the flexion (the joint's bone
        untwisted), the twist axis with the joint's own bone."""
        rig, dofs = self.rig, self.rig.dofs
        j = dofs.joints[self.free]
        kind = dofs.kinds[self.free]
        parent = np.asarray(rig.parents)[j]
        ax = rig.axes
        axis_rest = np.select([kind[:, None] == "flex", kind[:, None] == "abd"],
                              [ax.flex[j], ax.abd[j]], ax.twist[j])
        flex = kind == "flex"
        turn = np.where(flex[None, :, None, None], rot[:, np.maximum(parent, 0)], rot[:, j])
        axes = np.einsum("fdab,db->fda", turn, axis_rest)
        twist = joint_angles(rig, self.full(x))["rot"]  # (F, J)
        for d in np.flatnonzero((kind == "abd") & np.any(twist[:, j] != 0.0, axis=0)):
            back = axis_angle_matrices(np.broadcast_to(ax.twist[j[d]], (len(x), 3)),
                                       -np.radians(twist[:, j[d]]))
            axes[:, d] = np.einsum("fab,fbc,c->fa", rot[:, j[d]], back, ax.abd[j[d]])
        return axes

    def solve(self, start: np.ndarray, max_steps: int = MAX_STEPS) -> np.ndarray:
        """In-limit angles (F, 25) fitted from ``start`` (F, 25) (see the module doc)."""
        lo, hi = self.lower, self.upper
        x = np.clip(start[:, self.free], lo, hi)
        self.start = x.copy()
        res, jac = self.evaluate(x)
        cost = np.einsum("fr,fr->f", res, res)
        lam = np.full(len(x), _LAMBDA)
        eye = np.eye(len(self.free))
        for _ in range(max_steps):
            g = np.einsum("frd,fr->fd", jac, res)
            h = np.einsum("frd,fre->fde", jac, jac)
            held = ((x <= lo + 1e-9) & (g > 0)) | ((x >= hi - 1e-9) & (g < 0))
            keep = ~held
            diag = np.einsum("fdd->fd", h)
            a = h + lam[:, None, None] * (diag + 1e-9)[:, :, None] * eye
            a = np.where(keep[:, :, None] & keep[:, None, :], a, eye)
            step = np.linalg.solve(a, (-g * keep)[..., None])[..., 0]
            x_new = np.clip(x + step, lo, hi)
            res_new, jac_new = self.evaluate(x_new)
            cost_new = np.einsum("fr,fr->f", res_new, res_new)
            better = cost_new < cost
            done = (np.abs(cost - cost_new) <= 1e-12 * (1.0 + cost)) \
                | (np.abs(x_new - x).max(axis=1) < 1e-6)
            x[better], res[better], jac[better] = x_new[better], res_new[better], \
                jac_new[better]
            cost = np.where(better, cost_new, cost)
            lam = np.where(better, lam / 3.0, lam * 4.0)
            if np.all(done):
                break
        return self.full(x)
