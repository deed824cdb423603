"""The volume stage's per-frame solve (:mod:`usdhand.deformers.volume`, beyond the paper; Hyun
et al. 2005 keep a limb's volume with a volume integral of its sweep): the numpy and numba
bodies behind :func:`restore`.

Per frame, on the welded mesh (seam duplicates one vertex):

1. every bone's volume V_b: the enclosed volume of its triangles closed by caps over its
   borders (the quality report's per-bone figure), 6 V_b = sum_t det(a, b, c) over its
   triangles and the fans from each border loop's centroid;
2. the push d_i = s_i n_i along the posed unit vertex normal n_i, with the weight
   s_i = w_i smoothstep((r_i - lo) / (hi - lo)) smoothed by a few neighbour averages: w_i the
   vertex's fixed share (its skin faces the back of the hand at rest), r_i its posed / rest
   area ratio (skin squeezed into a fold, r_i < lo, is not pushed: it would run into the
   other side of the fold);
3. the bones' amounts beta (B,): vertex i moves by d_i sum_b W_ib beta_b (W the bones'
   memberships, smoothed over the borders so that the move has no step), and beta solves
   the linearized volumes J beta = V_rest - V (J_bc = sum over the corners i of bone b's
   triangles t of N_t . d_i W_ic / 6, N_t = (x_1 - x_0) cross (x_2 - x_0): the gradient of
   the closed part's volume, the caps' centroids held), by
   :data:`STEPS` chord steps with the same J. Bones within :data:`DEADBAND` of their rest
   volume get no push (their residual stays 0 through the steps), so the rest pose stays
   exact.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from usdhand.geometry.kernels.backend import available, jit

STEPS = 2
DEADBAND = 1e-5
"""A bone whose volume is within this fraction of its rest volume is not pushed."""
RIDGE = 1e-6
"""Tikhonov term of the bones' solve, times the largest |J|: a bone with no pushable skin
keeps beta 0 instead of an unbounded one."""


class Pieces(NamedTuple):
    """The welded mesh, its bones and the push's fixed parts (built once per rig).

    ``rep`` (M,) one input vertex per welded vertex, ``index`` (N,) the welded id of every
    input vertex; ``triangles`` (T, 3) welded and ``labels`` (T,) their bones;
    ``cap_edges`` (C, 2), ``cap_loop`` (C,), ``cap_labels`` (C,) the caps' border edges,
    loops and bones, ``centroids`` (L, M) each loop's mean; ``incidence`` (M, T); ``average``
    (M, M) the neighbour average; ``membership`` (M, B) W; ``share`` (M,) w; ``rest_area``
    (M,) the vertex areas x 2 and ``rest_volume`` (B,) 6 V_rest; ``lo``, ``hi`` the area
    ratios of the fold mask; ``smooth`` the neighbour averages of s. ``typed`` holds the numpy
    body's matrices (:func:`numpy_arrays`), built on first use.
    """

    rep: np.ndarray
    index: np.ndarray
    triangles: np.ndarray
    labels: np.ndarray
    cap_edges: np.ndarray
    cap_loop: np.ndarray
    cap_labels: np.ndarray
    centroids: sp.csr_matrix
    incidence: sp.csr_matrix
    average: sp.csr_matrix
    membership: sp.csr_matrix
    share: np.ndarray
    rest_area: np.ndarray
    rest_volume: np.ndarray
    lo: float
    hi: float
    smooth: int
    typed: dict


class NumpyArrays(NamedTuple):
    """The numpy body's matrices. Per (vertex, bone) pair of a triangle corner: ``pair_faces``
    (P, T) sums the face vectors N_t of the vertex's triangles of that bone (A_ib), so
    that J_bc = sum_i (A_ib . d_i) W_ic is ``jacobian`` (B B, P) (entry W_ic at row b B + c)
    times the pairs' dots, ``pair_vertex`` (P,) and ``pair_sum`` (M, P) the vertex normals'
    sum; ``label_sum`` (B, T) and ``cap_sum`` (B, C) the bones' sums of the determinants."""

    pair_faces: sp.csr_matrix
    pair_vertex: np.ndarray
    pair_sum: sp.csr_matrix
    jacobian: sp.csr_matrix
    label_sum: sp.csr_matrix
    cap_sum: sp.csr_matrix


