"""Optional compiled kernels (numba), each with a numpy twin that gives the same results.

The kernels: vertex normals (:class:`~usdhand.geometry.mesh.VertexNormals`), the fold rule
(:meth:`~usdhand.geometry.joint_planes.JointPlanes.apply`), one level of the volume stage
(:class:`usdhand.deformers.volume._Level`), the sweeps' sampled orientations
(:meth:`~usdhand.geometry.sweep.SweepSamples.motions`), the sparse-dense product of the
sweep blends (:func:`sparse_dense`) and the per-batch posing of the skeleton and the sweep
keys (:func:`pose_module`). numba is an optional extra
(``pip install 'usdhand[fast]'``). A fresh process pays ~1 s to import numba and load the
cached kernels (measured: ``usdhand bake`` of the 7,500-vertex fist, 120 frames, 1.6-1.9 s
with numpy and 2.6-3.0 s with numba), which a bake repays from about 3 million vertex-frames
on (it saves 0.3-0.4 us per vertex-frame). So ``USDHAND_NUMBA=1`` turns the kernels on,
``USDHAND_NUMBA=0`` off, and without the variable they run only inside :func:`preferred`
(a bake of :data:`AUTO_WORK` vertex-frames or more). :func:`backend` says which one runs.
"""
from __future__ import annotations

import contextlib
import importlib.util
import os
from collections.abc import Callable, Iterator
from functools import cache

import numpy as np

AUTO_WORK = 4_000_000
"""Vertex-frames from which a bake uses the installed kernels without being asked (e.g. 533
frames of 7,500 vertices, 133 of 30,000)."""
_preferred = False


@cache
def installed() -> bool:
    """Whether numba can be imported."""
    return importlib.util.find_spec("numba") is not None


def available() -> bool:
    """Whether the numba kernels run: installed, and ``USDHAND_NUMBA=1`` (or the variable
    unset inside :func:`preferred`)."""
    asked = os.environ.get("USDHAND_NUMBA", "")
    wanted = _preferred if asked == "" else asked != "0"
    return wanted and installed()


@contextlib.contextmanager
def preferred(yes: bool = True) -> Iterator[None]:
    """Within the block, run the kernels when installed unless ``USDHAND_NUMBA`` says
    otherwise (a forked child started inside inherits it)."""
    global _preferred
    before, _preferred = _preferred, bool(yes)
    try:
        yield
    finally:
        _preferred = before


def backend() -> str:
    """``"numba"`` when the compiled kernels run, else ``"numpy"``."""
    return "numba" if available() else "numpy"


def preload() -> None:
    """Import numba now when the kernels run (a bake calls this before it forks its
    deforming children, which then share the import instead of each paying it: about
    0.45 s of CPU per process here); nothing otherwise."""
    if available():
        import numba  # noqa: F401


@cache
def pose_module():
    """The compiled posing, :mod:`usdhand.geometry.pose_kernels` (imported on first use:
    it imports numba)."""
    from usdhand.geometry import pose_kernels

    return pose_kernels


def sparse_dense(operator, x: np.ndarray, block: int = 1) -> np.ndarray:
    """``operator @ x`` for a CSR matrix (M, K) and a dense (K, C) of its dtype: the compiled
    loop when the kernels run, else scipy's product. ``block=8`` says that every row's
    stored entries come in groups of 8 (the sweep blend's (point, sweep) pairs): a group is
    summed before it is added to the output row (measured at 7,500 vertices, 16 frames,
    float32: scipy 0.082 ms per frame, the plain loop 0.077, the grouped one 0.050)."""
    if not available():
        return operator @ x
    if block not in (1, 8):
        raise ValueError(f"sparse_dense: block must be 1 or 8, not {block}")
    out = np.empty((operator.shape[0], x.shape[1]), dtype=np.result_type(operator.dtype, x))
    kernel = sparse_dense_kernel() if block == 1 else sparse_dense8_kernel()
    kernel(operator.indptr, operator.indices, operator.data, np.ascontiguousarray(x), out)
    return out


@cache
def sparse_dense_kernel() -> Callable[..., None]:
    """The compiled CSR x dense product of :func:`sparse_dense`:
    ``kernel(indptr, indices, data, x (K, C), out (M, C))``."""
    from numba import njit

    @njit(cache=True, nogil=True, fastmath=True)
    def kernel(indptr, indices, data, x, out):  # pragma: no cover - compiled
        cols = x.shape[1]
        for i in range(indptr.shape[0] - 1):
            row = out[i]
            row[:] = 0
            for k in range(indptr[i], indptr[i + 1]):
                v, xr = data[k], x[indices[k]]
                for j in range(cols):
                    row[j] += v * xr[j]

    return kernel


@cache
def sparse_dense8_kernel() -> Callable[..., None]:
    """:func:`sparse_dense_kernel` for rows whose entries come in groups of 8."""
    from numba import njit

    @njit(cache=True, nogil=True, fastmath=True)
    def kernel(indptr, indices, data, x, out):  # pragma: no cover - compiled
        cols = x.shape[1]
        for i in range(indptr.shape[0] - 1):
            row = out[i]
            row[:] = 0
            for g in range(indptr[i], indptr[i + 1], 8):
                v0, v1, v2, v3 = data[g], data[g + 1], data[g + 2], data[g + 3]
                v4, v5, v6, v7 = data[g + 4], data[g + 5], data[g + 6], data[g + 7]
                x0, x1, x2, x3 = x[indices[g]], x[indices[g + 1]], x[indices[g + 2]], x[
                    indices[g + 3]]
                x4, x5, x6, x7 = x[indices[g + 4]], x[indices[g + 5]], x[indices[g + 6]], x[
                    indices[g + 7]]
                for j in range(cols):
                    row[j] += (v0 * x0[j] + v1 * x1[j] + v2 * x2[j] + v3 * x3[j]
                               + v4 * x4[j] + v5 * x5[j] + v6 * x6[j] + v7 * x7[j])

    return kernel


