"""Tests of the embedded sample-hand generator (usdhand.samplehand)."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial import cKDTree

from usdhand.anatomy import FINGERS, JOINT_NAMES
from usdhand.geometry.mesh import edges, face_normals, is_closed_manifold, signed_volume
from usdhand.io.asset import HandAsset
from usdhand.samplehand.hand import make_sample_hand

J = {n: i for i, n in enumerate(JOINT_NAMES)}
CASES = [(1500, "right"), (1500, "left"), (7500, "right"), (7500, "left"), (30000, "right")]

_cache: dict[tuple[int, str], HandAsset] = {}


def hand(n: int, side: str = "right") -> HandAsset:
    if (n, side) not in _cache:
        _cache[(n, side)] = make_sample_hand(n, side)
    return _cache[(n, side)]


# -- numpy geometry helpers ---------------------------------------------------------------------


def winding_numbers(points: np.ndarray, tris: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Generalised winding number (solid angles, Van Oosterom-Strackee) of each query point."""
    out = []
    for q in queries:
        a, b, c = (points[tris[:, k]] - q for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc
               + np.einsum("ij,ij->i", a, c) * lb + np.einsum("ij,ij->i", b, c) * la)
        out.append((2.0 * np.arctan2(num, den)).sum() / (4.0 * np.pi))
    return np.array(out)


def _segments_hit_triangles(p0, p1, a, b, c) -> np.ndarray:
    """Segment p0-p1 crosses the interior of triangle abc (Moller-Trumbore), row-wise."""
    d, e1, e2 = p1 - p0, b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-14
    inv = 1.0 / np.where(ok, det, 1.0)
    s = p0 - a
    u = np.einsum("ij,ij->i", s, h) * inv
    q = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, q) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    eps = 1e-9
    return ok & (u > eps) & (v > eps) & (u + v < 1 - eps) & (t > eps) & (t < 1 - eps)


def self_intersections(points: np.ndarray, tris: np.ndarray) -> int:
    """Pairs of vertex-disjoint triangles that intersect (an edge of one pierces the other),
    plus pairs sharing one vertex whose opposite edges pierce each other."""
    tri_pts = points[tris]
    cen = tri_pts.mean(axis=1)
    rad = np.linalg.norm(tri_pts - cen[:, None], axis=2).max(axis=1)
    pairs = cKDTree(cen).query_pairs(2.0 * rad.max(), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.linalg.norm(cen[i] - cen[j], axis=1) < rad[i] + rad[j]
    i, j = i[near], j[near]
    shared = (tris[i][:, :, None] == tris[j][:, None, :]).sum(axis=(1, 2))
    hits = 0
    sel = shared == 0
    a, b = i[sel], j[sel]
    hit = np.zeros(len(a), dtype=bool)
    for x, y in ((a, b), (b, a)):
        A, B, C = (points[tris[y, k]] for k in range(3))
        for k in range(3):
            q0, q1 = points[tris[x, k]], points[tris[x, (k + 1) % 3]]
            hit |= _segments_hit_triangles(q0, q1, A, B, C)
    hits += int(hit.sum())
    sel = shared == 1
    a, b = i[sel], j[sel]
    hit = np.zeros(len(a), dtype=bool)
    for x, y in ((a, b), (b, a)):
        # the edge of x opposite the shared vertex, against triangle y
        k0 = np.argmax((tris[x][:, :, None] == tris[y][:, None, :]).any(axis=2), axis=1)
        e0, e1 = tris[x, (k0 + 1) % 3], tris[x, (k0 + 2) % 3]
        A, B, C = (points[tris[y, k]] for k in range(3))
        hit |= _segments_hit_triangles(points[e0], points[e1], A, B, C)
    hits += int(hit.sum())
    return hits


def components(tris: np.ndarray, n: int) -> int:
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]]])
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return sp.csgraph.connected_components(g, directed=False)[0]