def numpy_arrays(pieces: Pieces) -> NumpyArrays:
    """The numpy body's matrices of ``pieces`` (cached in ``pieces.typed``)."""
    if "numpy" in pieces.typed:
        return pieces.typed["numpy"]
    t, labels = pieces.triangles, pieces.labels
    n_bones, m = len(pieces.rest_volume), len(pieces.rep)
    corner_vertex = t.T.ravel()
    corner_tri = np.tile(np.arange(len(t)), 3)
    key, pair_of = np.unique(corner_vertex * n_bones + labels[corner_tri], return_inverse=True)
    n_pairs = len(key)
    vertex, bone = key // n_bones, key % n_bones
    pair_faces = sp.csr_matrix((np.ones(len(corner_tri)), (pair_of.ravel(), corner_tri)),
                               shape=(n_pairs, len(t)))
    pair_sum = sp.csr_matrix((np.ones(n_pairs), (vertex, np.arange(n_pairs))),
                             shape=(m, n_pairs))
    w = pieces.membership[vertex].tocoo()  # (P, B): each pair's vertex's memberships
    jacobian = sp.csr_matrix((w.data, (bone[w.row] * n_bones + w.col, w.row)),
                             shape=(n_bones * n_bones, n_pairs))
    label_sum = sp.csr_matrix((np.ones(len(t)), (labels, np.arange(len(t)))),
                              shape=(n_bones, len(t)))
    n_caps = len(pieces.cap_labels)
    cap_sum = sp.csr_matrix((np.ones(n_caps), (pieces.cap_labels, np.arange(n_caps))),
                            shape=(n_bones, n_caps))
    pieces.typed["numpy"] = NumpyArrays(pair_faces, vertex, pair_sum, jacobian, label_sum,
                                        cap_sum)
    return pieces.typed["numpy"]


def restore(points: np.ndarray, pieces: Pieces) -> None:
    """Push ``points`` (N, 3, F) (frames last, updated in place) so that every bone keeps its
    rest volume: the compiled body when the kernels run (:mod:`.backend`), else numpy."""
    if not available():
        numpy_body(points, pieces)
        return
    c, a, m = pieces.centroids, pieces.average, pieces.membership
    numba_body(points, pieces.rep, pieces.index, pieces.triangles, pieces.labels,
               pieces.cap_edges, pieces.cap_loop, pieces.cap_labels, c.indptr, c.indices,
               c.data, a.indptr, a.indices, a.data, m.indptr, m.indices, m.data,
               pieces.share, pieces.rest_area, pieces.rest_volume, pieces.lo, pieces.hi,
               pieces.smooth, STEPS, DEADBAND, RIDGE)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cross products along axis 1 of (K, 3, F) arrays."""
    out = np.empty_like(u)
    out[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    out[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    out[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return out


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Dot products along axis 1 of (K, 3, F) arrays -> (K, F)."""
    return u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1] + u[:, 2] * v[:, 2]


