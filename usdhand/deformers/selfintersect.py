"""The ``selfIntersection`` stage: skin folded through a bent joint goes back onto the joint's
plane (paper section 2.5; the rule and its limits are in :mod:`usdhand.geometry.joint_planes`).

Each plane is the posed sweep's cross-section at the joint's t_j, through the joint key and
normal to its frame's z axis: the joint's bisector plane (:mod:`usdhand.deformers.joints`).
The (vertex, plane) pairs and their gates are fixed at load; a batch of frames poses 14 keys
and applies one vectorized rule.
"""
from __future__ import annotations

import numpy as np

from usdhand.deformers.joints import FoldJoints
from usdhand.geometry.joint_planes import JointPlanes, joint_pairs
from usdhand.stages.base import Deformer, FrameBatch, frames_last


class SelfIntersectionDeformer(Deformer):
    """Finger-joint self-intersection handling (paper section 2.5)."""

    name = "selfIntersection"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        self.joints = FoldJoints(rig)
        # sqrt: a vertex shared by two sweeps (the webs, the palm under the MPs) obeys each
        # of their planes more than its weight says (measured on the glTF fist: fold 12.9 mm
        # with the weights, 1.5 mm with their square roots)
        self.planes = JointPlanes.concatenate([
            joint_pairs(rig.rest_points, rig.bind_t[:, j.sweep],
                        np.sqrt(rig.weights[:, j.sweep]), j.t_joint, j.t_prev, j.t_next,
                        j.center, j.normal, j.radius)
            for j in self.joints.joints])

    def posed_planes(self, batch: FrameBatch) -> tuple[np.ndarray, np.ndarray]:
        """Origins and unit distal normals (J, 3, F) of the joint planes in the batch."""
        origins, frames = self.joints.posed(batch)
        return origins, frames[:, :, 2]

    def deform(self, batch: FrameBatch) -> np.ndarray:
        out = frames_last(batch.points, reuse=True)
        origins, normals = self.posed_planes(batch)
        self.planes.apply(out, origins.astype(out.dtype), normals.astype(out.dtype))
        return out.transpose(2, 0, 1)
