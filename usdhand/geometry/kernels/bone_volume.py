"""The volume stage's per-frame step (:mod:`usdhand.deformers.volume`, beyond the paper; Hyun
et al. 2005 keep a limb's volume with a volume integral of its sweep): the numpy and numba
bodies behind :func:`restore`.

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
    among the last G; ``corner_sum`` (S, G) which of the last G triangles' corners are whose,
    ``guard_corners`` (G, 3) their rows (-1 for a corner outside the set, and for the fans);
    ``targets`` (K,) the input vertices of the set and ``slots`` (K,) their rows.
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
    corner_sum: sp.csr_matrix
    guard_corners: np.ndarray
    targets: np.ndarray
    slots: np.ndarray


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
               pieces.targets, pieces.slots, DEADBAND, RIDGE, KEEP)


def _planes(points: np.ndarray, origin: np.ndarray, pieces: Pieces) -> list[np.ndarray]:
    """The x, y, z planes (N + L, F) of ``points`` (N, 3, F) about ``origin`` (3, F), the
    loops' centroids in the last L rows."""
    n, f = points.shape[0], points.shape[2]
    out = []
    for k in range(3):
        plane = np.empty((n + len(pieces.loop_starts), f), points.dtype)
        np.subtract(points[:, k], origin[k], out=plane[:n])
        plane[n:] = np.add.reduceat(plane[pieces.loop_members], pieces.loop_starts, axis=0)
        plane[n:] *= pieces.loop_weights[:, None]
        out.append(plane)
    return out


def _faces(planes: list[np.ndarray], t: np.ndarray, labels: np.ndarray,
           n_labels: int) -> tuple[np.ndarray, np.ndarray]:
    """The face vectors N_t (3, T, F) of the triangles ``t`` (T, 3) of ``planes`` (3 arrays
    (rows, F)), and the sums (n_labels, F) in float64 of their determinants a . N_t by
    ``labels`` (T,) (sorted), :data:`BLOCK` triangles at a time (the temporaries stay in
    cache)."""
    n, f = len(t), planes[0].shape[1]
    face = np.empty((3, n, f), planes[0].dtype)
    sums = np.zeros((n_labels, f))
    px, py, pz = planes
    for lo in range(0, n, BLOCK):
        hi = min(lo + BLOCK, n)
        i0, i1, i2 = t[lo:hi, 0], t[lo:hi, 1], t[lo:hi, 2]
        ax, ay, az = px[i0], py[i0], pz[i0]
        ux, uy, uz = px[i1], py[i1], pz[i1]
        ux -= ax
        uy -= ay
        uz -= az
        vx, vy, vz = px[i2], py[i2], pz[i2]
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
        lab = labels[lo:hi]
        first = np.concatenate([[0], np.flatnonzero(lab[1:] != lab[:-1]) + 1])
        sums[lab[first]] += np.add.reduceat(ax.astype(np.float64), first, axis=0)
    return face, sums


def _dets(planes: list[np.ndarray], t: np.ndarray, labels: np.ndarray,
          n_labels: int) -> np.ndarray:
    """The sums (n_labels, F) in float64 of the determinants a . (b x c) of the triangles
    ``t`` (T, 3) of ``planes`` by ``labels`` (T,) (sorted), :data:`BLOCK` at a time."""
    sums = np.zeros((n_labels, planes[0].shape[1]))
    px, py, pz = planes
    for lo in range(0, len(t), BLOCK):
        hi = min(lo + BLOCK, len(t))
        i0, i1, i2 = t[lo:hi, 0], t[lo:hi, 1], t[lo:hi, 2]
        by, bz, cy, cz = py[i1], pz[i1], py[i2], pz[i2]
        d = by * cz
        d -= bz * cy
        d *= px[i0]
        bx, cx = px[i1], px[i2]
        e = bz * cx
        e -= bx * cz
        e *= py[i0]
        d += e
        bx *= cy
        by *= cx
        bx -= by
        bx *= pz[i0]
        d += bx
        lab = labels[lo:hi]
        first = np.concatenate([[0], np.flatnonzero(lab[1:] != lab[:-1]) + 1])
        sums[lab[first]] += np.add.reduceat(d.astype(np.float64), first, axis=0)
    return sums


