"""The ``palm`` stage: eq. (3) on the re-interpolated palm surface (paper 3.3, section 5).

Per batch of frames: the interpolation points follow the previous stage's points
(barycentric on their rest triangles), and the changeable ones move, in addition, along their
bulge paths in their finger's metacarpal frame; the surface through them is evaluated at
every bound (u, v) by one precomputed operator (S, S_u and S_v of a palm vertex are fixed
linear functions of the grid points, the paper's stored basis values), and each palm vertex
is rebuilt as V = S(u, v) + F(u, v) offset (eq. 3, offset = (tangential residual, d)), then
blended into the previous result by the palm blend. Arrays are frames-last (N, 3, F), the
sweep stage's layout, so a batch is a few contiguous gathers and one small matrix product.
"""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import JOINT_NAMES
from usdhand.errors import UsdhandError
from usdhand.geometry.bspline import interpolating_spline
from usdhand.geometry.surface import offset_from_surface
from usdhand.stages.base import Deformer, FrameBatch, frames_last

TANGENTIAL_TOL = 1e-6
"""Tangential residuals (palm widths) below this are left out of eq. (3)."""


class PosedPalmGrid:
    """The palm grid of a posed frame batch, shared by the palm and crease stages (and the
    palm guides)."""

    def __init__(self, rig) -> None:
        palm = rig.palm
        if palm is None:
            raise UsdhandError("this rig has no palm surface (re-run `usdhand rig`)")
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
        self.bary = palm.host_barycentric[:, :, None, None]

    def __call__(self, batch: FrameBatch, points: np.ndarray) -> np.ndarray:
        """Grid points (P, 3, F) over frames-last ``points`` (N, 3, F) of the batch."""
        return self.from_corners(points[self.palm.host_triangles], batch.angles,
                                 batch.rotations)

    def from_corners(self, corners: np.ndarray, angles: np.ndarray,
                     rotations: np.ndarray) -> np.ndarray:
        """Grid points (P, 3, F) from the posed corners (P, 3, 3, F) of the host triangles:
        barycentric, plus each changeable point's bulge at its MP's flex."""
        grid = (corners * self.bary.astype(corners.dtype)).sum(axis=1)
        s = np.clip(angles[:, self.dofs] / np.where(self.upper > 0, self.upper, 1.0), 0.0, 1.0)
        m = np.arange(len(self.dofs))
        bulge = self.path(s)[:, m, m]  # each point's own path at its own s -> (F, m, 3)
        moved = np.einsum("fmij,fmj->mif", rotations[:, self.ride], bulge)
        grid[self.palm.changeable] += moved.astype(grid.dtype)
        return grid


def surface_rows(ops: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Stacked surface operators (K, P) applied to a grid (P, 3, F): (3, K, F), components
    first (each component a contiguous (K, F) plane)."""
    return np.matmul(ops, np.ascontiguousarray(grid.transpose(1, 0, 2)))


class PalmDeformer(Deformer):
    """Palm bulge by the NURBS palm surface (paper section 3)."""

    name = "palm"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        self.grid = PosedPalmGrid(rig)
        palm = rig.palm
        u, v = palm.uv[:, 0], palm.uv[:, 1]
        self.ops = np.concatenate([palm.surface.operator(u, v, du, dv) for du, dv in
                                   ((0, 0), (1, 0), (0, 1))]).astype(np.float32)
        self.vertices = palm.vertices
        self.offsets = palm.offsets
        # foot points that did not converge keep a tangential residual; the rest have none
        # (below 1e-6 palm widths: dropping it moves the rest pose by less than that)
        self.tangential = np.nonzero(np.abs(palm.offsets[:, :2]).max(axis=1)
                                     > TANGENTIAL_TOL * rig.frame.palm_width)[0]
        self.blend = palm.blend[:, None, None].astype(np.float32)

    def deform(self, batch: FrameBatch) -> np.ndarray:
        out = frames_last(batch.points, reuse=True)
        n = len(self.vertices)
        rows = surface_rows(self.ops, self.grid(batch, out))  # (3, 3 n, F): S, S_u, S_v rows
        s, su, sv = rows[:, :n], rows[:, n:2 * n], rows[:, 2 * n:]
        rebuilt = offset_from_surface(s, su, sv, self.offsets, self.grid.sign, self.tangential)
        before = out[self.vertices]
        out[self.vertices] = before + self.blend * (rebuilt.transpose(1, 0, 2) - before)
        return out.transpose(2, 0, 1)