def min_angles_deg(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    p = points[tris]
    angs = []
    for k in range(3):
        u = p[:, (k + 1) % 3] - p[:, k]
        v = p[:, (k + 2) % 3] - p[:, k]
        c = np.einsum("ij,ij->i", u, v) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
        angs.append(np.degrees(np.arccos(np.clip(c, -1, 1))))
    return np.min(angs, axis=0)


def test_helpers_detect_problems():
    """The checks below can fail: an overlapping copy intersects, far points are outside."""
    h = hand(1500)
    p, t = h.points, h.triangles
    both = np.concatenate([p, p + np.array([0.3, 0.2, 0.1])])
    assert self_intersections(both, np.concatenate([t, t + len(p)])) > 0
    w = winding_numbers(p, t, np.array([[0.0, 0.0, 30.0], [0.0, 9.0, 0.0]]))
    assert abs(w[0]) < 1e-9 and abs(w[1] - 1.0) < 1e-9


def test_numpy_integer_count():
    h = make_sample_hand(np.int64(1000))
    assert len(h.points) == 1000


# -- argument checking -------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [0, -5, 999, 200001, 10**7])
def test_vertex_count_out_of_range(bad):
    with pytest.raises(ValueError, match="between 1000 and 200000"):
        make_sample_hand(bad)


@pytest.mark.parametrize("bad", [7500.5, "7500", None, True])
def test_vertex_count_not_an_integer(bad):
    with pytest.raises(ValueError):
        make_sample_hand(bad)


def test_bad_side():
    with pytest.raises(ValueError, match="side"):
        make_sample_hand(1500, side="both")


# -- the mesh ------------------------------------------------------------------------------------


@pytest.mark.parametrize("n,side", CASES)
def test_asset_fields(n, side):
    h = hand(n, side)
    assert isinstance(h, HandAsset)
    assert h.side == side and h.name == "SampleHand" and h.source == "sample"
    assert h.meters_per_unit == 0.01 and h.up_axis == "Y"
    assert h.joint_matrices is None and h.skin_indices is None and h.skin_weights is None
    assert list(h.source_joint_names) == list(JOINT_NAMES)
    nv = len(h.points)
    assert h.points.shape == (nv, 3) and h.points.dtype == np.float64
    assert h.normals.shape == (nv, 3) and h.normals.dtype == np.float64
    assert h.uvs.shape == (nv, 2)
    assert h.joint_positions.shape == (25, 3) and h.joint_positions.dtype == np.float64
    assert np.all(h.face_counts == 3)
    assert h.face_indices.size == 3 * h.face_counts.size
    assert np.all(np.isfinite(h.points)) and np.all(np.isfinite(h.normals))


@pytest.mark.parametrize("n,side", CASES)
def test_closed_manifold_genus_zero(n, side):
    h = hand(n, side)
    p, t = h.points, h.triangles
    nv = len(p)
    assert abs(nv - n) <= 0.05 * n
    assert is_closed_manifold(t)
    e, counts = edges(t)
    assert np.all(counts == 2)
    assert nv - len(e) + len(t) == 2           # Euler characteristic of a sphere
    assert components(t, nv) == 1
    assert np.array_equal(np.unique(t), np.arange(nv))   # every vertex used
    assert len(np.unique(p, axis=0)) == nv    # no duplicate vertices
    assert np.all(t[:, 0] != t[:, 1]) and np.all(t[:, 1] != t[:, 2]) and np.all(t[:, 0] != t[:, 2])
    area = 0.5 * np.linalg.norm(face_normals(p, t), axis=1)
    assert area.min() > 0.05 * area.mean()    # no degenerate triangles
    vol = float(signed_volume(p, t))
    assert 250.0 < vol < 420.0                 # cm^3, outward orientation


@pytest.mark.parametrize("n,side", CASES)
def test_triangle_quality(n, side):
    h = hand(n, side)
    ang = min_angles_deg(h.points, h.triangles)
    assert ang.min() > 15.0
    assert np.mean(ang > 20.0) > 0.99
    assert np.mean(ang > 30.0) > 0.95


@pytest.mark.parametrize("n,side", [(1500, "right"), (1500, "left"), (7500, "right"),
                                    (30000, "right")])
def test_no_self_intersections(n, side):
    h = hand(n, side)
    assert self_intersections(h.points, h.triangles) == 0


@pytest.mark.parametrize("n,side", CASES)
def test_normals_unit_and_outward(n, side):
    h = hand(n, side)
    p, t = h.points, h.triangles
    assert np.allclose(np.linalg.norm(h.normals, axis=1), 1.0, atol=1e-12)
    fn = face_normals(p, t)
    vn = np.zeros_like(p)
    for k in range(3):
        np.add.at(vn, t[:, k], fn)
    vn /= np.linalg.norm(vn, axis=1, keepdims=True)
    dots = np.einsum("ij,ij->i", vn, h.normals)
    assert np.mean(dots > 0.9) > 0.98
    assert dots.min() > 0.5
    # every face agrees with the smooth normals of its corners (no folds)
    corner = h.normals[t].sum(axis=1)
    assert np.all(np.einsum("ij,ij->i", fn, corner) > 0)


@pytest.mark.parametrize("n,side", CASES)
def test_uvs(n, side):
    uv = hand(n, side).uvs
    assert np.all(uv >= 0.0) and np.all(uv <= 1.0)
    assert uv[:, 0].max() - uv[:, 0].min() > 0.9 and uv[:, 1].max() - uv[:, 1].min() > 0.99


@pytest.mark.parametrize("n,side", CASES)
def test_joints_inside(n, side):
    h = hand(n, side)
    w = winding_numbers(h.points, h.triangles, h.joint_positions)
    assert np.allclose(w, 1.0, atol=1e-6), dict(zip(JOINT_NAMES, w.round(3)))
    # joints are on the centre lines: well away from the surface
    dist, _ = cKDTree(h.points).query(h.joint_positions)
    assert dist.min() > 0.45
    # tips: about one fingertip radius inside the rounded tip
    tips = [J[f"{f}_tip"] for f in FINGERS]
    assert np.all((dist[tips] > 0.45) & (dist[tips] < 0.95))


def test_surface_fidelity():
    """Vertices lie on the SDF zero set and no triangle bridges a gap (centroids close to it)."""
    from usdhand.samplehand.shape import HandModel

    model = HandModel()
    for n in (1500, 7500):
        h = hand(n)
        p, t = h.points, h.triangles
        assert np.abs(model.sdf(p)).max() < 1e-9
        e, _ = edges(t)
        mean_len = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1).mean()
        f = model.sdf(p[t].mean(axis=1))
        assert f.max() < 0.15 * mean_len and f.min() > -0.4 * mean_len


