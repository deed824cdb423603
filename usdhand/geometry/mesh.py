"""Mesh utilities shared by importers, the rig and the baker (numpy/scipy only)."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from usdhand.geometry.kernels import vertex_normals as normals_kernel


def triangulate(face_counts: np.ndarray, face_indices: np.ndarray) -> np.ndarray:
    """Fan-triangulate USD-style polygons into a (T, 3) int array."""
    counts = np.asarray(face_counts, dtype=np.int64)
    idx = np.asarray(face_indices, dtype=np.int64)
    if counts.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if np.all(counts == 3):
        return idx.reshape(-1, 3)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    ntri = np.maximum(counts - 2, 0)
    face = np.repeat(np.arange(counts.size), ntri)
    k = np.arange(ntri.sum()) - np.repeat(np.cumsum(ntri) - ntri, ntri)
    s = starts[face]
    return np.stack([idx[s], idx[s + k + 1], idx[s + k + 2]], axis=1)


def weld(points: np.ndarray, tol: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Merge coincident vertices (UV-seam duplicates).

    Returns ``(unique_index, representative)``: ``unique_index[i]`` is the welded id of vertex i,
    ``representative[k]`` one original vertex of welded id k. ``tol`` > 0 merges within a distance.
    """
    p = np.asarray(points, dtype=np.float64)
    if tol > 0:
        from scipy.spatial import cKDTree  # lazy: start-up time

        pairs = cKDTree(p).query_pairs(tol, output_type="ndarray")
        n = len(p)
        graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        _, labels = sp.csgraph.connected_components(graph, directed=False)
        _, rep, inverse = np.unique(labels, return_index=True, return_inverse=True)
        return inverse, rep
    _, rep, inverse = np.unique(p, axis=0, return_index=True, return_inverse=True)
    return inverse.reshape(-1), rep


