"""One level of the volume stage's fold regions (:mod:`usdhand.deformers.volume`, beyond the
paper; Hyun et al. 2005 keep a limb's volume with a volume integral of its sweep): the numpy
and numba bodies behind :func:`widen`.

Per frame and per joint of the level: each (joint, vertex) pair's move
m = g (l r_y y + h(r_x) x) in the joint plane (r the vertex's offset from its sweep axis, x and
y the joint frame's palmar and lateral axes, g the gate, l the lateral share, h the palmar
ramp r_x smoothstep(r_x / ramp)); the region's gate-weighted cone volume
6 V(beta) = sum_t w_t det(a - c, b - c, d - c) of the points p + beta m about the joint centre
c, a cubic in beta; its root V(beta) = V_rest by Newton steps from 0 within the level's
limits; then every pair moves by beta m, the moves of a vertex summed.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from usdhand.geometry.falloff import smoothstep
from usdhand.geometry.kernels.backend import available, jit

NEWTON_STEPS = 6
EDGE_BLOCK = 8192
"""Edges per block of the numpy cone sums (bounded temporaries at any mesh size)."""


class Level(NamedTuple):
    """A level's fold regions (the joints at one place along the digits), fixed at rig load.

    ``ids`` (J,) the level's joints among all fold joints; per (joint, vertex) pair, joint by
    joint: ``vertex`` (Q,), ``joint`` (Q,) (0..J-1), ``gate`` (Q,) and ``ramp`` (Q,) (the
    palmar ramp's width); per triangle touching a region: ``corners`` (3, T) as pair indices,
    ``tri_joint`` (T,) and ``tri_weight`` (T,) (its gate); ``rest_terms`` (J, 1) 6 V_rest per
    joint; ``moved`` the vertices the pairs move; ``bounds`` (J + 1,) each joint's pairs
    ``bounds[j]:bounds[j + 1]``; ``lateral`` the lateral widening's share and ``limits`` the
    bounds of beta. ``typed`` holds each body's arrays per dtype, built on first use.
    """

    ids: np.ndarray
    vertex: np.ndarray
    joint: np.ndarray
    gate: np.ndarray
    ramp: np.ndarray
    corners: np.ndarray
    tri_joint: np.ndarray
    tri_weight: np.ndarray
    rest_terms: np.ndarray
    moved: np.ndarray
    bounds: np.ndarray
    lateral: float
    limits: tuple[float, float]
    typed: dict


class LevelBatch(NamedTuple):
    """A batch's inputs: frames-last ``points`` (N, 3, F), widened in place; the posed sweep
    axis points ``axis`` (M, 3, F) and each pair's row in it, ``axis_row`` (Q,); the fold
    joints' posed ``origins`` (Jall, 3, F) and ``frames`` (Jall, 3, 3, F)."""

    points: np.ndarray
    axis: np.ndarray
    axis_row: np.ndarray
    origins: np.ndarray
    frames: np.ndarray


class NumbaArrays(NamedTuple):
    """The compiled body's per-dtype arrays: ``gate``, ``ramp``, the C-contiguous
    ``corners`` (T, 3) and ``tri_weight``."""

    gate: np.ndarray
    ramp: np.ndarray
    corners: np.ndarray
    tri_weight: np.ndarray


class NumpyArrays(NamedTuple):
    """The numpy body's per-dtype arrays: the per-vertex ``scatter`` (M, Q) of the pairs'
    moves, the ``gate`` and ``ramp`` columns (Q, 1), and :func:`edges`' three."""

    scatter: sp.csr_matrix
    gate: np.ndarray
    ramp: np.ndarray
    ends: np.ndarray
    blocks: list
    joint_sums: sp.csr_matrix


def widen(batch: LevelBatch, level: Level) -> None:
    """Widen the level's regions of ``batch.points`` in place so that each keeps its rest
    volume: the compiled body when the kernels run (:mod:`.backend`), else the
    numpy one."""
    if not available():
        numpy_body(batch, level)
        return
    dt = batch.points.dtype
    gate, ramp, corners, tri_weight = numba_arrays(level, dt)
    numba_body(batch.points, batch.axis, batch.axis_row, level.vertex, level.joint, level.ids,
               batch.origins.astype(dt), batch.frames.astype(dt), gate, ramp, level.lateral,
               corners, level.tri_joint, tri_weight, level.rest_terms[:, 0], *level.limits,
               NEWTON_STEPS)


def numba_arrays(level: Level, dtype) -> NumbaArrays:
    """The compiled body's arrays in ``dtype`` (cached in ``level.typed``)."""
    key = (np.dtype(dtype), "numba")
    if key not in level.typed:
        level.typed[key] = NumbaArrays(level.gate.astype(dtype), level.ramp.astype(dtype),
                                       np.ascontiguousarray(level.corners.T),
                                       level.tri_weight.astype(dtype))
    return level.typed[key]


def numpy_arrays(level: Level, dtype) -> NumpyArrays:
    """The numpy body's arrays in ``dtype`` (cached in ``level.typed``)."""
    key = (np.dtype(dtype), "numpy")
    if key not in level.typed:
        n_pairs = len(level.vertex)
        row = np.searchsorted(level.moved, level.vertex)
        scatter = sp.csr_matrix((np.ones(n_pairs), (row, np.arange(n_pairs))),
                                shape=(len(level.moved), n_pairs))
        level.typed[key] = NumpyArrays(scatter.astype(dtype), level.gate[:, None].astype(dtype),
                                       level.ramp[:, None].astype(dtype), *edges(level, dtype))
    return level.typed[key]


def edges(level: Level, dtype) -> tuple:
    """The regions' edges as pairs of pair indices (2, E), i < j; the cone sums as sparse
    (Q, E) blocks of :data:`EDGE_BLOCK` edges (entry +-w_t where pair v is the corner of
    triangle t opposite the edge, the sign the edge's orientation in t); the per-joint
    sum over the pairs (J, Q)."""
    n_pairs, c = len(level.vertex), level.corners
    at = c.ravel()  # corner slot (k, t): the pair at corner k of t, opposite (tail, head)
    tail, head = np.roll(c, -1, axis=0).ravel(), np.roll(c, -2, axis=0).ravel()
    lo, hi = np.minimum(tail, head), np.maximum(tail, head)
    unique, edge_of = np.unique(lo.astype(np.int64) * n_pairs + hi, return_inverse=True)
    weight = np.tile(level.tri_weight, 3) * np.where(tail < head, 1.0, -1.0)
    cones = sp.csr_matrix((weight, (at, edge_of.ravel())),
                          shape=(n_pairs, len(unique))).astype(dtype).tocsc()
    blocks = [cones[:, start:start + EDGE_BLOCK].tocsr()
              for start in range(0, len(unique), EDGE_BLOCK)]
    joints = sp.csr_matrix((np.ones(n_pairs), (level.joint, np.arange(n_pairs))),
                           shape=(len(level.ids), n_pairs)).astype(dtype)
    return np.stack([unique // n_pairs, unique % n_pairs]), blocks, joints


def _cross(b, c) -> tuple:
    """Cross products of vectors given as their three component arrays."""
    return (b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2], b[0] * c[1] - b[1] * c[0])


def _dot(a, b) -> np.ndarray:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def solve_cubic(coef: np.ndarray, target: np.ndarray, bounds: tuple[float, float]
                ) -> np.ndarray:
    """beta with coef[0] + coef[1] beta + coef[2] beta^2 + coef[3] beta^3 = target (each
    coefficient and the target broadcast to beta's shape), by :data:`NEWTON_STEPS` Newton
    steps from 0, kept within ``bounds``."""
    beta = np.zeros(coef.shape[1:])
    for _ in range(NEWTON_STEPS):
        f = coef[0] + beta * (coef[1] + beta * (coef[2] + beta * coef[3])) - target
        df = coef[1] + beta * (2 * coef[2] + 3 * beta * coef[3])
        step = np.divide(f, df, out=np.zeros_like(f), where=np.abs(df) > 1e-30)
        beta = np.clip(beta - step, *bounds)
    return beta


def numpy_body(batch: LevelBatch, level: Level) -> None:
    """:func:`widen` in numpy.

    The cone volumes are summed in each joint's frame (x, y, z = x cross y): the moves lie in
    the joint plane (x, y), so with corners A = (a_xy + beta m_a, a_z) the determinant is sum
    over the corners (cyclic) of a_z cross2(B_xy, C_xy), quadratic in beta (the cubic term is
    0), and cross2 of an edge's two ends is computed once per edge and summed onto the
    opposite corners by one sparse product per block of edges (a triangle's three edges are
    shared with its neighbours). Every array is one contiguous (pairs or edges, F) plane per
    component, each joint's axes repeated onto its pairs, so every operation is one flat loop
    over pairs x frames."""
    out, origins, frames = batch.points, batch.origins, batch.frames
    scatter, gate, ramp, ends, blocks, joint_sums = numpy_arrays(level, out.dtype)
    dt = out.dtype
    counts = np.diff(level.bounds)
    axes = frames[level.ids].astype(dt)  # the joints' frames (J, 3, 3, F): x, y columns
    x, y = axes[:, :, 0].transpose(1, 0, 2), axes[:, :, 1].transpose(1, 0, 2)  # (3, J, F)
    z = _cross(x, y)
    centre = origins[level.ids].astype(dt).transpose(1, 0, 2)  # (3, J, F)

    def per_pair(values: np.ndarray) -> np.ndarray:
        """A joint's row (J, F) repeated onto each of its pairs (Q, F)."""
        return np.repeat(values, counts, axis=0)

    xq, yq, zq = ([per_pair(v[k]) for k in range(3)] for v in (x, y, z))
    h = [out[level.vertex, k] for k in range(3)]  # the pairs' points, (Q, F) per component
    a = [batch.axis[batch.axis_row, k] for k in range(3)]  # their sweep axis points
    hx, hy = _dot(h, xq), _dot(h, yq)
    rx, ry = hx - _dot(a, xq), hy - _dot(a, yq)
    palmar = rx * smoothstep(rx / ramp)
    lateral = level.lateral * ry
    comps = (hx - per_pair(_dot(centre, x)), hy - per_pair(_dot(centre, y)),
             gate * palmar, gate * lateral)  # p's x and y, the move's x and y
    pz = _dot(h, zq) - per_pair(_dot(centre, z))
    corner = [np.zeros_like(pz) for _ in range(3)]
    for k, cones in enumerate(blocks):
        sl = slice(k * EDGE_BLOCK, k * EDGE_BLOCK + cones.shape[1])
        p, q = ([np.take(v, ends[end, sl], axis=0) for v in comps] for end in (0, 1))
        corner[0] += cones @ (p[0] * q[1] - p[1] * q[0])  # cross2 of the points
        corner[1] += cones @ (p[2] * q[1] - p[3] * q[0] + p[0] * q[3] - p[1] * q[2])
        corner[2] += cones @ (p[2] * q[3] - p[3] * q[2])  # cross2 of the moves
    coef = np.zeros((4, len(level.ids), out.shape[2]))  # the cubic's: 0 (moves in-plane)
    for k in range(3):
        coef[k] = joint_sums @ (corner[k] * pz)
    beta = per_pair(solve_cubic(coef, level.rest_terms, level.limits).astype(dt))
    for k in range(3):
        move = gate * (lateral * yq[k] + palmar * xq[k])
        move *= beta
        out[level.moved, k] += scatter @ move


@jit(cache=True, nogil=True, fastmath=True)
def numba_body(points, axis, axis_row, vertex, joint, ids, origins, frames, gate, ramp,
               lateral, corners, tri_joint, tri_weight, target, lo, hi, steps
               ):  # pragma: no cover - compiled
    """:func:`widen` pair by pair and triangle by triangle, the cone sums in float64:
    ``points`` (N, 3, F), ``axis`` (M, 3, F), ``axis_row``, ``vertex``, ``joint`` (Q,),
    ``ids`` (J,), ``origins`` (Jall, 3, F), ``frames`` (Jall, 3, 3, F), ``gate``, ``ramp``
    (Q,), ``lateral``, ``corners`` (T, 3) into the pairs, ``tri_joint``, ``tri_weight`` (T,),
    ``target`` (J,) 6 V_rest, the limits ``lo`` and ``hi`` of beta and Newton's ``steps``."""
    pairs = vertex.shape[0]
    n_frames = points.shape[2]
    # constants in the points' precision: float64 literals would widen the float32 loop
    real = points.dtype.type
    zero, one, two, three, lat = real(0.0), real(1.0), real(2.0), real(3.0), real(lateral)
    move = np.empty((pairs, 3, n_frames), dtype=points.dtype)
    rel = np.empty((pairs, 3, n_frames), dtype=points.dtype)  # offsets from the joint
    for q in range(pairs):
        v, a, j = vertex[q], axis_row[q], ids[joint[q]]
        g, ramp_q = gate[q], ramp[q]
        for f in range(n_frames):
            r0 = points[v, 0, f] - axis[a, 0, f]
            r1 = points[v, 1, f] - axis[a, 1, f]
            r2 = points[v, 2, f] - axis[a, 2, f]
            rx = r0 * frames[j, 0, 0, f] + r1 * frames[j, 1, 0, f] + r2 * frames[j, 2, 0, f]
            ry = r0 * frames[j, 0, 1, f] + r1 * frames[j, 1, 1, f] + r2 * frames[j, 2, 1, f]
            s = min(max(rx / ramp_q, zero), one)
            cy = g * lat * ry
            cx = g * rx * (s * s * (three - two * s))
            for k in range(3):
                move[q, k, f] = cy * frames[j, k, 1, f] + cx * frames[j, k, 0, f]
                rel[q, k, f] = points[v, k, f] - origins[j, k, f]
    n_joints = ids.shape[0]
    coef = np.zeros((4, n_joints, n_frames))
    part = np.zeros((4, n_frames), dtype=points.dtype)  # one joint's run of triangles
    for t in range(corners.shape[0]):
        jl, w = tri_joint[t], tri_weight[t]
        qa, qb, qc = corners[t, 0], corners[t, 1], corners[t, 2]
        for f in range(n_frames):
            a0, a1, a2 = rel[qa, 0, f], rel[qa, 1, f], rel[qa, 2, f]
            b0, b1, b2 = rel[qb, 0, f], rel[qb, 1, f], rel[qb, 2, f]
            c0, c1, c2 = rel[qc, 0, f], rel[qc, 1, f], rel[qc, 2, f]
            da0, da1, da2 = move[qa, 0, f], move[qa, 1, f], move[qa, 2, f]
            db0, db1, db2 = move[qb, 0, f], move[qb, 1, f], move[qb, 2, f]
            dc0, dc1, dc2 = move[qc, 0, f], move[qc, 1, f], move[qc, 2, f]
            # b x c, db x dc, and db x c + b x dc
            bc0, bc1, bc2 = b1 * c2 - b2 * c1, b2 * c0 - b0 * c2, b0 * c1 - b1 * c0
            dd0, dd1, dd2 = db1 * dc2 - db2 * dc1, db2 * dc0 - db0 * dc2, db0 * dc1 - db1 * dc0
            m0 = db1 * c2 - db2 * c1 + b1 * dc2 - b2 * dc1
            m1 = db2 * c0 - db0 * c2 + b2 * dc0 - b0 * dc2
            m2 = db0 * c1 - db1 * c0 + b0 * dc1 - b1 * dc0
            part[0, f] += w * (a0 * bc0 + a1 * bc1 + a2 * bc2)
            part[1, f] += w * (da0 * bc0 + da1 * bc1 + da2 * bc2 + a0 * m0 + a1 * m1 + a2 * m2)
            part[2, f] += w * (da0 * m0 + da1 * m1 + da2 * m2 + a0 * dd0 + a1 * dd1 + a2 * dd2)
            part[3, f] += w * (da0 * dd0 + da1 * dd1 + da2 * dd2)
        if t + 1 == corners.shape[0] or tri_joint[t + 1] != jl:  # the joint's run ends
            for k in range(4):
                for f in range(n_frames):
                    coef[k, jl, f] += part[k, f]
                    part[k, f] = 0.0
    beta = np.zeros((n_joints, n_frames), dtype=points.dtype)
    for jl in range(n_joints):
        for f in range(n_frames):
            b = 0.0
            for _ in range(steps):
                val = coef[0, jl, f] + b * (coef[1, jl, f] + b * (
                    coef[2, jl, f] + b * coef[3, jl, f])) - target[jl]
                slope = coef[1, jl, f] + b * (2.0 * coef[2, jl, f] + 3.0 * b * coef[3, jl, f])
                if abs(slope) > 1e-30:
                    b = min(max(b - val / slope, lo), hi)
            beta[jl, f] = b
    for q in range(pairs):
        v, jl = vertex[q], joint[q]
        for f in range(n_frames):
            for k in range(3):
                points[v, k, f] += beta[jl, f] * move[q, k, f]
