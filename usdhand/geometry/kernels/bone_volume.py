"""The volume stage's per-frame step (:mod:`usdhand.deformers.volume`, beyond the paper; Hyun
et al. 2005 keep a limb's volume with a volume integral of its sweep): the numpy and numba
bodies behind :func:`restore`. Both take a batch of frames at once, the frames the innermost
(contiguous) axis of every array: the gathers of a triangle's corners fetch all the frames'
coordinates together.

Per frame, on the mesh with its seam duplicates welded:

1. every bone's volume V_b: the enclosed volume of its triangles closed by caps over its
   borders (the quality report's per-bone figure), 6 V_b = sum_t a . N_t over its triangles
   and the fans from each border loop's centroid, N_t = (b - a) x (c - a), about the welded
   points' mean (as the report: a border loop that ends where three bones meet leaves its
   cap open, and the sum then depends on the origin). The centroids are extra rows of the
   points and the fans extra triangles, so one blocked pass sums both;
2. only the vertices of a set fixed at build time move (the moving set), vertex i along its
   posed normal N_i (the sum of its triangles' N_t) by d_i = s_i (sum_b W_ib beta_b) N_i /
   |N_i|, W its bones' memberships and s_i = w_i smoothstep((|N_i| / |N_i|_rest - lo) /
   (hi - lo)) its rest share w_i, faded out where the vertex's area vector shrinks
   (:data:`FOLD`: the skin is squeezed or folds there, and a push would run it into itself);
3. the bones' amounts beta (B,), bounded by each bone's longest push, are a linearised step
   of the per-bone volumes, which are cubic in the amounts along the fixed directions: the
   first-order term of 6 V_b is sum_c J_bc beta_c with J_bc = sum_i phi_ib s_i |N_i| W_ic
   (the gradient of 6 V_b at vertex i is its bone-b triangles' sum of N_t, phi_ib |N_i|
   along N_i, phi_ib the share of vertex i's rest one-ring in bone b), and
   J beta = 6 (V_rest - V) is a B x B solve per frame (a closed form: no search), followed
   by one chord step with the same J on the volumes after the first push (only the
   triangles with a corner in the moving set, and the fans, are measured again);
4. a flip guard: a triangle whose face vector N'_t after the first push keeps less than
   :data:`KEEP` of its component along N_t before scales its corners' push down (each
   corner's push is multiplied by every incident triangle's factor
   (N'_t . N_t / |N_t|^2) / KEEP, clipped to [1e-6, 1]).

Bones within :data:`DEADBAND` of their rest volume get no residual, so the rest pose stays
exact (no bone is off, and nothing moves).
"""
from __future__ import annotations

from collections.abc import Iterator
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from usdhand.geometry.kernels.backend import available, jit

DEADBAND = 1e-5
"""A bone whose volume is within this fraction of its rest volume gets no residual."""
RIDGE = 1e-6
"""Tikhonov term of the bones' solve, times the largest |J|: a bone with no pushable skin
keeps beta 0 instead of an unbounded one."""
BLOCK = 2048
"""Triangles per block of the numpy face sums."""
FOLD = (0.7, 1.0)
"""|N_i| posed / rest (the vertex's area vector: it shrinks where the skin is squeezed or
folds) between which a vertex's share fades in."""
KEEP = 0.35
"""The flip guard's threshold: the share of a triangle's face vector its push must keep."""