def vertex_face_matrix(triangles: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Sparse (N, T) incidence matrix: sums per-face quantities onto their vertices."""
    t = np.asarray(triangles, dtype=np.int64)
    rows = t.reshape(-1)
    cols = np.repeat(np.arange(len(t)), 3)
    return sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n_vertices, len(t)))


def neighbour_average(triangles: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) the mean over each vertex and its one-ring neighbours (a smoothing step)."""
    t = np.asarray(triangles, dtype=np.int64)
    rows = np.concatenate([np.arange(n), t.ravel(), np.roll(t, 1, 1).ravel()])
    cols = np.concatenate([np.arange(n), np.roll(t, 1, 1).ravel(), t.ravel()])
    adj = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    adj.data[:] = 1.0
    return sp.csr_matrix(sp.diags(1.0 / np.asarray(adj.sum(axis=1)).ravel()) @ adj)


def face_normals(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted face normals (length = 2 x area), batched over leading axes of points."""
    a = points[..., triangles[:, 0], :]
    b = points[..., triangles[:, 1], :]
    c = points[..., triangles[:, 2], :]
    return np.cross(b - a, c - a)


class VertexNormals:
    """Unit area-weighted vertex normals of one mesh, precomputed for many frames.

    Face normals are cross products of edge vectors; one sparse (N, T) matrix sums them onto
    the vertices, with ``seam`` duplicates (the ``unique_index`` of :func:`weld`) already
    merged into it so that they share one normal. Works on the frames-innermost layout
    (N, 3, F), where every operation runs over whole rows of frames. The sums are
    :mod:`usdhand.geometry.kernels.vertex_normals` (with numba, opt-in, one compiled loop).
    """

    def __init__(self, triangles: np.ndarray, n_vertices: int,
                 seam: np.ndarray | None = None, dtype=np.float64) -> None:
        triangles = np.asarray(triangles, dtype=np.int64)
        # faces in vertex order: neighbouring faces then touch neighbouring memory
        triangles = triangles[np.argsort(triangles.min(axis=1), kind="stable")]
        self.triangles = np.ascontiguousarray(triangles.T)
        self.tri_rows = np.ascontiguousarray(triangles)
        self.n_vertices = n_vertices
        self.group = np.arange(n_vertices) if seam is None else np.asarray(seam, np.int64)
        self.faces = normals_kernel.Faces(self.tri_rows, self.group,
                                          int(self.group.max()) + 1 if self.group.size else 0)
        self.dtype = dtype
        self._incidence: sp.csr_matrix | None = None
        self._edges: sp.csr_matrix | None = None

    @property
    def incidence(self) -> sp.csr_matrix:
        """(N, T) sums of face values onto vertices, seam duplicates merged (built on use)."""
        if self._incidence is None:
            inc = vertex_face_matrix(self.tri_rows, self.n_vertices)
            groups = int(self.group.max()) + 1
            merge = sp.csr_matrix((np.ones(self.n_vertices), (self.group,
                                                              np.arange(self.n_vertices))),
                                  shape=(groups, self.n_vertices))
            self._incidence = sp.csr_matrix(merge.T @ (merge @ inc), dtype=self.dtype)
        return self._incidence

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Normals (F, N, 3), C-contiguous (one frame per row, as USD stores them), of
        points (N, 3, F)."""
        return normals_kernel.unit_normals(points, self.faces, self.sums)

    def sums(self) -> normals_kernel.Sums:
        """The sparse operators of the numpy sums (built on first use)."""
        return normals_kernel.Sums(self.edges, self.incidence)

    def prepared(self) -> VertexNormals:
        """Build the sparse matrices now rather than on first use (unless the compiled loop,
        which needs none, runs); returns self."""
        normals_kernel.prepare(self.sums)
        return self

    @property
    def edges(self) -> sp.csr_matrix:
        """(2T, N) edge vectors of every face from its corners: rows [b - a; c - a] (built on
        use). A sparse product gathers and subtracts in one pass over whole rows of frames."""
        if self._edges is None:
            a, b, c = self.triangles
            t = len(a)
            rows = np.concatenate([np.arange(2 * t), np.arange(2 * t)])
            cols = np.concatenate([b, c, a, a])
            vals = np.concatenate([np.ones(2 * t), -np.ones(2 * t)])
            self._edges = sp.csr_matrix((vals.astype(self.dtype), (rows, cols)),
                                        shape=(2 * t, self.n_vertices))
        return self._edges


def vertex_normals(points: np.ndarray, triangles: np.ndarray,
                   incidence: sp.csr_matrix | None = None,
                   seam: np.ndarray | None = None) -> np.ndarray:
    """Unit area-weighted vertex normals for points shaped (N, 3) or (F, N, 3).

    ``seam`` (the ``unique_index`` of :func:`weld`) makes seam duplicates share one normal.
    ``incidence`` is accepted for compatibility and ignored (:class:`VertexNormals` builds
    its own); keep a :class:`VertexNormals` to normalise many batches of one mesh.
    """
    p = np.asarray(points, dtype=np.float64)
    frames = np.moveaxis(p.reshape((-1,) + p.shape[-2:]), 0, -1)  # (N, 3, F)
    vn = VertexNormals(triangles, p.shape[-2], seam)(np.ascontiguousarray(frames))
    return vn.reshape(p.shape)


def edges(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (E, 2) and how many triangles use each."""
    t = np.asarray(triangles, dtype=np.int64)
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    n = int(t.max()) + 1 if len(t) else 1
    keys, counts = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)  # one int per edge
    return np.stack([keys // n, keys % n], axis=1), counts


def is_closed_manifold(triangles: np.ndarray) -> bool:
    """True when every edge is shared by exactly two triangles with opposite orientation."""
    t = np.asarray(triangles, dtype=np.int64)
    directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    _, counts = edges(t)
    if not np.all(counts == 2):
        return False
    uniq_dir = np.unique(directed, axis=0)
    return len(uniq_dir) == len(directed)


def signed_volume(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Enclosed volume of a closed triangle mesh (divergence theorem), batched over frames."""
    a = points[..., triangles[:, 0], :]
    b = points[..., triangles[:, 1], :]
    c = points[..., triangles[:, 2], :]
    return np.einsum("...ij,...ij->...", a, np.cross(b, c)) / 6.0


def extent(points: np.ndarray) -> np.ndarray:
    """Axis-aligned bounds [[min], [max]] over the vertex axis, batched over frames."""
    return np.stack([points.min(axis=-2), points.max(axis=-2)], axis=-2)
