"""Metric code of the quality report on shapes with known answers: volumes, welding, exact
triangle-triangle intersection segments."""
from __future__ import annotations

import numpy as np
import pytest

from usdhand.geometry.intersect import (
    candidate_pairs,
    self_intersections,
    triangle_pair_segments,
)
from usdhand.geometry.measure import edge_ratios, welded_mesh
from usdhand.geometry.mesh import signed_volume

CUBE_FACES = (  # outward quads of the unit cube, corners as bit masks x=1, y=2, z=4
    (0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5))


def cube(size: float = 1.0, origin=(0.0, 0.0, 0.0), split: bool = False):
    """Triangulated cube: 8 shared corners, or with ``split`` 4 own vertices per face (24,
    as a mesh with UV seams on every edge)."""
    corners = np.array([[(c >> k) & 1 for k in range(3)] for c in range(8)], float)
    corners = corners * size + np.asarray(origin, float)
    pts, tris = [], []
    for quad in CUBE_FACES:
        base = len(pts) if split else 0
        ids = [base + k for k in range(4)] if split else list(quad)
        if split:
            pts.extend(corners[list(quad)])
        tris += [[ids[0], ids[1], ids[2]], [ids[0], ids[2], ids[3]]]
    return (np.array(pts) if split else corners), np.array(tris)


def uv_sphere(r: float, n_lat: int, n_lon: int):
    """Closed UV sphere: two poles and (n_lat - 1) rings of n_lon vertices, outward."""
    theta = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(tt) * np.cos(pp), np.sin(tt) * np.sin(pp), np.cos(tt)], -1)
    pts = np.vstack([[0, 0, r], r * ring.reshape(-1, 3), [0, 0, -r]])
    south = len(pts) - 1
    tris = []
    for j in range(n_lon):
        k = (j + 1) % n_lon
        tris.append([0, 1 + j, 1 + k])
        last = 1 + (n_lat - 2) * n_lon
        tris.append([south, last + k, last + j])
        for i in range(n_lat - 2):
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + k
            c, d = a + n_lon, b + n_lon
            tris += [[a, c, d], [a, d, b]]
    return pts, np.array(tris)


def test_cube_volume_and_closed():
    pts, tris = cube(2.0, (1.0, -3.0, 0.5))
    w = welded_mesh(pts, tris)
    assert w.closed and w.n_points == 8
    assert w.volume(pts) == pytest.approx(8.0, rel=1e-12)
    # reversed orientation gives the negative volume
    assert signed_volume(pts, tris[:, ::-1]) == pytest.approx(-8.0, rel=1e-12)


def test_weld_cube_with_split_seams():
    pts, tris = cube(1.0, split=True)
    assert len(pts) == 24
    open_ = welded_mesh(pts, tris, tol=0.0)
    assert not welded_mesh(pts + np.random.default_rng(0).normal(0, 1e-3, pts.shape),
                           tris).closed
    assert open_.closed  # exact duplicates always weld
    w = welded_mesh(pts + np.random.default_rng(1).normal(0, 1e-9, pts.shape), tris)
    assert w.closed and w.n_points == 8 and len(w.triangles) == 12
    assert w.volume(pts) == pytest.approx(1.0, rel=1e-8)
    assert np.all(pts[w.representative[w.index]] == pts[w.representative][w.index])
    # the welded ids of one corner's three copies are equal
    corner = np.flatnonzero(np.all(pts == 0, axis=1))
    assert len(corner) == 3 and len(set(w.index[corner])) == 1


def test_open_mesh_is_not_closed():
    pts, tris = cube()
    assert not welded_mesh(pts, tris[2:]).closed


@pytest.mark.parametrize("n_lat,n_lon,rel", [(24, 48, 0.02), (96, 192, 0.002)])
def test_uv_sphere_volume(n_lat, n_lon, rel):
    r = 1.7
    pts, tris = uv_sphere(r, n_lat, n_lon)
    w = welded_mesh(pts, tris)
    assert w.closed
    v = w.volume(pts)
    exact = 4.0 / 3.0 * np.pi * r ** 3
    assert v < exact  # an inscribed polyhedron
    assert v == pytest.approx(exact, rel=rel)


def test_two_crossing_triangles_hand_computed():
    a = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0]], float)  # in z = 0
    # b in the plane y = 0.5 meets z = 0 on x in [0.25, 0.75]; a meets y = 0.5 on [0, 1.5]
    b = np.array([[0.25, 0.5, -1], [1.25, 0.5, -1], [0.25, 0.5, 1]], float)
    # c: on x in [1, 2] at z = 0, clipped by a's hypotenuse at x = 1.5
    c = np.array([[1.0, 0.5, -1], [3.0, 0.5, -1], [1.0, 0.5, 1]], float)
    seg, length, cop = triangle_pair_segments(np.stack([a, a, b]), np.stack([b, c, a]))
    assert length == pytest.approx([0.5, 0.5, 0.5], abs=1e-12)
    assert not cop.any()
    ends = np.sort(seg[0][:, 0])
    assert ends == pytest.approx([0.25, 0.75])
    assert np.allclose(seg[0][:, 1:], [0.5, 0.0])
    assert np.sort(seg[1][:, 0]) == pytest.approx([1.0, 1.5])