def _solve(jac: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """beta (B, F) of the frames' (F, B, B) systems J beta = residual (B, F)."""
    n = jac.shape[1]
    ridge = RIDGE * np.abs(jac).max(axis=(1, 2), initial=0.0)[:, None, None] + 1e-300
    beta = np.linalg.solve(jac + ridge * np.eye(n), residual.T[:, :, None])[:, :, 0]
    return np.where(np.isfinite(beta), beta, 0.0).T


def numpy_body(points: np.ndarray, pieces: Pieces) -> None:
    """:func:`restore` in numpy, every step one array operation over (triangles or the moving
    set, frames) in the points' precision, the volumes summed in float64. The first push is
    applied in place, the chord step's volumes measured on it, and the rest of the push
    added after."""
    target = pieces.rest_volume[:, None]
    n_bones = len(target)
    f = points.shape[2]
    origin = (pieces.mean @ points.reshape(len(points), 3 * f)).reshape(3, f)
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

    def push(beta: np.ndarray) -> np.ndarray:
        amount = (pieces.membership @ beta).astype(points.dtype) * scale
        return np.stack([amount * k for k in normal], axis=1)

    # one chord step: the volumes after the first push, from the triangles it moved
    first = push(beta)
    points[pieces.targets] += first[pieces.slots]
    moved, moved_sums = _faces(_planes(points, origin, pieces), t[g:], labels[g:] - n_bones,
                               n_bones)
    beta += _solve(jac, np.where(active, target - rest - moved_sums, 0.0))
    np.clip(beta, -limit, limit, out=beta)
    # the flip guard (step 4), from the first push's faces
    nx, ny, nz = face
    kept = nx * moved[0]
    kept += ny * moved[1]
    kept += nz * moved[2]
    kept /= np.maximum(nx * nx + ny * ny + nz * nz, 1e-30) * KEEP
    final = push(beta)
    log = np.log(np.clip(kept, 1e-6, 1.0))
    final *= np.exp(pieces.corner_sum @ log).astype(final.dtype)[:, None]
    final -= first
    points[pieces.targets] += final[pieces.slots]


@jit(cache=True, nogil=True, fastmath=True)
def _frame_faces(x, triangles, labels, first, stored, face, sums):  # pragma: no cover
    """The sums of the determinants a . N_t by label into ``sums`` of one frame's rows ``x``
    (N + L, 3) from triangle ``first`` on, and their face vectors from triangle ``stored`` on
    into ``face`` (T, 3)."""
    sums[:] = 0.0
    for t in range(first, triangles.shape[0]):
        i0, i1, i2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        u0, u1, u2 = x[i1, 0] - x[i0, 0], x[i1, 1] - x[i0, 1], x[i1, 2] - x[i0, 2]
        v0, v1, v2 = x[i2, 0] - x[i0, 0], x[i2, 1] - x[i0, 1], x[i2, 2] - x[i0, 2]
        n0, n1, n2 = u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0
        if t >= stored:
            face[t, 0], face[t, 1], face[t, 2] = n0, n1, n2
        sums[labels[t]] += x[i0, 0] * n0 + x[i0, 1] * n1 + x[i0, 2] * n2


@jit(cache=True, nogil=True, fastmath=True)
def _centroid_rows(x, n, members, starts, weights):  # pragma: no cover - compiled
    """The loops' centroids of the first ``n`` rows of ``x`` into its last L rows."""
    for loop in range(starts.shape[0]):
        end = starts[loop + 1] if loop + 1 < starts.shape[0] else members.shape[0]
        for k in range(3):
            acc = 0.0
            for q in range(starts[loop], end):
                acc += x[members[q], k]
            x[n + loop, k] = acc * weights[loop]


@jit(cache=True, nogil=True, fastmath=True)
def _frame_push(beta, share, size, normal, w_ptr, w_idx, w_val,
                push):  # pragma: no cover - compiled
    """The push (S, 3) of amounts ``beta`` (B,) into ``push`` (its last row 0)."""
    n_moving = share.shape[0]
    for s in range(n_moving):
        acc = 0.0
        for q in range(w_ptr[s], w_ptr[s + 1]):
            acc += w_val[q] * beta[w_idx[q]]
        a = acc * share[s] / size[s]
        for k in range(3):
            push[s, k] = a * normal[s, k]
    for k in range(3):
        push[n_moving, k] = 0.0


@jit(cache=True, nogil=True, fastmath=True)
def numba_body(points, triangles, labels, n_guard, members, starts, weights, rest_volume,
               limit, mean, rest_share, rest_size, lo, hi, w_ptr, w_idx, w_val, j_ptr, j_idx,
               j_val, guard_corners, targets, slots, deadband, ridge,
               keep):  # pragma: no cover - compiled
    """:func:`restore` frame by frame, in float64: ``points`` (N, 3, F); the rest as
    :class:`Pieces`' fields, the sparse matrices as CSR (pointers, indices, values)."""
    n_points, n_frames, n_bones = points.shape[0], points.shape[2], rest_volume.shape[0]
    n_tris, n_moving = triangles.shape[0], rest_share.shape[0]
    share = np.empty(n_moving)
    g0 = n_tris - n_guard
    x = np.empty((n_points + starts.shape[0], 3))
    face = np.empty((n_tris, 3))
    moved = np.empty((n_tris, 3))
    sums = np.empty(2 * n_bones)
    moved_sums = np.empty(2 * n_bones)
    normal = np.empty((n_moving + 1, 3))  # the last row: corners outside the set
    size = np.empty(n_moving)
    first = np.empty((n_moving + 1, 3))
    final = np.empty((n_moving + 1, 3))
    scale = np.empty(n_moving + 1)
    residual = np.empty(n_bones)
    active = np.empty(n_bones, dtype=np.bool_)
    for f in range(n_frames):
        o0 = o1 = o2 = 0.0
        for i in range(n_points):
            x[i, 0], x[i, 1], x[i, 2] = points[i, 0, f], points[i, 1, f], points[i, 2, f]
            o0 += mean[i] * x[i, 0]
            o1 += mean[i] * x[i, 1]
            o2 += mean[i] * x[i, 2]
        for i in range(n_points):
            x[i, 0] -= o0
            x[i, 1] -= o1
            x[i, 2] -= o2
        _centroid_rows(x, n_points, members, starts, weights)
        _frame_faces(x, triangles, labels, 0, g0, face, sums)
        for b in range(n_bones):
            r = rest_volume[b] - sums[b] - sums[b + n_bones]
            active[b] = abs(r) > deadband * abs(rest_volume[b])
            residual[b] = r if active[b] else 0.0
        if not active.any():
            continue
        normal[:] = 0.0
        for t in range(g0, n_tris):  # N_i: the sums over the moving vertices' triangles
            for c in range(3):
                row = guard_corners[t - g0, c]
                for k in range(3):
                    normal[row, k] += face[t, k]
        for s in range(n_moving):
            n0, n1, n2 = normal[s, 0], normal[s, 1], normal[s, 2]
            size[s] = max(np.sqrt(n0 * n0 + n1 * n1 + n2 * n2), 1e-30)
            u = min(max((size[s] / rest_size[s] - lo) / (hi - lo), 0.0), 1.0)
            share[s] = rest_share[s] * u * u * (3.0 - 2.0 * u)
        jac = np.zeros((n_bones, n_bones))
        top = 0.0
        for row in range(n_bones * n_bones):
            acc = 0.0
            for q in range(j_ptr[row], j_ptr[row + 1]):
                acc += j_val[q] * share[j_idx[q]] * size[j_idx[q]]
            jac[row // n_bones, row % n_bones] = acc
            top = max(top, abs(acc))
        for b in range(n_bones):
            jac[b, b] += ridge * top + 1e-300
        beta = np.linalg.solve(jac, residual)
        for b in range(n_bones):
            if not np.isfinite(beta[b]):
                beta[b] = 0.0
            beta[b] = min(max(beta[b], -limit[b]), limit[b])
        _frame_push(beta, share, size, normal, w_ptr, w_idx, w_val, first)
        for v in range(targets.shape[0]):
            for k in range(3):
                x[targets[v], k] += first[slots[v], k]
        _centroid_rows(x, n_points, members, starts, weights)  # of the moved rows
        _frame_faces(x, triangles, labels, g0, g0, moved, moved_sums)
        for b in range(n_bones):
            r = rest_volume[b] - sums[b] - moved_sums[b + n_bones]
            residual[b] = r if active[b] else 0.0
        delta = np.linalg.solve(jac, residual)
        for b in range(n_bones):
            if np.isfinite(delta[b]):
                beta[b] += delta[b]
            beta[b] = min(max(beta[b], -limit[b]), limit[b])
        scale[:] = 1.0
        for t in range(g0, n_tris):
            kept = (face[t, 0] * moved[t, 0] + face[t, 1] * moved[t, 1]
                    + face[t, 2] * moved[t, 2])
            kept /= max(face[t, 0] ** 2 + face[t, 1] ** 2 + face[t, 2] ** 2, 1e-30) * keep
            if kept < 1.0:
                factor = max(kept, 1e-6)
                for c in range(3):
                    scale[guard_corners[t - g0, c]] *= factor
        _frame_push(beta, share, size, normal, w_ptr, w_idx, w_val, final)
        for v in range(targets.shape[0]):
            s = slots[v]
            for k in range(3):
                points[targets[v], k, f] += final[s, k] * scale[s]
