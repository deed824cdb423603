"""The ``palm`` stage: eq. (3) on the re-interpolated palm surface (paper 3.3, section 5).

Per batch of frames: the interpolation points follow the previous stage's points
(barycentric on their rest triangles), and the changeable ones move, in addition, along their
bulge paths in their finger's metacarpal frame; the surface through them is evaluated at
every bound (u, v) by precomputed operators (a palm vertex is a fixed linear function of the grid points), and
each palm vertex is rebuilt as V = S(u, v) + F(u, v) offset (eq. 3, offset = (tangential
residual, d)), then blended into the previous result by the palm blend.
"""
from __future__ import annotations

import numpy as np

from usdhand.deformers.base import Deformer, FrameBatch
from usdhand.geometry.bspline import interpolating_spline
from usdhand.geometry.surface import surface_frames
from usdhand.io.asset import JOINT_NAMES


class PosedPalmGrid:
    """The palm grid of a posed frame batch, shared by the palm and crease stages."""

    def __init__(self, rig) -> None:
        palm = rig.palm
        if palm is None:
            raise ValueError("this rig has no palm surface (re-run `usdhand rig`)")
        self.palm = palm
        rest_grid = palm.grid_on(rig.rest_points)
        self.sign = palm.normal_sign(rest_grid, rig.frame.palm_normal)
        self.ride = rig.parents[palm.changeable_joints]
        self.dofs = np.array([rig.dofs.index(f"{JOINT_NAMES[j]}_flex")
                              for j in palm.changeable_joints])
        self.upper = rig.dofs.upper[self.dofs]
        world = palm.bulge_paths @ rig.frame.matrix.T  # (m, S, 3) in the rest mesh's space
        k = min(3, len(palm.bulge_samples) - 1)
        self.path = interpolating_spline(palm.bulge_samples, np.swapaxes(world, 0, 1), k=k)

    def __call__(self, batch: FrameBatch) -> np.ndarray:
        """Grid points (F, R*C, 3) for the batch."""
        return self.from_corners(batch.points[:, self.palm.host_triangles], batch.angles,
                                 batch.rotations)

    def from_corners(self, corners: np.ndarray, angles: np.ndarray,
                     rotations: np.ndarray) -> np.ndarray:
        """Grid points (F, R*C, 3) from the posed corners (F, R*C, 3, 3) of the host triangles:
        barycentric, plus each changeable point's bulge at its MP's flex."""
        grid = self.palm.grid_from_corners(corners)
        s = np.clip(angles[:, self.dofs] / np.where(self.upper > 0, self.upper, 1.0), 0.0, 1.0)
        m = np.arange(len(self.dofs))
        bulge = self.path(s)[:, m, m]  # each point's own path at its own s -> (F, m, 3)
        grid[:, self.palm.changeable] += np.einsum("fmij,fmj->fmi", rotations[:, self.ride],
                                                   bulge)
        return grid


class PalmDeformer(Deformer):
    """Palm bulge by the NURBS palm surface (paper section 3)."""

    name = "palm"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        self.grid = PosedPalmGrid(rig)
        palm = rig.palm
        u, v = palm.uv[:, 0], palm.uv[:, 1]
        self.ops = [palm.surface.operator(u, v, du, dv) for du, dv in ((0, 0), (1, 0), (0, 1))]
        self.vertices = palm.vertices
        self.offsets = palm.offsets
        self.blend = palm.blend[None, :, None]

    def deform(self, batch: FrameBatch) -> np.ndarray:
        grid = self.grid(batch)
        s, su, sv = (op @ grid for op in self.ops)
        rebuilt = s + np.einsum("fnij,nj->fni", surface_frames(su, sv, self.grid.sign),
                                self.offsets)
        out = np.array(batch.points)
        before = out[:, self.vertices]
        out[:, self.vertices] = before + self.blend * (rebuilt - before)
        return out
