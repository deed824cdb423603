"""Ray / triangle-mesh intersection (Moller-Trumbore), vectorised over rays and triangles.

Used to place the palm's interpolation points on the skin (section 3.1) and to measure the
palm's thickness. Brute force in chunks of rays: the callers cast tens to a few thousand rays.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EPS = 1e-12
PAIRS_PER_CHUNK = 1_000_000
"""Ray-triangle pairs tested at once (bounds the temporary arrays to ~100 MB)."""


@dataclass
class RayHits:
    """First hit of each ray: distance ``t`` (inf where none), triangle index (-1 where none)
    and barycentric coordinates (w0, w1, w2) of the hit on that triangle."""

    t: np.ndarray
    triangle: np.ndarray
    barycentric: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.triangle >= 0


def first_hits(origins: np.ndarray, directions: np.ndarray, vertices: np.ndarray,
               triangles: np.ndarray, exiting_only: bool = False,
               t_min: float = 0.0) -> RayHits:
    """First intersection of each ray o + t d (t > t_min) with the mesh.

    ``exiting_only`` keeps only triangles the ray leaves the mesh through (their outward
    normal, from the winding, points along d): a ray cast from inside a closed mesh then
    finds the skin above it and ignores geometry it would enter first.
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    p0, p1, p2 = (vertices[triangles[:, i]] for i in range(3))
    e1, e2 = p1 - p0, p2 - p0
    normal = np.cross(e1, e2)
    n_rays = len(o)
    chunk = max(1, PAIRS_PER_CHUNK // max(len(triangles), 1))
    best_t = np.full(n_rays, np.inf)
    best_tri = np.full(n_rays, -1, dtype=np.int64)
    best_bary = np.zeros((n_rays, 3))
    for s in range(0, n_rays, chunk):
        oo, dd = o[s:s + chunk, None, :], d[s:s + chunk, None, :]
        pvec = np.cross(dd, e2[None])
        det = np.einsum("rtc,tc->rt", pvec, e1)
        ok = np.abs(det) > EPS
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tvec = oo - p0[None]
        u = np.einsum("rtc,rtc->rt", tvec, pvec) * inv
        qvec = np.cross(tvec, e1[None])
        v = np.einsum("rtc,rtc->rt", dd, qvec) * inv
        t = np.einsum("rtc,tc->rt", qvec, e2) * inv
        ok &= (u >= 0) & (v >= 0) & (u + v <= 1) & (t > t_min)
        if exiting_only:
            ok &= np.einsum("rc,tc->rt", d[s:s + chunk], normal) > 0
        t = np.where(ok, t, np.inf)
        j = np.argmin(t, axis=1)
        rows = np.arange(len(j))
        tj = t[rows, j]
        found = np.isfinite(tj)
        best_t[s:s + chunk] = tj
        best_tri[s:s + chunk] = np.where(found, j, -1)
        uj, vj = u[rows, j], v[rows, j]
        best_bary[s:s + chunk] = np.where(found[:, None],
                                          np.stack([1 - uj - vj, uj, vj], axis=1), 0.0)
    return RayHits(best_t, best_tri, best_bary)


def pair_hits(origins: np.ndarray, directions: np.ndarray, vertices: np.ndarray,
              triangles: np.ndarray, ray: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance t > 0 along ray ``ray[i]`` to triangle ``tri[i]`` for each listed pair (inf
    where it misses): Moller-Trumbore as :func:`first_hits`, over chosen pairs only, for
    callers that have culled the pairs a ray can hit (see :mod:`usdhand.rig.fit`)."""
    o, d = np.asarray(origins, np.float64)[ray], np.asarray(directions, np.float64)[ray]
    p0, p1, p2 = (vertices[triangles[tri, i]] for i in range(3))
    e1, e2 = p1 - p0, p2 - p0
    pvec = np.cross(d, e2)
    det = np.einsum("pc,pc->p", pvec, e1)
    ok = np.abs(det) > EPS
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = o - p0
    u = np.einsum("pc,pc->p", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = np.einsum("pc,pc->p", d, qvec) * inv
    t = np.einsum("pc,pc->p", qvec, e2) * inv
    ok &= (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return np.where(ok, t, np.inf)


PARITY_DIRECTIONS = np.array([[0.5773, 0.5774, 0.5775], [-0.8017, 0.2672, 0.5345],
                              [0.1543, -0.6172, -0.7715]])
"""Three ray directions for :func:`inside_mesh`, off the axes so rays rarely graze edges."""


def inside_mesh(queries: np.ndarray, vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(Q,) bool: each point inside the closed mesh, by the parity of the crossings of rays
    cast from it (the majority of three directions, so a ray through an edge or a small hole
    does not decide alone)."""
    q = np.asarray(queries, dtype=np.float64)
    tri = np.asarray(triangles)
    votes = np.zeros(len(q), dtype=np.int64)
    ray, face = (a.ravel() for a in np.meshgrid(np.arange(len(q)), np.arange(len(tri)),
                                                indexing="ij"))
    for d in PARITY_DIRECTIONS:
        dirs = np.broadcast_to(d / np.linalg.norm(d), q.shape)
        crossings = np.zeros(len(q), dtype=np.int64)
        for s in range(0, len(ray), PAIRS_PER_CHUNK):
            r, t = ray[s:s + PAIRS_PER_CHUNK], face[s:s + PAIRS_PER_CHUNK]
            hit = np.isfinite(pair_hits(q, dirs, vertices, tri, r, t))
            crossings += np.bincount(r[hit], minlength=len(q))
        votes += crossings % 2
    return votes >= 2
