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



class PartVolumes:
    """Volume of each labelled part of a closed triangle mesh, every part closed by caps.

    A part (the triangles with one label: a bone's skin) is an open surface. Each loop of its
    border with one other part (edges whose other triangle has that label) is closed by a fan
    of triangles to the loop's centroid, and the part's volume is the enclosed volume of part
    plus caps (divergence theorem). So it needs no reference point inside the part, a rigid motion
    keeps it, and as two neighbouring parts close a shared border with the same cap in
    opposite orientations, the parts' volumes add up to the mesh's volume. The caps follow
    the posed border, so the figure measures what a deformation does to the part's tissue
    (a border loop in a bent joint is, of course, not flat).
    """

    def __init__(self, triangles: np.ndarray, labels: np.ndarray, n_labels: int) -> None:
        import scipy.sparse as sp  # lazy: start-up time
        from scipy.sparse.csgraph import connected_components  # lazy: start-up time

        t = np.asarray(triangles, dtype=np.int64)
        labels = np.asarray(labels, dtype=np.int64)
        n = int(t.max()) + 1 if len(t) else 0
        self.triangles, self.labels, self.n_labels = t, labels, n_labels
        # directed edges (a, b) of each part without their reverse (b, a) in the same part
        a = t.reshape(-1)
        b = t[:, [1, 2, 0]].reshape(-1)
        lab = np.repeat(labels, 3)
        key = a * n + b
        order = np.argsort(key)
        at = np.minimum(np.searchsorted(key[order], b * n + a), len(key) - 1)
        found = key[order][at] == b * n + a
        other = np.where(found, lab[order][at], n_labels)  # the label across the edge
        border = other != lab
        a, b, lab, other = a[border], b[border], lab[border], other[border]
        # loops: connected border edges between one part and one neighbour, so that the two
        # parts of a border close it with the same cap
        group = (lab * (n_labels + 1) + other) * n
        va, vb = group + a, group + b
        # the graph over the border's vertices only (numbered in the same order)
        members, node = np.unique(np.concatenate([va, vb]), return_inverse=True)
        k = len(va)
        graph = sp.coo_matrix((np.ones(k), (node[:k], node[k:])), shape=(len(members),) * 2)
        _, comp = connected_components(graph, directed=False)
        loops, loop_of_edge = np.unique(comp[node[:k]], return_inverse=True)
        # centroid of each loop: mean of its distinct vertices
        rows = np.searchsorted(loops, comp)
        avg = sp.csr_matrix((np.ones(len(members)), (rows, members % n)),
                            shape=(len(loops), n))
        counts = np.asarray(avg.sum(axis=1)).ravel()
        self.centroids = sp.csr_matrix(sp.diags(1.0 / counts) @ avg)
        self.cap_edges = np.stack([b, a], axis=1)  # reversed: the cap closes the part
        self.cap_loop = loop_of_edge.reshape(-1)
        self.cap_labels = lab

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Volumes (..., L) of every part for points (..., N, 3)."""
        p = np.asarray(points, dtype=np.float64)
        lead = p.shape[:-2]
        flat = p.reshape((-1,) + p.shape[-2:])
        out = np.zeros((len(flat), self.n_labels))
        for f, q in enumerate(flat):
            q = q - q.mean(axis=0)  # the sum does not depend on the origin: keep it near
            c = self.centroids @ q
            one = np.einsum("ij,ij->i", q[self.triangles[:, 0]],
                            np.cross(q[self.triangles[:, 1]], q[self.triangles[:, 2]]))
            cap = np.einsum("ij,ij->i", q[self.cap_edges[:, 0]],
                            np.cross(q[self.cap_edges[:, 1]], c[self.cap_loop]))
            out[f] = (np.bincount(self.labels, one, self.n_labels)
                      + np.bincount(self.cap_labels, cap, self.n_labels)) / 6.0
        return out.reshape(lead + (self.n_labels,))