def _volumes(p: np.ndarray, pieces: Pieces, arrays: NumpyArrays,
             face: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """6 V_b (B, F) in float64 of welded points ``p`` (M, 3, F), and the face vectors
    N_t (T, 3, F) (given, or computed): det(a, b, c) = a . N_t."""
    t = pieces.triangles
    a = p[t[:, 0]]
    if face is None:
        face = _cross(p[t[:, 1]] - a, p[t[:, 2]] - a)
    m, f = p.shape[0], p.shape[2]
    cent = (pieces.centroids @ p.reshape(m, 3 * f)).reshape(-1, 3, f)
    cap = _dot(p[pieces.cap_edges[:, 0]], _cross(p[pieces.cap_edges[:, 1]],
                                                  cent[pieces.cap_loop]))
    vol = (arrays.label_sum @ _dot(a, face).astype(np.float64)
           + arrays.cap_sum @ cap.astype(np.float64))
    return vol, face


def _solve(jac: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """beta (B, F) of the frames' (F, B, B) systems."""
    n = jac.shape[1]
    ridge = RIDGE * np.abs(jac).max(axis=(1, 2), initial=0.0)[:, None, None] + 1e-300
    beta = np.linalg.solve(jac + ridge * np.eye(n), residual.T[:, :, None])[:, :, 0]
    return np.where(np.isfinite(beta), beta, 0.0).T


def numpy_body(points: np.ndarray, pieces: Pieces) -> None:
    """:func:`restore` in numpy, every step one array operation over (vertices, triangles or
    pairs, 3, frames) in the points' precision, the volumes summed in float64."""
    arrays = numpy_arrays(pieces)
    n_bones = len(pieces.rest_volume)
    target = pieces.rest_volume[:, None]
    p = points[pieces.rep]
    p -= p.mean(axis=0)  # volumes do not depend on the origin: keep it near
    vol, face = _volumes(p, pieces, arrays)
    active = np.abs(target - vol) > DEADBAND * np.abs(target)
    residual = np.where(active, target - vol, 0.0)
    if not residual.any():
        return
    m, f = p.shape[0], p.shape[2]
    per_pair = (arrays.pair_faces @ face.reshape(len(face), 3 * f)).reshape(-1, 3, f)  # A_ib
    normal = (arrays.pair_sum @ per_pair.reshape(len(per_pair), 3 * f)).reshape(m, 3, f)
    area = pieces.incidence @ np.sqrt(_dot(face, face))
    u = np.clip((area / pieces.rest_area[:, None] - pieces.lo) / (pieces.hi - pieces.lo),
                0.0, 1.0)
    s = pieces.share[:, None] * u * u * (3.0 - 2.0 * u)
    for _ in range(pieces.smooth):
        s = pieces.average @ s
    s /= np.maximum(np.sqrt(_dot(normal, normal)), 1e-30)
    push = normal * s[:, None].astype(p.dtype)  # d_i
    dots = _dot(per_pair, push[arrays.pair_vertex]).astype(np.float64)
    jac = (arrays.jacobian @ dots).reshape(n_bones, n_bones, f).transpose(2, 0, 1)
    beta = np.zeros_like(residual)
    for step in range(STEPS):
        beta += _solve(jac, residual)
        amount = (pieces.membership @ beta).astype(p.dtype)[:, None]
        if step + 1 < STEPS:
            vol = _volumes(p + push * amount, pieces, arrays)[0]
            residual = np.where(active, target - vol, 0.0)
    points += (push * amount)[pieces.index]


@jit(cache=True, nogil=True, fastmath=True)
def _frame_volumes(x, triangles, labels, cap_edges, cap_loop, cap_labels, c_ptr, c_idx, c_val,
                   out):  # pragma: no cover - compiled
    """6 V_b of one frame's welded points ``x`` (M, 3) into ``out`` (B,)."""
    out[:] = 0.0
    for t in range(triangles.shape[0]):
        a, b, c = x[triangles[t, 0]], x[triangles[t, 1]], x[triangles[t, 2]]
        out[labels[t]] += (a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2])
                           + a[2] * (b[0] * c[1] - b[1] * c[0]))
    n_loops = c_ptr.shape[0] - 1
    cent = np.zeros((n_loops, 3))
    for i in range(n_loops):
        for q in range(c_ptr[i], c_ptr[i + 1]):
            for k in range(3):
                cent[i, k] += c_val[q] * x[c_idx[q], k]
    for e in range(cap_edges.shape[0]):
        a, b, c = x[cap_edges[e, 0]], x[cap_edges[e, 1]], cent[cap_loop[e]]
        out[cap_labels[e]] += (a[0] * (b[1] * c[2] - b[2] * c[1])
                               + a[1] * (b[2] * c[0] - b[0] * c[2])
                               + a[2] * (b[0] * c[1] - b[1] * c[0]))


