"""The ``sweep`` stage: eq. (1) on every bound sweep, blended by the sweep weights (2.4).

V' = sum_k w_k S'_k(t_k, theta_k, d_k). Each sweep evaluates only the points with a
non-zero weight on it; the position curve is a precomputed operator on the keys.
"""
from __future__ import annotations

import numpy as np

from usdhand.deformers.base import Deformer, FrameBatch
from usdhand.geometry.sweep import BoundSweep
from usdhand.rig.pose import pose_keys


class SweepBlend:
    """Weighted sweep reconstruction of any set of bound points (mesh vertices, or the palm's
    fixed interpolation points): built once from bindings, then evaluated per batch of poses.

    ``bind_t`` (M, S), ``bind_tdh`` (M, S, 3) and ``weights`` (M, S) over the S sweeps.
    """

    def __init__(self, sweeps, parents: np.ndarray, bind_t: np.ndarray, bind_tdh: np.ndarray,
                 weights: np.ndarray) -> None:
        self.parents = parents
        self.n_points = len(bind_t)
        self.parts = []
        for k, keys in enumerate(sweeps):
            idx = np.nonzero(weights[:, k] > 0)[0]
            bound = BoundSweep.build(keys.params, bind_t[idx, k], bind_tdh[idx, k])
            self.parts.append((keys, idx, weights[idx, k][None, :, None], bound))

    def __call__(self, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
        """Posed points (F, M, 3) for joint rotations (F, J, 3, 3) and translations (F, J, 3)."""
        out = np.zeros((len(rotations), self.n_points, 3))
        for keys, idx, w, bound in self.parts:
            pos, frames = pose_keys(keys, self.parents, rotations, translations)
            out[:, idx] += w * bound.reconstruct(pos, frames)
        return out


class SweepDeformer(Deformer):
    """Sweep-based skin deformation (paper section 2)."""

    name = "sweep"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        self.blend = SweepBlend(rig.sweeps, rig.parents, rig.bind_t, rig.bind_tdh, rig.weights)

    def deform(self, batch: FrameBatch) -> np.ndarray:
        return self.blend(batch.rotations, batch.translations)