# -- left / right, determinism ------------------------------------------------------------------


@pytest.mark.parametrize("n", [1500, 7500])
def test_left_is_exact_mirror(n):
    r, left = hand(n, "right"), hand(n, "left")
    flip = np.array([-1.0, 1.0, 1.0])
    assert np.array_equal(left.points, r.points * flip)
    assert np.array_equal(left.normals, r.normals * flip)
    assert np.array_equal(left.joint_positions, r.joint_positions * flip)
    assert np.array_equal(left.triangles, r.triangles[:, [0, 2, 1]])
    assert np.array_equal(left.uvs, r.uvs)
    assert np.isclose(signed_volume(left.points, left.triangles),
                      signed_volume(r.points, r.triangles))


def test_deterministic():
    a = hand(1500)
    b = make_sample_hand(1500)
    for field in ("points", "face_counts", "face_indices", "normals", "uvs", "joint_positions"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field


# -- anatomy -------------------------------------------------------------------------------------


def _unit(v):
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("side", ["right", "left"])
def test_handedness(side):
    h = hand(1500, side)
    j = h.joint_positions
    assert np.allclose(j[J["wrist"]], 0.0)
    mps = j[[J[f"{f}_mp"] for f in FINGERS[1:]]]
    finger = _unit(mps.mean(axis=0) - j[J["wrist"]])
    radial = _unit(mps[0] - mps[-1])              # toward the thumb side
    assert finger[1] > 0.99                        # fingers along +Y
    thumb = j[J["thumb_tip"]]
    palm_normal = np.array([0.0, 0.0, 1.0])
    assert thumb[2] > 2.0                          # the thumb stands out on the palm side
    if side == "right":
        assert radial[0] > 0.99 and thumb[0] > 4.0   # thumb at +X with the palm facing +Z
        assert np.cross(radial, finger) @ palm_normal > 0.99
    else:
        assert radial[0] < -0.99 and thumb[0] < -4.0
        assert np.cross(radial, finger) @ palm_normal < -0.99
    # the palm side of the mesh faces +Z: the mesh is thicker on the thumb's side
    p = h.points
    palm = (p[:, 1] > 4) & (p[:, 1] < 8) & (np.abs(p[:, 0]) < 2)
    assert p[palm, 2].max() > 1.2 and p[palm, 2].min() < -0.9


def test_proportions():
    h = hand(7500)
    j, p = h.joint_positions, h.points
    wrist = j[J["wrist"]]
    middle = np.linalg.norm(j[J["middle_tip"]] - wrist)
    assert 17.0 < middle < 20.0
    assert 18.0 < p[:, 1].max() < 20.0            # the middle fingertip's skin
    length = {f: np.linalg.norm(j[J[f"{f}_tip"]] - j[J[f"{f}_mp"]]) for f in FINGERS[1:]}
    assert length["middle"] > length["ring"] > length["little"]
    assert length["middle"] > length["index"] > length["little"]
    ph = [np.linalg.norm(j[J[b]] - j[J[a]]) for a, b in
          (("middle_mp", "middle_pip"), ("middle_pip", "middle_dip"), ("middle_dip", "middle_tip"))]
    assert ph[0] > ph[1] > ph[2] and 4.0 < ph[0] < 5.0
    # palm width (without the thumb) and thickness
    band = (np.abs(p[:, 1] - 6.0) < 0.2) & (p[:, 2] < 1.6)
    assert 8.0 < np.ptp(p[band, 0]) < 9.0
    centre = (np.abs(p[:, 1] - 5.0) < 0.3) & (np.abs(p[:, 0] - 0.2) < 0.4)
    assert 2.5 <= np.ptp(p[centre, 2]) <= 3.0
    web = (np.abs(p[:, 1] - 10.6) < 0.3) & (np.abs(p[:, 0] - 0.9) < 0.4)
    assert np.ptp(p[web, 2]) < 2.2                 # thinner toward the finger webs
    # metacarpal bases 1-2.5 cm distal of the wrist
    for f in FINGERS[1:]:
        assert 1.0 <= j[J[f"{f}_cmc"], 1] - wrist[1] <= 2.5
    cmc = j[J["thumb_cmc"]]
    assert cmc[0] > 1.0 and cmc[2] > 0.0 and cmc[1] < 3.0    # radial, palm side, near the wrist


def test_thumb_angles():
    j = hand(1500).joint_positions
    mc = _unit(j[J["thumb_mp"]] - j[J["thumb_cmc"]])
    index_mc = _unit(j[J["index_mp"]] - j[J["index_cmc"]])
    out_of_plane = np.degrees(np.arcsin(mc[2]))
    assert 30.0 <= out_of_plane <= 45.0
    in_plane = np.degrees(np.arccos(_unit(mc[:2]) @ _unit(index_mc[:2])))
    assert 35.0 <= in_plane <= 45.0


def test_fingers_separate_beyond_the_webs():
    """Between adjacent fingers, points beyond the webs are outside the mesh; at the MP level
    (inside the palm) they are inside."""
    h = hand(7500)
    j = h.joint_positions
    q_out, q_in = [], []
    for a, b in zip(FINGERS[1:-1], FINGERS[2:]):
        for joint in ("pip", "dip", "tip"):
            q_out.append(0.5 * (j[J[f"{a}_{joint}"]] + j[J[f"{b}_{joint}"]]))
        mp_a, pip_a = j[J[f"{a}_mp"]], j[J[f"{a}_pip"]]
        mp_b, pip_b = j[J[f"{b}_mp"]], j[J[f"{b}_pip"]]
        # 55% along the proximal phalanges: past the web (at about a third)
        q_out.append(0.5 * (mp_a + 0.55 * (pip_a - mp_a) + mp_b + 0.55 * (pip_b - mp_b)))
        q_in.append(0.5 * (mp_a + mp_b))
    assert np.all(winding_numbers(h.points, h.triangles, np.array(q_out)) < 1e-6)
    assert np.allclose(winding_numbers(h.points, h.triangles, np.array(q_in)), 1.0, atol=1e-6)
