"""Binding the mesh to the sweeps (paper section 2.3), with a continuous parameter field.

The closest point on a curve jumps where a vertex is equally close to two parts of it (the
curve's medial axis: palm vertices far from a bent sweep). Two neighbouring vertices bound at
very different t tear apart as soon as the sweep moves. So after projecting, every vertex
whose t jumps against a neighbour (faster than ``JUMP`` times the rate the surface itself
moves along the curve) is re-parameterised by harmonic interpolation of t from the
well-bound vertices around it (a sparse Laplace solve on the mesh graph). Offsets are then
taken at the final t, so the rest pose stays exact whatever t is.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from usdhand.geometry.bspline import interpolating_spline, project_to_curve
from usdhand.geometry.mesh import edges as mesh_edges
from usdhand.geometry.mesh import weld
from usdhand.geometry.sweep import orientation_at
from usdhand.rig.keys import SweepKeys

JUMP = 4.0
"""An edge whose t changes this many times faster than its length along the curve is a jump."""
DILATE = 2
"""Rings of neighbours around a jump that are re-parameterised too."""


def _adjacency(edges: np.ndarray, n: int) -> sp.csr_matrix:
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    return sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))


def continuous_parameters(t: np.ndarray, points: np.ndarray, edges: np.ndarray,
                          curve_length: float) -> np.ndarray:
    """Repair the jumps of a closest-point parameter field t over the mesh graph."""
    n = len(t)
    length = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    rate = np.abs(t[edges[:, 0]] - t[edges[:, 1]]) * curve_length / np.maximum(length, 1e-12)
    bad = np.zeros(n, dtype=bool)
    bad[edges[rate > JUMP].reshape(-1)] = True
    if not bad.any():
        return t
    adj = _adjacency(edges, n)
    for _ in range(DILATE):
        bad |= (adj @ bad.astype(float)) > 0
    free = np.nonzero(bad)[0]
    fixed = ~bad
    # graph Laplacian restricted to the free vertices, reliable neighbours as boundary values
    deg = np.asarray(adj.sum(axis=1)).ravel()
    lap = sp.diags(deg[free]) - adj[free][:, free]
    rhs = adj[free][:, np.nonzero(fixed)[0]] @ t[fixed]
    out = t.copy()
    solvable = np.asarray(adj[free][:, np.nonzero(fixed)[0]].sum(axis=1)).ravel() > 0
    if not solvable.any():
        return t
    # components without any reliable neighbour keep their projection (tiny regularization)
    lap = lap + sp.diags(np.where(solvable, 0.0, 1.0))
    rhs = rhs + np.where(solvable, 0.0, t[free])
    out[free] = np.clip(spsolve(lap.tocsc(), rhs), 0.0, 1.0)
    return out


def bind_sweep(points: np.ndarray, triangles: np.ndarray | None,
               keys: SweepKeys) -> tuple[np.ndarray, np.ndarray]:
    """Bind every point to one sweep: t (n,) and (theta, d, h) (n, 3) (section 2.3, eq. 1)."""
    spline = interpolating_spline(keys.params, keys.positions)
    t, _ = project_to_curve(points, spline)
    if triangles is not None and len(triangles):
        seam, rep = weld(points)  # UV-seam duplicates are one vertex of the surface
        e, _ = mesh_edges(seam[triangles])
        e = e[e[:, 0] != e[:, 1]]
        length = float(np.sum(np.linalg.norm(np.diff(keys.positions, axis=0), axis=1)))
        t = continuous_parameters(t[rep], points[rep], e, length)[seam]
    local = np.einsum("nji,nj->ni", orientation_at(keys.frames, keys.params, t),
                      points - spline(t))
    theta = np.arctan2(local[:, 1], local[:, 0])
    d = np.hypot(local[:, 0], local[:, 1])
    return t, np.stack([theta, d, local[:, 2]], axis=1)
