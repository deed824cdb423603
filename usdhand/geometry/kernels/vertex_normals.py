"""Unit area-weighted vertex normals of a batch of frames: the numpy and numba bodies behind
:func:`unit_normals` (the mesh's operators are built by
:class:`usdhand.geometry.mesh.VertexNormals`).

A face's normal is the cross product of two of its edges, (b - a) x (c - a) (twice its area,
so summing them weights by area); a vertex's normal is the normalised sum over the faces
around it and around its seam duplicates, which share one normal. Both bodies work on the
frames-innermost layout (N, 3, F), where every operation runs over whole rows of frames.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from usdhand.geometry.kernels.backend import available, jit


class Faces(NamedTuple):
    """The mesh as the compiled body reads it: ``rows`` (T, 3) the triangles' corners (faces
    in vertex order), ``group`` (N,) each vertex's welded id, ``groups`` how many there are."""

    rows: np.ndarray
    group: np.ndarray
    groups: int


class Sums(NamedTuple):
    """The numpy body's sparse operators, in the batch's dtype: ``edges`` (2T, N) the face
    edges from the corners (rows [b - a; c - a]) and ``incidence`` (N, T) the sums of face
    values onto vertices, seam duplicates merged."""

    edges: sp.csr_matrix
    incidence: sp.csr_matrix


def unit_normals(points: np.ndarray, faces: Faces, sums: Callable[[], Sums]) -> np.ndarray:
    """Normals (F, N, 3), C-contiguous (one frame per row, as USD stores them), of points
    (N, 3, F): the compiled body when the kernels run (:mod:`.backend`), else
    the numpy one on ``sums()`` (built by the caller on first use: the compiled body needs
    none)."""
    if available():
        return numba_body(np.ascontiguousarray(points), *faces)
    return numpy_body(points, sums())


def prepare(sums: Callable[[], Sums]) -> None:
    """Build the numpy body's operators now (``sums()``) if that is the body that runs."""
    if not available():
        sums()


def numpy_body(points: np.ndarray, sums: Sums) -> np.ndarray:
    """:func:`unit_normals` in numpy: a sparse product gathers each face's edges over whole
    rows of frames, one axis of the cross products at a time, a sparse sum takes them to the
    vertices. In the operators' dtype."""
    coords = np.ascontiguousarray(points.transpose(1, 0, 2), dtype=sums.edges.dtype)  # (3, N, F)
    t = sums.incidence.shape[1]
    e = [sums.edges @ coords[k] for k in range(3)]  # (2T, F): b - a over c - a
    b, c = [x[:t] for x in e], [x[t:] for x in e]
    vn = np.empty_like(coords)
    fn = np.empty_like(b[0])
    tmp = np.empty_like(fn)
    for k, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):  # face normals, one axis each
        np.multiply(b[i], c[j], out=fn)
        np.multiply(b[j], c[i], out=tmp)
        fn -= tmp
        vn[k] = sums.incidence @ fn
    norm = np.sqrt(np.einsum("knf,knf->nf", vn, vn))
    norm[norm == 0] = 1.0
    vn /= norm
    out = np.empty(vn.shape[::-1], dtype=vn.dtype)  # (F, N, 3)
    for k in range(3):  # one component at a time: a (N, F) plane into a strided column
        out[:, :, k] = vn[k].T
    return out


@jit(cache=True, nogil=True, fastmath=True)
def numba_body(points, triangles, group, n_groups):  # pragma: no cover - compiled
    """Unit normals (F, N, 3) of points (N, 3, F): face cross products summed per ``group``
    (welded vertex), normalised per vertex; the same sums as :func:`numpy_body`, run over
    whole rows of frames."""
    n, _, frames = points.shape
    acc = np.zeros((n_groups, 3, frames), dtype=points.dtype)
    face = np.empty((3, frames), dtype=points.dtype)  # one face, then added to 3 rows
    for t in range(triangles.shape[0]):
        a, b, c = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        pa, pb, pc = points[a], points[b], points[c]
        for f in range(frames):
            e1x = pb[0, f] - pa[0, f]
            e1y = pb[1, f] - pa[1, f]
            e1z = pb[2, f] - pa[2, f]
            e2x = pc[0, f] - pa[0, f]
            e2y = pc[1, f] - pa[1, f]
            e2z = pc[2, f] - pa[2, f]
            face[0, f] = e1y * e2z - e1z * e2y
            face[1, f] = e1z * e2x - e1x * e2z
            face[2, f] = e1x * e2y - e1y * e2x
        for g in (group[a], group[b], group[c]):
            row = acc[g]
            for k in range(3):
                for f in range(frames):
                    row[k, f] += face[k, f]
    out = np.empty((frames, n, 3), dtype=points.dtype)
    one = points.dtype.type(1.0)  # not a float64 literal: the loop stays in float32
    for i in range(n):
        g = group[i]
        for f in range(frames):
            x, y, z = acc[g, 0, f], acc[g, 1, f], acc[g, 2, f]
            norm = np.sqrt(x * x + y * y + z * z)
            inv = one / norm if norm > 0 else one
            out[f, i, 0] = x * inv
            out[f, i, 1] = y * inv
            out[f, i, 2] = z * inv
    return out
