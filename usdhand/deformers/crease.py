"""The ``crease`` stage: palm lines deepening with the MP joints, eq. (4) (paper section 4).

Each crease vertex moves WrkDepth(V_i) into the palm along the posed palm surface's normal
N(u, v) at its bound (u, v). Frames-last arrays, like the palm stage.
"""
from __future__ import annotations

import numpy as np

from usdhand.deformers.palm_stage import PosedPalmGrid, surface_rows
from usdhand.errors import UsdhandError
from usdhand.geometry.surface import cross_components, unit_components
from usdhand.rig.creases import MP_DOFS, working_depth
from usdhand.stages.base import Deformer, FrameBatch, frames_last


class CreaseDeformer(Deformer):
    """Palm creases (paper section 4)."""

    name = "crease"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        if rig.creases is None:
            raise UsdhandError("this rig has no creases (re-run `usdhand rig`)")
        self.grid = PosedPalmGrid(rig)
        active = np.nonzero(rig.creases.vertex_depth > 0)[0]
        palm = rig.palm
        u, v = palm.uv[active, 0], palm.uv[active, 1]
        self.ops = np.concatenate([palm.surface.operator(u, v, 1, 0),
                                   palm.surface.operator(u, v, 0, 1)]).astype(np.float32)
        self.vertices = palm.vertices[active]
        self.max_depth = rig.creases.vertex_depth[active]
        self.weights = rig.weights[self.vertices]
        self.dofs = np.array([rig.dofs.index(d) for d in MP_DOFS])
        self.mp_max = rig.creases.mp_max

    def depths(self, angles: np.ndarray) -> np.ndarray:
        """WrkDepth (F, n) of the crease vertices for clamped angles (F, 25), eq. (4)."""
        return working_depth(self.max_depth, self.weights, angles[:, self.dofs], self.mp_max)

    def deform(self, batch: FrameBatch) -> np.ndarray:
        out = frames_last(batch.points, reuse=True)
        if len(self.vertices) == 0:
            return out.transpose(2, 0, 1)
        n = len(self.vertices)
        rows = surface_rows(self.ops, self.grid(batch, out))  # (3, 2 n, F)
        normals = unit_components(cross_components(rows[:, :n], rows[:, n:]), self.grid.sign)
        push = self.depths(batch.angles).T.astype(out.dtype) * normals  # (3, n, F)
        out[self.vertices] -= push.transpose(1, 0, 2)
        return out.transpose(2, 0, 1)