class Pieces(NamedTuple):
    """The mesh's bones and the push's fixed parts (built once per rig), over the input's
    vertices (seam duplicates share their positions, so the welded mesh's sums are the
    input's over its triangles with the welded corners mapped to one duplicate each) and L
    extra rows, the caps' border loops' centroids.

    ``triangles`` (T, 3) the mesh's triangles and the caps' fans (border edge, centroid row),
    sorted by ``labels`` (T,): bone b + B for the last ``n_guard`` = G (the triangles with a
    corner in the moving set, and the fans: measured again by the chord step), bone b for
    the others; ``loop_members``, ``loop_starts`` (L,) each loop's vertices, loop by loop,
    and ``loop_weights`` (L,) 1 / their count; ``rest_volume`` (B,) 6 V_rest; ``limit`` (B,)
    the bounds of beta (each bone's longest push); ``mean`` (N,) the weights of the welded
    points' mean.

    The moving set (S vertices): ``share`` (S,) the rest shares, ``rest_size`` (S,) the rest
    |N_i|, ``membership`` (S, B) W, ``jacobian`` (B B, S) (entry phi_ib W_ic at row
    b B + c, times the stage's slope factor), ``normal_sum`` (S, G) its vertices' triangles
    among the last G; ``guard_corners`` (G, 3) the last G triangles' corners' rows in the set
    (-1 for a corner outside it, and for the fans); ``targets`` (K,) the input vertices of the
    set and ``slots`` (K,) their rows; ``rows`` (S,) the input vertex standing for each (the
    one the triangles name).
    """

    triangles: np.ndarray
    labels: np.ndarray
    n_guard: int
    loop_members: np.ndarray
    loop_starts: np.ndarray
    loop_weights: np.ndarray
    rest_volume: np.ndarray
    limit: np.ndarray
    mean: np.ndarray
    share: np.ndarray
    rest_size: np.ndarray
    membership: sp.csr_matrix
    jacobian: sp.csr_matrix
    normal_sum: sp.csr_matrix
    guard_corners: np.ndarray
    targets: np.ndarray
    slots: np.ndarray
    rows: np.ndarray


def restore(points: np.ndarray, pieces: Pieces) -> None:
    """Push ``points`` (N, 3, F) (frames last, updated in place) so that every bone keeps its
    rest volume: the compiled body when the kernels run (:mod:`.backend`), else numpy."""
    if not available():
        numpy_body(points, pieces)
        return
    w, j = pieces.membership, pieces.jacobian
    numba_body(points, pieces.triangles, pieces.labels, pieces.n_guard, pieces.loop_members,
               pieces.loop_starts, pieces.loop_weights, pieces.rest_volume, pieces.limit,
               pieces.mean, pieces.share, pieces.rest_size, FOLD[0], FOLD[1], w.indptr,
               w.indices, w.data, j.indptr, j.indices, j.data, pieces.guard_corners,
               pieces.targets, pieces.slots, pieces.rows, DEADBAND, RIDGE, KEEP)


def _planes(points: np.ndarray, origin: np.ndarray, pieces: Pieces) -> list[np.ndarray]:
    """The x, y, z planes (N + L, F) of ``points`` (N, 3, F) about ``origin`` (3, F), the
    loops' centroids in the last L rows."""
    n, f = points.shape[0], points.shape[2]
    out = []
    for k in range(3):
        plane = np.empty((n + len(pieces.loop_starts), f), points.dtype)
        np.subtract(points[:, k], origin[k], out=plane[:n])
        _centroid_planes(plane, n, pieces)
        out.append(plane)
    return out


def _centroid_planes(plane: np.ndarray, n: int, pieces: Pieces) -> None:
    """The loops' centroids of the first ``n`` rows of ``plane`` into its last L rows."""
    np.multiply(np.add.reduceat(plane[pieces.loop_members], pieces.loop_starts, axis=0),
                pieces.loop_weights[:, None], out=plane[n:])


def _label_sums(values: np.ndarray, labels: np.ndarray, sums: np.ndarray) -> None:
    """Add ``values`` (T, F) summed in float64 by their sorted ``labels`` (T,) into ``sums``."""
    first = np.concatenate([[0], np.flatnonzero(labels[1:] != labels[:-1]) + 1])
    sums[labels[first]] += np.add.reduceat(values, first, axis=0, dtype=np.float64)


def _gather(planes: list[np.ndarray], rows: np.ndarray, out: np.ndarray) -> list[np.ndarray]:
    """The x, y, z planes' ``rows`` (M,) into the first M rows of ``out`` (3, BLOCK, F)
    (``np.take`` into a buffer: no allocation per block)."""
    parts = [o[:len(rows)] for o in out]
    for plane, part in zip(planes, parts):
        np.take(plane, rows, axis=0, out=part)
    return parts


