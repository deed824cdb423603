"""Exact triangle-triangle intersection segments of a surface with itself (numpy/scipy only).

The quality report's fold and contact lengths are sums of these segments. Narrow
phase: Möller's interval test (Möller 1997, "A fast triangle-triangle intersection test"),
vectorized over candidate pairs and extended to return the segment itself: each triangle
meets the other's plane in an interval of the line where the two planes meet, and the
triangles intersect in the overlap of the two intervals. Broad phase: a KD-tree on triangle
centroids (bounding spheres), then an axis-aligned bounding-box overlap test.

Limits: pairs that share a vertex are skipped (neighbours always touch), so a fold confined to
the fan of one vertex is not seen; a crossing curve that runs exactly along a mesh edge is
found by both triangles of that edge (counted twice), which posed meshes in general position
do not do.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from usdhand.geometry.mesh import face_normals

PLANE_EPS = 1e-9
"""A vertex within this fraction of the scale (largest triangle extent of the pair) of the
other triangle's plane lies on it (robust touching and edge-in-plane cases)."""


@dataclass
class Intersections:
    """Intersecting triangle pairs of one mesh.

    ``pairs`` (P, 2) triangle indices (i < j), ``segments`` (P, 2, 3) the end points of each
    pair's intersection segment, ``lengths`` (P,) their lengths (> 0), ``coplanar`` how many
    candidate pairs lay in one plane (they can share an area, not a curve, and are left out
    of ``pairs``).
    """

    pairs: np.ndarray
    segments: np.ndarray
    lengths: np.ndarray
    coplanar: int = 0

    @property
    def total(self) -> float:
        """Total length of the intersection curves."""
        return float(self.lengths.sum())

    def __len__(self) -> int:
        return len(self.pairs)