@jit(cache=True, nogil=True, fastmath=True)
def numba_body(points, rep, index, triangles, labels, cap_edges, cap_loop, cap_labels, c_ptr,
               c_idx, c_val, a_ptr, a_idx, a_val, w_ptr, w_idx, w_val, share, rest_area,
               rest_volume, lo, hi, smooth, steps, deadband, ridge):  # pragma: no cover
    """:func:`restore` frame by frame, in float64: ``points`` (N, 3, F); the rest as
    :class:`Pieces`' fields, the sparse matrices as CSR (pointers, indices, values)."""
    n_frames, m, n_bones = points.shape[2], rep.shape[0], rest_volume.shape[0]
    x = np.empty((m, 3))
    vol = np.empty(n_bones)
    for f in range(n_frames):
        for i in range(m):
            for k in range(3):
                x[i, k] = points[rep[i], k, f]
        mean = np.zeros(3)
        for i in range(m):
            for k in range(3):
                mean[k] += x[i, k]
        for i in range(m):
            for k in range(3):
                x[i, k] -= mean[k] / m
        _frame_volumes(x, triangles, labels, cap_edges, cap_loop, cap_labels, c_ptr, c_idx,
                       c_val, vol)
        residual = np.zeros(n_bones)
        active = np.zeros(n_bones, dtype=np.bool_)
        any_off = False
        for b in range(n_bones):
            r = rest_volume[b] - vol[b]
            if abs(r) > deadband * abs(rest_volume[b]):
                residual[b] = r
                active[b] = True
                any_off = True
        if not any_off:
            continue
        normal = np.zeros((m, 3))
        area = np.zeros(m)
        for t in range(triangles.shape[0]):
            i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
            u0, u1, u2 = x[i1, 0] - x[i0, 0], x[i1, 1] - x[i0, 1], x[i1, 2] - x[i0, 2]
            v0, v1, v2 = x[i2, 0] - x[i0, 0], x[i2, 1] - x[i0, 1], x[i2, 2] - x[i0, 2]
            n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
            ar = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            for i in (i0, i1, i2):
                normal[i, 0] += n0
                normal[i, 1] += n1
                normal[i, 2] += n2
                area[i] += ar
        s = np.empty(m)
        for i in range(m):
            u = min(max((area[i] / rest_area[i] - lo) / (hi - lo), 0.0), 1.0)
            s[i] = share[i] * u * u * (3.0 - 2.0 * u)
        tmp = np.empty(m)
        for _ in range(smooth):
            for i in range(m):
                acc = 0.0
                for q in range(a_ptr[i], a_ptr[i + 1]):
                    acc += a_val[q] * s[a_idx[q]]
                tmp[i] = acc
            s[:] = tmp
        push = np.empty((m, 3))
        for i in range(m):
            nn = max(np.sqrt(normal[i, 0] ** 2 + normal[i, 1] ** 2 + normal[i, 2] ** 2),
                     1e-300)
            for k in range(3):
                push[i, k] = normal[i, k] * s[i] / nn
        jac = np.zeros((n_bones, n_bones))
        for t in range(triangles.shape[0]):
            bt = labels[t]
            i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
            u0, u1, u2 = x[i1, 0] - x[i0, 0], x[i1, 1] - x[i0, 1], x[i1, 2] - x[i0, 2]
            v0, v1, v2 = x[i2, 0] - x[i0, 0], x[i2, 1] - x[i0, 1], x[i2, 2] - x[i0, 2]
            n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
            for k in range(3):
                i = triangles[t, k]
                g = push[i, 0] * n0 + push[i, 1] * n1 + push[i, 2] * n2
                for q in range(w_ptr[i], w_ptr[i + 1]):
                    jac[bt, w_idx[q]] += g * w_val[q]
        scale = 0.0
        for b in range(n_bones):
            for c in range(n_bones):
                scale = max(scale, abs(jac[b, c]))
        for b in range(n_bones):
            jac[b, b] += ridge * scale + 1e-300
        beta = np.zeros(n_bones)
        amount = np.zeros(m)
        moved = np.empty((m, 3))
        for step in range(steps):
            delta = np.linalg.solve(jac, residual)
            for b in range(n_bones):
                if np.isfinite(delta[b]):
                    beta[b] += delta[b]
            for i in range(m):
                acc = 0.0
                for q in range(w_ptr[i], w_ptr[i + 1]):
                    acc += w_val[q] * beta[w_idx[q]]
                amount[i] = acc
                for k in range(3):
                    moved[i, k] = x[i, k] + push[i, k] * acc
            if step + 1 < steps:
                _frame_volumes(moved, triangles, labels, cap_edges, cap_loop, cap_labels,
                               c_ptr, c_idx, c_val, vol)
                for b in range(n_bones):
                    residual[b] = rest_volume[b] - vol[b] if active[b] else 0.0
        for v in range(index.shape[0]):
            i = index[v]
            for k in range(3):
                points[v, k, f] += push[i, k] * amount[i]
