"""Measures of a deformed surface for the quality report: a welded closed mesh, its volume
change, edge stretch (numpy/scipy only; the intersections are in :mod:`intersect`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdhand.geometry.mesh import edges, signed_volume, weld

WELD_TOL = 1e-6
"""Seam duplicates closer than this fraction of the bounding-box diagonal are one vertex."""


@dataclass
class WeldedMesh:
    """A triangle mesh with its seam duplicates merged.

    ``index[i]`` is the welded id of input vertex i, ``representative[k]`` one input vertex of
    welded id k, ``triangles`` (T, 3) the input's triangles over welded ids (those that
    collapsed to an edge or a point dropped), ``closed`` whether every edge is shared by
    exactly two triangles (the volume is then the enclosed volume).
    """

    index: np.ndarray
    representative: np.ndarray
    triangles: np.ndarray
    closed: bool

    @property
    def n_points(self) -> int:
        return len(self.representative)

    def points(self, points: np.ndarray) -> np.ndarray:
        """Welded points of input points (..., N, 3): one representative per welded id."""
        return np.asarray(points)[..., self.representative, :]

    def volume(self, points: np.ndarray) -> np.ndarray:
        """Signed enclosed volume of input points (..., N, 3) (divergence theorem)."""
        return signed_volume(self.points(points), self.triangles)


def welded_mesh(points: np.ndarray, triangles: np.ndarray, tol: float = WELD_TOL) -> WeldedMesh:
    """Weld the vertices of ``points`` (N, 3) within ``tol`` x the bounding-box diagonal."""
    p = np.asarray(points, dtype=np.float64)
    diag = float(np.linalg.norm(np.ptp(p, axis=0))) if len(p) else 0.0
    index, rep = weld(p, tol * diag) if diag > 0 else weld(p)
    tris = index[np.asarray(triangles, dtype=np.int64)]
    ok = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 2] != tris[:, 0])
    tris = tris[ok]
    _, counts = edges(tris)
    closed = bool(len(tris)) and bool(np.all(counts == 2))
    return WeldedMesh(index, rep, tris, closed)


def edge_ratios(rest: np.ndarray, posed: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Posed / rest length of every edge of ``triangles`` (edges of zero rest length left out)."""
    e, _ = edges(triangles)
    r = np.linalg.norm(rest[e[:, 0]] - rest[e[:, 1]], axis=1)
    p = np.linalg.norm(posed[e[:, 0]] - posed[e[:, 1]], axis=1)
    ok = r > 0
    return p[ok] / r[ok]