def _interval(tri: np.ndarray, dist: np.ndarray, direction: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where triangles (P, 3, 3) meet the other plane, as an interval of the line of the two
    planes: (s_min, s_max, point at s_min, point at s_max), s = direction . x. ``dist`` (P, 3)
    are the signed vertex distances to the other plane, already snapped to 0 near it.
    Candidates: the crossing point of every edge whose ends lie strictly on opposite sides,
    and every vertex on the plane; a pair with none gets an empty interval (inf, -inf)."""
    pts, ok = [], []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        di, dj = dist[:, i], dist[:, j]
        cross = di * dj < 0
        w = np.where(cross, di / np.where(cross, di - dj, 1.0), 0.0)
        pts.append(tri[:, i] + w[:, None] * (tri[:, j] - tri[:, i]))
        ok.append(cross)
    for i in range(3):
        pts.append(tri[:, i])
        ok.append(dist[:, i] == 0)
    pts = np.stack(pts, axis=1)  # (P, 6, 3)
    ok = np.stack(ok, axis=1)
    s = np.einsum("pkj,pj->pk", pts, direction)
    lo = np.where(ok, s, np.inf).argmin(axis=1)
    hi = np.where(ok, s, -np.inf).argmax(axis=1)
    rows = np.arange(len(s))
    none = ~ok.any(axis=1)
    s_lo = np.where(none, np.inf, s[rows, lo])
    s_hi = np.where(none, -np.inf, s[rows, hi])
    return s_lo, s_hi, pts[rows, lo], pts[rows, hi]


def triangle_pair_segments(a: np.ndarray, b: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersection segments of triangle pairs ``a``, ``b`` (P, 3, 3).

    Returns (segments (P, 2, 3), lengths (P,), coplanar (P,) bool). Pairs that do not meet,
    only touch at a point, are degenerate (zero area) or coplanar have length 0 (coplanar
    pairs share an area, not a curve, and are flagged instead); nothing is NaN.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    p = len(a)
    na = face_normals(a, np.array([[0, 1, 2]]))[:, 0]
    nb = face_normals(b, np.array([[0, 1, 2]]))[:, 0]
    la, lb = np.linalg.norm(na, axis=1), np.linalg.norm(nb, axis=1)
    scale = np.maximum(np.ptp(a, axis=1).max(axis=1), np.ptp(b, axis=1).max(axis=1))
    eps = PLANE_EPS * np.where(scale > 0, scale, 1.0)
    degenerate = (la <= PLANE_EPS * scale ** 2) | (lb <= PLANE_EPS * scale ** 2)
    na = na / np.where(degenerate, 1.0, la)[:, None]
    nb = nb / np.where(degenerate, 1.0, lb)[:, None]
    # signed distances of each triangle's vertices to the other's plane, snapped near 0
    da = np.einsum("pkj,pj->pk", a - b[:, :1], nb)
    db = np.einsum("pkj,pj->pk", b - a[:, :1], na)
    da = np.where(np.abs(da) <= eps[:, None], 0.0, da)
    db = np.where(np.abs(db) <= eps[:, None], 0.0, db)
    coplanar = ~degenerate & np.all(da == 0, axis=1)
    separated = (np.all(da > 0, axis=1) | np.all(da < 0, axis=1)
                 | np.all(db > 0, axis=1) | np.all(db < 0, axis=1))
    line = np.cross(na, nb)
    ll = np.linalg.norm(line, axis=1)
    parallel = ll <= PLANE_EPS
    live = ~(degenerate | coplanar | separated | parallel)
    segments = np.zeros((p, 2, 3))
    lengths = np.zeros(p)
    if live.any():
        d = line[live] / ll[live, None]
        a_lo, a_hi, pa_lo, pa_hi = _interval(a[live], da[live], d)
        b_lo, b_hi, pb_lo, pb_hi = _interval(b[live], db[live], d)
        start = np.where((a_lo >= b_lo)[:, None], pa_lo, pb_lo)
        end = np.where((a_hi <= b_hi)[:, None], pa_hi, pb_hi)
        overlap = np.minimum(a_hi, b_hi) - np.maximum(a_lo, b_lo)
        hit = np.isfinite(overlap) & (overlap > 0)
        seg = np.stack([start, end], axis=1)
        seg[~hit] = 0.0
        segments[live] = seg
        lengths[live] = np.where(hit, np.linalg.norm(end - start, axis=1), 0.0)
    return segments, lengths, coplanar & ~separated


def candidate_pairs(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Triangle pairs (C, 2), i < j, whose bounding spheres and boxes overlap: the broad
    phase. A KD-tree over the centroids finds the pairs of ordinary triangles closer than
    twice the ordinary bounding radius (the 95th percentile), and the pairs of each larger
    triangle within its own radius plus the largest; the exact sphere and box tests then keep
    the pairs that may touch."""
    tri = np.asarray(points, dtype=np.float64)[np.asarray(triangles, dtype=np.int64)]
    if len(tri) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    centre = tri.mean(axis=1)
    radius = np.linalg.norm(tri - centre[:, None], axis=2).max(axis=1)
    pad = 1 + 1e-9
    tree = cKDTree(centre)
    ordinary = float(np.percentile(radius, 95))
    small = np.flatnonzero(radius <= ordinary)
    found = [small[cKDTree(centre[small]).query_pairs(2.0 * ordinary * pad,
                                                      output_type="ndarray")]]
    large = np.flatnonzero(radius > ordinary)
    if len(large):
        near = tree.query_ball_point(centre[large], (radius[large] + radius.max()) * pad)
        counts = np.array([len(n) for n in near])
        other = np.concatenate([np.asarray(n, dtype=np.int64) for n in near])
        found.append(np.stack([np.repeat(large, counts), other], axis=1))
    pairs = np.sort(np.concatenate(found).reshape(-1, 2).astype(np.int64), axis=1)
    pairs = np.unique(pairs[pairs[:, 0] != pairs[:, 1]], axis=0)
    if len(pairs) == 0:
        return pairs.reshape(0, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.linalg.norm(centre[i] - centre[j], axis=1) <= (radius[i] + radius[j]) * pad
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    boxes = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
    return pairs[near & boxes]


def self_intersections(points: np.ndarray, triangles: np.ndarray,
                       skip_adjacent: bool = True, chunk: int = 200_000) -> Intersections:
    """Every pair of triangles of one mesh that cross, with the crossing segments.

    ``triangles`` should index welded points (seam duplicates merged, see
    :func:`usdhand.geometry.measure.welded_mesh`): with ``skip_adjacent``, pairs sharing a
    vertex are neighbours on the surface and are skipped (they always touch there).
    """
    pts = np.asarray(points, dtype=np.float64)
    tris = np.asarray(triangles, dtype=np.int64)
    pairs = candidate_pairs(pts, tris)
    if skip_adjacent and len(pairs):
        ta, tb = tris[pairs[:, 0]], tris[pairs[:, 1]]
        shared = (ta[:, :, None] == tb[:, None, :]).any(axis=(1, 2))
        pairs = pairs[~shared]
    keep_pairs, keep_seg, keep_len, coplanar = [], [], [], 0
    for start in range(0, len(pairs), chunk):
        pc = pairs[start:start + chunk]
        seg, length, cop = triangle_pair_segments(pts[tris[pc[:, 0]]], pts[tris[pc[:, 1]]])
        hit = length > 0
        keep_pairs.append(pc[hit])
        keep_seg.append(seg[hit])
        keep_len.append(length[hit])
        coplanar += int(cop.sum())
    if not keep_pairs:
        return Intersections(np.zeros((0, 2), np.int64), np.zeros((0, 2, 3)), np.zeros(0), 0)
    return Intersections(np.concatenate(keep_pairs), np.concatenate(keep_seg),
                         np.concatenate(keep_len), coplanar)
