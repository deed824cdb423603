"""The finger joints a hand folds at, shared by the ``selfIntersection`` and ``volume`` stages.

Every joint a sweep bends through gets one (:mod:`usdhand.rig.foldjoints`): MP, PIP and DIP
of the fingers, MP and IP of the thumb; not the CMC and not the tip. Each
is the sweep's joint key (at rest on the joint, posed with half the joint's rotation), so its
posed frame's z axis is the normal of the joint's bisector plane, x its palmar and y its
lateral direction in that plane.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdhand.deformers.sweep_stage import posed_sweep_keys
from usdhand.errors import RigError
from usdhand.geometry.joint_planes import joint_gate
from usdhand.rig.foldjoints import RADIUS_SPAN, fold_joint_keys, fold_joint_name, joint_ring
from usdhand.stages.base import FrameBatch

__all__ = ["RADIUS_SPAN", "FoldJoint", "FoldJoints", "joint_radius"]


@dataclass
class FoldJoint:
    """One joint of one sweep: its curve parameters and rest geometry."""

    sweep: int
    t_joint: float
    t_prev: float
    t_next: float
    center: np.ndarray
    normal: np.ndarray
    radius: float
    level: int
    """Where along its digit: 0 at the MP, 1 at the PIP (thumb: IP), 2 at the DIP."""

    def gate(self, rig) -> np.ndarray:
        """Each vertex's membership (N,) of this joint's fold region (see
        :func:`~usdhand.geometry.joint_planes.joint_gate`)."""
        return joint_gate(rig.rest_points, rig.bind_t[:, self.sweep],
                          rig.weights[:, self.sweep], self.t_joint, self.t_prev, self.t_next,
                          self.center, self.radius)


def joint_radius(rest: np.ndarray, t: np.ndarray, weight: np.ndarray, t_joint: float,
                 t_prev: float, t_next: float, center: np.ndarray, joint: str = "a finger "
                 "joint") -> float:
    """The cross-section radius of the skin around one joint, from the rest mesh; a
    :class:`RigError` when no vertex rings it (rig validation refuses such rigs first)."""
    ring = joint_ring(t, weight, t_joint, t_prev, t_next)
    if not np.any(ring):
        raise RigError(f"no vertex is bound near {joint} (hand:binding:t, "
                       "primvars:hand:sweepWeights): the rig has no skin there")
    return float(np.median(np.linalg.norm(rest[ring] - center, axis=1)))


class FoldJoints:
    """The fold joints of a rig, and their posed frames per batch."""

    def __init__(self, rig) -> None:
        self.rig = rig
        self.joints: list[FoldJoint] = []
        picked, first = [], 0  # (sweep, key) and the sweep's first key in all sweeps' keys
        for s, keys in enumerate(rig.sweeps):
            # the vertices bound mostly to this sweep (the only ones joint_radius counts)
            strong = np.nonzero(rig.weights[:, s] >= 0.5)[0]
            rest, t, w = rig.rest_points[strong], rig.bind_t[strong, s], rig.weights[strong, s]
            for level, k, tp, tj, tn in fold_joint_keys(keys):
                center = keys.positions[k]
                radius = joint_radius(rest, t, w, tj, tp, tn, center,
                                      fold_joint_name(keys.name, level))
                self.joints.append(FoldJoint(s, tj, tp, tn, center, keys.frames[k][:, 2],
                                             radius, level))
                picked.append(first + k)
            first += len(keys.params)
        self.key_index = np.array(picked, dtype=np.int64)
        """Each joint's key among all sweeps' keys, concatenated (:func:`posed_sweep_keys`)."""

    def __len__(self) -> int:
        return len(self.joints)

    def posed(self, batch: FrameBatch) -> tuple[np.ndarray, np.ndarray]:
        """Origins (J, 3, F) and frames (J, 3, 3, F) of the joints in the batch (computed once
        per batch for the stages that share them)."""
        def compute() -> tuple[np.ndarray, np.ndarray]:
            pos, frames = posed_sweep_keys(self.rig.sweeps, self.rig.parents, batch.rotations,
                                           batch.translations, batch)
            idx = self.key_index
            return pos[:, idx].transpose(1, 2, 0), frames[:, idx].transpose(1, 2, 3, 0)

        return batch.once(("fold joints", id(self.rig)), compute)