def test_touching_separate_coplanar_and_degenerate_pairs_have_no_length():
    a = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0]], float)
    above = a + [0, 0, 1]
    touching = np.array([[0.5, 0.5, 0], [0.5, 0.5, 1], [1.0, 0.5, 1]], float)  # one vertex on a
    coplanar = a + [0.5, 0.5, 0]
    degenerate = np.array([[0, 0, -1], [1, 1, 1], [2, 2, 3]], float)  # a line through a
    seg, length, cop = triangle_pair_segments(np.stack([a] * 4),
                                              np.stack([above, touching, coplanar, degenerate]))
    assert np.all(np.isfinite(seg)) and np.all(np.isfinite(length))
    assert length == pytest.approx([0, 0, 0, 0], abs=1e-12)
    assert list(cop) == [False, False, True, False]


def test_edge_in_plane_counts_once_per_pair():
    a = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0]], float)
    # b stands on a along its edge from (0.5, 0.5, 0) to (1, 0.5, 0)
    b = np.array([[0.5, 0.5, 0], [1.0, 0.5, 0], [0.75, 0.5, 1]], float)
    _, length, _ = triangle_pair_segments(a[None], b[None])
    assert length[0] == pytest.approx(0.5)


def test_closed_meshes_without_intersections():
    for pts, tris in (cube(), uv_sphere(1.0, 16, 32)):
        w = welded_mesh(pts, tris)
        found = self_intersections(w.points(pts), w.triangles)
        assert len(found) == 0 and found.total == 0.0
        # the broad phase did see neighbours (they are skipped, not missed)
        assert len(candidate_pairs(w.points(pts), w.triangles)) > len(w.triangles)


def test_cube_shifted_into_itself():
    """Cubes [0,1]^3 and [0,1]^3 + s meet in a closed loop of six segments of lengths
    1 - s_k, twice each: 2 (3 - sum s)."""
    shift = np.array([0.5, 0.3, 0.2])
    p1, t1 = cube()
    p2, t2 = cube(origin=shift)
    pts, tris = np.vstack([p1, p2]), np.vstack([t1, t2 + 8])
    found = self_intersections(pts, tris)
    assert found.total == pytest.approx(2 * (3 - shift.sum()), rel=1e-12)
    assert np.all((found.pairs[:, 0] < 12) & (found.pairs[:, 1] >= 12))
    assert np.allclose(np.linalg.norm(found.segments[:, 1] - found.segments[:, 0], axis=1),
                       found.lengths)


def test_spheres_shifted_into_each_other():
    """Two unit spheres whose centres are d apart cross on a circle of radius sqrt(1 - d²/4)."""
    d = 1.0
    pts, tris = uv_sphere(1.0, 48, 96)
    both = np.vstack([pts, pts + [d, 0.2, 0.1]])
    found = self_intersections(both, np.vstack([tris, tris + len(pts)]))
    exact = 2 * np.pi * np.sqrt(1 - (d ** 2 + 0.05) / 4)
    assert found.total == pytest.approx(exact, rel=0.01)


def test_folded_strip_intersects_itself_but_neighbours_are_skipped():
    # a flat strip of 2 x 6 quads whose far end is bent back down through its start
    xs = np.array([0, 1, 2, 3, 2.5, 1.2, 0.5])
    zs = np.array([0, 0, 0, 0, 0.5, -0.5, -0.5])
    pts = np.array([[x, y, z] for x, z in zip(xs, zs) for y in (0.0, 1.0)])
    tris = []
    for i in range(6):
        a, b, c, d = 2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3
        tris += [[a, c, d], [a, d, b]]
    found = self_intersections(pts, np.array(tris))
    # the part from (x, z) = (2.5, 0.5) down to (1.2, -0.5) crosses z = 0 at x = 1.85, inside
    # the second flat quad: one line across the strip, of its width 1
    assert found.total == pytest.approx(1.0, rel=1e-9)


def test_edge_ratios():
    pts, tris = cube()
    posed = pts * [2.0, 1.0, 1.0]
    r = edge_ratios(pts, posed, tris)
    assert r.min() == pytest.approx(1.0) and r.max() == pytest.approx(2.0)
    assert np.all(edge_ratios(pts, pts, tris) == 1.0)


def test_broad_phase_misses_no_pair():
    """Triangles of very different sizes: the KD-tree broad phase finds exactly the pairs a
    brute-force sphere and box test keeps and the exact test finds the same crossings as on
    all pairs."""
    rng = np.random.default_rng(3)
    n = 300
    centre = rng.uniform(0, 10, (n, 3))
    size = np.where(rng.random(n) < 0.1, 3.0, 0.4)
    pts = (centre[:, None] + size[:, None, None] * rng.normal(0, 1, (n, 3, 3))).reshape(-1, 3)
    tris = np.arange(3 * n).reshape(n, 3)
    tri = pts[tris]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    i, j = np.triu_indices(n, 1)
    c = tri.mean(axis=1)
    r = np.linalg.norm(tri - c[:, None], axis=2).max(axis=1)
    keep = (np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
            & (np.linalg.norm(c[i] - c[j], axis=1) <= r[i] + r[j]))
    found = {tuple(p) for p in candidate_pairs(pts, tris)}
    assert found == {(a, b) for a, b in zip(i[keep], j[keep])}
    _, length, _ = triangle_pair_segments(tri[i], tri[j])
    hits = self_intersections(pts, tris)
    assert hits.total == pytest.approx(length.sum(), rel=1e-12) and length.sum() > 0
