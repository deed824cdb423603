"""The ``sweep`` stage: eq. (1) on every bound sweep, blended by the sweep weights (2.4).

V' = sum_k w_k S'_k(t_k, theta_k, d_k). Each sweep evaluates only the vertices with a
non-zero weight on it; the position curve is a precomputed operator on the keys.
"""
from __future__ import annotations

import numpy as np

from usdhand.deformers.base import Deformer, FrameBatch
from usdhand.geometry.sweep import BoundSweep
from usdhand.rig.pose import pose_keys


class SweepDeformer(Deformer):
    """Sweep-based skin deformation (paper section 2)."""

    name = "sweep"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        self.parts = []
        for k, keys in enumerate(rig.sweeps):
            idx = np.nonzero(rig.weights[:, k] > 0)[0]
            bound = BoundSweep.build(keys.params, rig.bind_t[idx, k], rig.bind_tdh[idx, k])
            self.parts.append((keys, idx, rig.weights[idx, k][None, :, None], bound))

    def deform(self, batch: FrameBatch) -> np.ndarray:
        out = np.zeros((len(batch.angles), self.rig.n_points, 3))
        for keys, idx, w, bound in self.parts:
            pos, frames = pose_keys(keys, self.rig.parents, batch.rotations, batch.translations)
            out[:, idx] += w * bound.reconstruct(pos, frames)
        return out