def _blocks(planes: list[np.ndarray], t: np.ndarray) -> Iterator[tuple]:
    """(lo, hi, a, b, c) for each :data:`BLOCK` of the triangles ``t`` (T, 3): the corners'
    x, y, z rows (3 arrays (hi - lo, F) each), gathered into buffers the blocks reuse."""
    buf = np.empty((3, 3, min(BLOCK, len(t)), planes[0].shape[1]), planes[0].dtype)
    for lo in range(0, len(t), BLOCK):
        hi = min(lo + BLOCK, len(t))
        yield lo, hi, *(_gather(planes, t[lo:hi, c], buf[c]) for c in range(3))


def _faces(planes: list[np.ndarray], t: np.ndarray, labels: np.ndarray,
           n_labels: int) -> tuple[np.ndarray, np.ndarray]:
    """The face vectors N_t (3, T, F) of the triangles ``t`` (T, 3) of ``planes`` (3 arrays
    (rows, F)), and the sums (n_labels, F) in float64 of their determinants a . N_t by
    ``labels`` (T,) (sorted), :data:`BLOCK` triangles at a time (the temporaries stay in
    cache)."""
    n, f = len(t), planes[0].shape[1]
    face = np.empty((3, n, f), planes[0].dtype)
    sums = np.zeros((n_labels, f))
    for lo, hi, (ax, ay, az), (ux, uy, uz), (vx, vy, vz) in _blocks(planes, t):
        ux -= ax
        uy -= ay
        uz -= az
        vx -= ax
        vy -= ay
        vz -= az
        nx, ny, nz = face[0, lo:hi], face[1, lo:hi], face[2, lo:hi]
        np.multiply(uy, vz, out=nx)
        nx -= uz * vy
        np.multiply(uz, vx, out=ny)
        ny -= ux * vz
        np.multiply(ux, vy, out=nz)
        nz -= uy * vx
        ax *= nx
        ay *= ny
        ax += ay
        az *= nz
        ax += az
        _label_sums(ax, labels[lo:hi], sums)
    return face, sums


def _dets(planes: list[np.ndarray], t: np.ndarray, labels: np.ndarray,
          n_labels: int) -> np.ndarray:
    """The sums (n_labels, F) in float64 of the determinants a . (b x c) of the triangles
    ``t`` (T, 3) of ``planes`` by ``labels`` (T,) (sorted), :data:`BLOCK` at a time."""
    sums = np.zeros((n_labels, planes[0].shape[1]))
    for lo, hi, (ax, ay, az), (bx, by, bz), (cx, cy, cz) in _blocks(planes, t):
        d = by * cz
        d -= bz * cy
        d *= ax
        e = bz * cx
        e -= bx * cz
        e *= ay
        d += e
        bx *= cy
        by *= cx
        bx -= by
        bx *= az
        d += bx
        _label_sums(d, labels[lo:hi], sums)
    return sums