@cache
def vertex_normals_kernel() -> Callable[[np.ndarray, np.ndarray, np.ndarray, int], np.ndarray]:
    """The compiled vertex-normal loop (compiled once, cached on disk by numba).

    ``kernel(points (N, 3, F), triangles (T, 3), group (N,), n_groups)`` -> unit normals
    (F, N, 3): face cross products summed per ``group`` (welded vertex), normalised per
    vertex; the same sums as :meth:`usdhand.geometry.mesh.VertexNormals.numpy`. The sums
    run over whole rows of frames (3x faster at 30,000 vertices than frame by frame); the
    result has one frame per row, as USD stores it.
    """
    from numba import njit

    @njit(cache=True, nogil=True, fastmath=True)
    def kernel(points, triangles, group, n_groups):  # pragma: no cover - compiled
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

    return kernel


@cache
def fold_planes_kernel() -> Callable[..., None]:
    """The compiled fold rule of :meth:`usdhand.geometry.joint_planes.JointPlanes.apply`.

    ``kernel(points (N, 3, F), origins (J, 3, F), normals (J, 3, F), vertex, plane, side,
    gate, eps, allow)`` moves ``points`` in place: every (vertex, plane) pair's depth past its
    plane goes through :func:`~usdhand.geometry.joint_planes.fold_clamp`, all depths taken
    before any pair moves (as the numpy twin does), then the moves are summed per vertex.
    """
    from numba import njit

    @njit(cache=True, nogil=True)
    def kernel(points, origins, normals, vertex, plane, side, gate, eps, allow
               ):  # pragma: no cover - compiled
        n_planes, _, frames = origins.shape
        level = np.empty((n_planes, frames), dtype=points.dtype)
        for j in range(n_planes):
            for f in range(frames):
                level[j, f] = (origins[j, 0, f] * normals[j, 0, f]
                               + origins[j, 1, f] * normals[j, 1, f]
                               + origins[j, 2, f] * normals[j, 2, f])
        pairs = vertex.shape[0]
        shift = np.zeros((pairs, frames), dtype=points.dtype)  # -side du, along the normal
        for p in range(pairs):
            v, j, s, e = vertex[p], plane[p], side[p], eps[p]
            for f in range(frames):
                along = (points[v, 0, f] * normals[j, 0, f] + points[v, 1, f] * normals[j, 1, f]
                         + points[v, 2, f] * normals[j, 2, f])
                u = -s * (along - level[j, f]) - allow[p]
                if u > -e:
                    shift[p, f] = -s * gate[p] * (-e * np.exp(-(u + e) / e) - u)
        for p in range(pairs):
            v, j = vertex[p], plane[p]
            for f in range(frames):
                d = shift[p, f]
                if d != 0.0:
                    for k in range(3):
                        points[v, k, f] += d * normals[j, k, f]

    return kernel


@cache
def volume_level_kernel() -> Callable[..., None]:
    """The compiled widening of one level of fold regions (:class:`usdhand.deformers.volume.
    _Level`): per (joint, vertex) pair its move, per triangle the cubic's coefficients of
    the gate-weighted cone volumes, per joint and frame Newton's root, then the moves scaled
    by it and summed onto ``points`` (N, 3, F) in place. The same steps as the numpy twin,
    with the cone sums in float64.

    ``kernel(points, axis (M, 3, F), axis_row (Q,), vertex (Q,), joint (Q,), ids (J,),
    origins (Jall, 3, F), frames (Jall, 3, 3, F), gate (Q,), ramp (Q,), lateral, corners
    (T, 3) into the pairs, tri_joint (T,), tri_weight (T,), target (J,), lo, hi, steps)``.
    """
    from numba import njit

    @njit(cache=True, nogil=True, fastmath=True)
    def kernel(points, axis, axis_row, vertex, joint, ids, origins, frames, gate, ramp,
               lateral, corners, tri_joint, tri_weight, target, lo, hi, steps
               ):  # pragma: no cover - compiled
        pairs = vertex.shape[0]
        n_frames = points.shape[2]
        # constants in the points' precision: float64 literals would widen the float32 loop
        # (measured 10% slower)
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

    return kernel


@cache
def sample_rotations_kernel() -> Callable[..., None]:
    """The compiled orientation samples of :meth:`usdhand.geometry.sweep.SweepSamples.motions`:
    R(u_q) = R_a + sin(phi) R_a [n]x + (1 - cos(phi)) R_a [n]x^2 with phi = s_q |w|, from
    the Rodrigues basis of each key pair (:func:`~usdhand.geometry.sweep.slerp_basis`).

    ``kernel(left, a1, a2 (F, P, 3, 3), angle (F, P), pair (Q,), fraction (Q,), out
    (Q, 4, 3, F))`` fills ``out[:, :3]`` (column c of R(u_q) in frame f at [q, c, :, f]).
    """
    from numba import njit

    @njit(cache=True, nogil=True, fastmath=True)
    def kernel(left, a1, a2, angle, pair, fraction, out):  # pragma: no cover - compiled
        frames = angle.shape[0]
        for q in range(pair.shape[0]):
            p, s = pair[q], fraction[q]
            for f in range(frames):
                phi = angle[f, p] * s
                sin, vers = np.sin(phi), 1.0 - np.cos(phi)
                for c in range(3):
                    for i in range(3):
                        out[q, c, i, f] = (left[f, p, i, c] + sin * a1[f, p, i, c]
                                           + vers * a2[f, p, i, c])

    return kernel
