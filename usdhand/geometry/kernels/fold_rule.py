"""The fold rule at the joint planes (paper section 2.5, with a smooth clamp): the numpy and
numba bodies behind :func:`fold` (the pairs are built by
:class:`usdhand.geometry.joint_planes.JointPlanes`).

Every (vertex, plane) pair has a signed depth u past its plane (u > 0: on the wrong side);
:func:`fold_clamp` maps it to a depth that never reaches the plane, and the vertex moves by
the change, times the pair's gate, along the plane's normal. All depths are taken before any
pair moves; the moves of a vertex's pairs are summed.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from usdhand.geometry.kernels.backend import available, jit


def fold_clamp(u: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """The depth past a joint plane after the fold rule: u for u <= -eps, else
    -eps exp(-(u + eps) / eps), which is C1 at -eps, increasing, and < 0 for every u.

    ``u`` is the signed distance to the wrong side (> 0: past the plane), ``eps`` > 0 the
    width of the band over which the projection blends in (broadcast with ``u``)."""
    inside = u > -eps
    safe = np.where(inside, u, -eps)
    return np.where(inside, -eps * np.exp(-(safe + eps) / eps), u)


class FoldPairs(NamedTuple):
    """The (vertex, plane) pairs in the batch's dtype: each pair's mesh ``vertex`` (P,) and
    ``plane`` (P,); the vertices they move, ``moved`` (M,), and the (M, P) ``scatter`` that
    sums the pairs' moves onto them; per pair as (P, 1) columns its ``side`` (+1: it belongs
    on the plane's distal side, -1: proximal), band ``eps``, ``gate`` and ``allow`` (the
    depth it keeps)."""

    vertex: np.ndarray
    plane: np.ndarray
    moved: np.ndarray
    scatter: sp.csr_matrix
    side: np.ndarray
    eps: np.ndarray
    gate: np.ndarray
    allow: np.ndarray


def fold(points: np.ndarray, origins: np.ndarray, normals: np.ndarray,
         pairs: FoldPairs) -> None:
    """Apply the fold rule to frames-last ``points`` (N, 3, F) in place, for planes through
    ``origins`` (J, 3, F) with unit distal ``normals`` (J, 3, F): the compiled body when the
    kernels run (:mod:`.backend`), else the numpy one."""
    if available():
        numba_body(points, origins, normals, pairs.vertex, pairs.plane, pairs.side[:, 0],
                   pairs.gate[:, 0], pairs.eps[:, 0], pairs.allow[:, 0])
    else:
        numpy_body(points, origins, normals, pairs)


def depths(points: np.ndarray, origins: np.ndarray, normals: np.ndarray,
           pairs: FoldPairs) -> np.ndarray:
    """Signed depth u (P, F) of every pair past its plane (> 0: on the wrong side)
    (arguments as for :func:`fold`)."""
    level = np.einsum("jcf,jcf->jf", origins, normals)  # each plane's offset n . o
    along = np.einsum("pcf,pcf->pf", points[pairs.vertex], normals[pairs.plane])
    return -pairs.side * (along - level[pairs.plane])


def numpy_body(points: np.ndarray, origins: np.ndarray, normals: np.ndarray,
               pairs: FoldPairs) -> None:
    """:func:`fold` in numpy: only pairs within their band in some frame of the batch are
    moved (the rest move by exactly 0), their moves summed by one sparse product."""
    u = depths(points, origins, normals, pairs) - pairs.allow
    active = np.nonzero(np.any(u > -pairs.eps, axis=1))[0]
    if not len(active):
        return
    u = u[active]
    du = (fold_clamp(u, pairs.eps[active]) - u) * pairs.gate[active]
    # u changes by du along -side n
    pair_moves = (-pairs.side[active] * du)[:, None, :] * normals[pairs.plane[active]]
    f = points.shape[2]
    moves = pairs.scatter[:, active] @ pair_moves.reshape(len(active), 3 * f)
    points[pairs.moved] += np.asarray(moves).reshape(len(pairs.moved), 3, f)


@jit(cache=True, nogil=True)
def numba_body(points, origins, normals, vertex, plane, side, gate, eps, allow
               ):  # pragma: no cover - compiled
    """:func:`fold` pair by pair: every pair's depth through :func:`fold_clamp`, all depths
    taken before any pair moves (as the numpy body does), then the moves summed per vertex."""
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