def _solve(jac: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """beta (B, F) of the frames' (F, B, B) systems J beta = residual (B, F)."""
    n = jac.shape[1]
    ridge = RIDGE * np.abs(jac).max(axis=(1, 2), initial=0.0)[:, None, None] + 1e-300
    beta = np.linalg.solve(jac + ridge * np.eye(n), residual.T[:, :, None])[:, :, 0]
    return np.where(np.isfinite(beta), beta, 0.0).T


def _kept(face: np.ndarray, moved: np.ndarray, corners: np.ndarray,
          n_moving: int) -> np.ndarray:
    """The flip guard's factors (S + 1, F) (step 4; the last row for the corners outside the
    moving set): the product over each vertex's triangles whose face vector ``moved`` keeps
    less than :data:`KEEP` of its component along ``face`` (both (3, G, F)), visiting only
    those (they are few)."""
    nx, ny, nz = face
    dot = nx * moved[0]
    dot += ny * moved[1]
    dot += nz * moved[2]
    norm = nx * nx
    norm += ny * ny
    norm += nz * nz
    np.maximum(norm, 1e-30, out=norm)
    norm *= KEEP
    low = dot < norm
    factor = np.ones((n_moving + 1, face.shape[2]))
    if low.any():
        tri, frame = np.nonzero(low)
        kept = np.maximum(dot[tri, frame] / norm[tri, frame], 1e-6)
        for c in range(3):
            np.multiply.at(factor, (corners[tri, c], frame), kept)
    return factor


def numpy_body(points: np.ndarray, pieces: Pieces) -> None:
    """:func:`restore` in numpy, every step one array operation over (triangles or the moving
    set, frames) in the points' precision, the volumes summed in float64. The first push
    moves only the planes' rows of the moving set (the chord step measures the volumes on
    them); the points get the final push once."""
    target = pieces.rest_volume[:, None]
    n_bones = len(target)
    f = points.shape[2]
    # the origin in the points' precision (any origin the frame keeps serves the sums)
    mean = pieces.mean.astype(points.dtype)
    origin = (mean @ points.reshape(len(points), 3 * f)).reshape(3, f)
    planes = _planes(points, origin, pieces)
    g = len(pieces.triangles) - pieces.n_guard
    t, labels = pieces.triangles, pieces.labels
    face, sums = _faces(planes, t[g:], labels[g:] - n_bones, n_bones)  # the last G
    rest = _dets(planes, t[:g], labels[:g], n_bones)  # the others
    vol = rest + sums
    active = np.abs(target - vol) > DEADBAND * np.abs(target)
    if not active.any():
        return
    normal = [pieces.normal_sum @ k for k in face]  # N_i, (S, F) each
    size = np.sqrt(normal[0] * normal[0] + normal[1] * normal[1] + normal[2] * normal[2])
    np.maximum(size, 1e-30, out=size)
    u = np.clip((size / pieces.rest_size[:, None] - FOLD[0]) / (FOLD[1] - FOLD[0]), 0.0, 1.0)
    share = pieces.share[:, None] * (u * u * (3.0 - 2.0 * u))  # w_i, less where folded
    jac = (pieces.jacobian @ (share * size)).reshape(n_bones, n_bones, f)
    jac = jac.transpose(2, 0, 1)
    limit = pieces.limit[:, None]
    beta = np.clip(_solve(jac, np.where(active, target - vol, 0.0)), -limit, limit)
    scale = share / size  # the push per amount, along N_i
    # one chord step: the volumes after the first push, from the triangles it moved
    amount = (pieces.membership @ beta).astype(points.dtype) * scale
    n = len(points)
    for plane, k in zip(planes, normal):
        plane[pieces.rows] += amount * k
        _centroid_planes(plane, n, pieces)
    moved, moved_sums = _faces(planes, t[g:], labels[g:] - n_bones, n_bones)
    beta += _solve(jac, np.where(active, target - rest - moved_sums, 0.0))
    np.clip(beta, -limit, limit, out=beta)
    amount = (pieces.membership @ beta).astype(points.dtype) * scale
    amount *= _kept(face, moved, pieces.guard_corners, len(scale))[:-1].astype(points.dtype)
    final = np.stack([amount * k for k in normal], axis=1)
    points[pieces.targets] += final[pieces.slots]


@jit(cache=True, nogil=True, fastmath=True)
def _batch_faces(x, triangles, labels, first, face, sums):  # pragma: no cover - compiled
    """The determinants a . N_t of the triangles from ``first`` on of the rows ``x`` (rows, 3,
    F), summed by label into ``sums`` (labels, F), and their face vectors N_t into ``face``
    (T - first, 3, F) when it has rows (the frames the inner loop: contiguous lanes)."""
    n_frames = x.shape[2]
    store = face.shape[0] > 0
    for t in range(first, triangles.shape[0]):
        i0, i1, i2, lab = triangles[t, 0], triangles[t, 1], triangles[t, 2], labels[t]
        a, b, c = x[i0], x[i1], x[i2]
        for f in range(n_frames):
            ax, ay, az = a[0, f], a[1, f], a[2, f]
            ux, uy, uz = b[0, f] - ax, b[1, f] - ay, b[2, f] - az
            vx, vy, vz = c[0, f] - ax, c[1, f] - ay, c[2, f] - az
            nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
            if store:
                face[t - first, 0, f], face[t - first, 1, f], face[t - first, 2, f] = nx, ny, nz
            sums[lab, f] += ax * nx + ay * ny + az * nz


@jit(cache=True, nogil=True, fastmath=True)
def _batch_centroids(x, n, members, starts, weights):  # pragma: no cover - compiled
    """The loops' centroids of the first ``n`` rows of ``x`` (rows, 3, F) into its last L."""
    for loop in range(starts.shape[0]):
        end = starts[loop + 1] if loop + 1 < starts.shape[0] else members.shape[0]
        row = x[n + loop]
        for k in range(3):
            for f in range(x.shape[2]):
                row[k, f] = 0.0
        for q in range(starts[loop], end):
            member = x[members[q]]
            for k in range(3):
                for f in range(x.shape[2]):
                    row[k, f] += member[k, f]
        for k in range(3):
            for f in range(x.shape[2]):
                row[k, f] *= weights[loop]


@jit(cache=True, nogil=True, fastmath=True)
def _batch_amounts(beta, scale, w_ptr, w_idx, w_val, out):  # pragma: no cover - compiled
    """The push's amounts (S, F) along N_i: (W beta) times ``scale`` (S, F)."""
    n_frames = beta.shape[1]
    for s in range(scale.shape[0]):
        for f in range(n_frames):
            out[s, f] = 0.0
        for q in range(w_ptr[s], w_ptr[s + 1]):
            w, b = w_val[q], w_idx[q]
            for f in range(n_frames):
                out[s, f] += w * beta[b, f]
        for f in range(n_frames):
            out[s, f] *= scale[s, f]


@jit(cache=True, nogil=True, fastmath=True)
def _batch_solve(jac, residual, limit, ridge, beta):  # pragma: no cover - compiled
    """Add to ``beta`` (B, F) the frames' solutions of (J + ridge) x = ``residual`` (B, F),
    J the rows of ``jac`` (B B, F), and clip it to +- ``limit``."""
    n_bones, n_frames = beta.shape
    m = np.empty((n_bones, n_bones))
    r = np.empty(n_bones)
    for f in range(n_frames):
        top = 0.0
        for row in range(n_bones * n_bones):
            m[row // n_bones, row % n_bones] = jac[row, f]
            top = max(top, abs(jac[row, f]))
        for b in range(n_bones):
            m[b, b] += ridge * top + 1e-300
            r[b] = residual[b, f]
        x = np.linalg.solve(m, r)
        for b in range(n_bones):
            if np.isfinite(x[b]):
                beta[b, f] += x[b]
            beta[b, f] = min(max(beta[b, f], -limit[b]), limit[b])


@jit(cache=True, nogil=True, fastmath=True)
def numba_body(points, triangles, labels, n_guard, members, starts, weights, rest_volume,
               limit, mean, rest_share, rest_size, lo, hi, w_ptr, w_idx, w_val, j_ptr, j_idx,
               j_val, guard_corners, targets, slots, rows, deadband, ridge,
               keep):  # pragma: no cover - compiled
    """:func:`restore` over the batch's frames at once, as the numpy body (the frames the
    inner loops, in the points' precision, the volumes summed in float64): ``points``
    (N, 3, F); the rest as :class:`Pieces`' fields, the sparse matrices as CSR (pointers,
    indices, values)."""
    n_points, n_frames, n_bones = points.shape[0], points.shape[2], rest_volume.shape[0]
    n_tris, n_moving = triangles.shape[0], rest_share.shape[0]
    g0 = n_tris - n_guard
    origin = np.zeros((3, n_frames))
    for i in range(n_points):
        for k in range(3):
            for f in range(n_frames):
                origin[k, f] += mean[i] * points[i, k, f]
    x = np.empty((n_points + starts.shape[0], 3, n_frames), points.dtype)
    for i in range(n_points):
        for k in range(3):
            for f in range(n_frames):
                x[i, k, f] = points[i, k, f] - origin[k, f]
    _batch_centroids(x, n_points, members, starts, weights)
    rest = np.zeros((n_bones, n_frames))
    _batch_faces(x, triangles[:g0], labels[:g0], 0, x[:0], rest)
    face = np.empty((n_guard, 3, n_frames), points.dtype)
    sums = np.zeros((2 * n_bones, n_frames))
    _batch_faces(x, triangles, labels, g0, face, sums)
    residual = np.empty((n_bones, n_frames))
    active = np.empty((n_bones, n_frames), dtype=np.bool_)
    for b in range(n_bones):
        for f in range(n_frames):
            r = rest_volume[b] - rest[b, f] - sums[b + n_bones, f]
            active[b, f] = abs(r) > deadband * abs(rest_volume[b])
            residual[b, f] = r if active[b, f] else 0.0
    if not active.any():
        return
    normal = np.zeros((n_moving + 1, 3, n_frames), points.dtype)  # the last row: outside
    for t in range(n_guard):  # N_i: the sums over the moving vertices' triangles
        for c in range(3):
            row = normal[guard_corners[t, c]]
            for k in range(3):
                for f in range(n_frames):
                    row[k, f] += face[t, k, f]
    size = np.empty((n_moving, n_frames))
    share = np.empty((n_moving, n_frames))
    for s in range(n_moving):
        for f in range(n_frames):
            n0, n1, n2 = normal[s, 0, f], normal[s, 1, f], normal[s, 2, f]
            size[s, f] = max(np.sqrt(n0 * n0 + n1 * n1 + n2 * n2), 1e-30)
            u = min(max((size[s, f] / rest_size[s] - lo) / (hi - lo), 0.0), 1.0)
            share[s, f] = rest_share[s] * u * u * (3.0 - 2.0 * u)
    jac = np.zeros((n_bones * n_bones, n_frames))
    for row in range(n_bones * n_bones):
        for q in range(j_ptr[row], j_ptr[row + 1]):
            s, v = j_idx[q], j_val[q]
            for f in range(n_frames):
                jac[row, f] += v * share[s, f] * size[s, f]
    scale = share / size  # the push per amount, along N_i
    beta = np.zeros((n_bones, n_frames))
    _batch_solve(jac, residual, limit, ridge, beta)
    amount = np.empty((n_moving, n_frames))
    _batch_amounts(beta, scale, w_ptr, w_idx, w_val, amount)
    for s in range(n_moving):  # the first push, on the rows of the moving set
        for k in range(3):
            for f in range(n_frames):
                x[rows[s], k, f] += amount[s, f] * normal[s, k, f]
    _batch_centroids(x, n_points, members, starts, weights)
    moved = np.empty((n_guard, 3, n_frames), points.dtype)
    sums[:] = 0.0
    _batch_faces(x, triangles, labels, g0, moved, sums)
    for b in range(n_bones):
        for f in range(n_frames):
            r = rest_volume[b] - rest[b, f] - sums[b + n_bones, f]
            residual[b, f] = r if active[b, f] else 0.0
    _batch_solve(jac, residual, limit, ridge, beta)
    factor = np.ones((n_moving + 1, n_frames))
    for t in range(n_guard):  # the flip guard
        for f in range(n_frames):
            n0, n1, n2 = face[t, 0, f], face[t, 1, f], face[t, 2, f]
            dot = n0 * moved[t, 0, f] + n1 * moved[t, 1, f] + n2 * moved[t, 2, f]
            kept = dot / (max(n0 * n0 + n1 * n1 + n2 * n2, 1e-30) * keep)
            if kept < 1.0:
                for c in range(3):
                    factor[guard_corners[t, c], f] *= max(kept, 1e-6)
    _batch_amounts(beta, scale * factor[:n_moving], w_ptr, w_idx, w_val, amount)
    for v in range(targets.shape[0]):
        s = slots[v]
        for k in range(3):
            for f in range(n_frames):
                points[targets[v], k, f] += amount[s, f] * normal[s, k, f]
