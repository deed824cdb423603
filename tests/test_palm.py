"""The palm surface, palm bulge and palm creases (paper sections 3 and 4), on the sample hand
and on the skinned glTF hands."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import GLB_PREFIXES

from usdhand.deformers.stack import deform
from usdhand.geometry.surface import SplineSurface, foot_points
from usdhand.rig.creases import (
    MP_DOFS,
    Crease,
    bind_creases,
    crease_profile,
    load_creases,
    mask_profile,
    working_depth,
)
from usdhand.rig.model import DEFAULT_STACK
from usdhand.rig.palm import palm_collapse
from usdhand.rig.presets import FIST

PALM_STACK = ["sweep", "palm", "crease"]
"""The stages these tests measure (the fold stages after them are tested in test_folds)."""


@pytest.fixture(params=["sample", *GLB_PREFIXES])
def hand(request):
    """(rig, triangles) of the sample hand and of each skinned glTF hand."""
    asset = request.getfixturevalue(f"{request.param}_asset")
    rig = request.getfixturevalue(f"{request.param}_rig")
    return rig, asset.triangles


def _edges(triangles: np.ndarray) -> np.ndarray:
    from usdhand.geometry.mesh import edges

    return edges(triangles)[0]


def test_default_stack_has_palm_and_crease(hand):
    rig, _ = hand
    assert rig.deformers == list(DEFAULT_STACK)
    assert rig.palm.grid_shape == (5, 6)
    assert len(rig.palm.changeable) == 10
    names = [n.split("_")[0] for n in
             (rig.joint_names[j] for j in rig.palm.changeable_joints)]
    assert [names.count(f) for f in ("index", "middle", "ring", "little")] == [3, 2, 2, 3]
    assert len(rig.palm.vertices) > 0.05 * rig.n_points
    assert np.all((rig.palm.blend > 0) & (rig.palm.blend <= 1))


def test_rest_pose_reproduces_rest_mesh_with_all_stages(hand):
    rig, _ = hand
    rest = deform(rig, {})[0]
    assert np.abs(rest - rig.rest_points).max() <= 1e-5 * rig.frame.length


def test_index_mp_bulges_the_palm_near_the_index_base_only(hand):
    rig, _ = hand
    w, n = rig.frame.palm_width, rig.frame.palm_normal
    top = rig.dofs.upper[rig.dofs.index("index_mp_flex")]
    sweep = deform(rig, {"index_mp_flex": top}, ["sweep"])[0][rig.palm.vertices]
    full = deform(rig, {"index_mp_flex": top}, ["sweep", "palm"])[0][rig.palm.vertices]
    u, v = rig.palm.uv.T
    solid = rig.palm.blend > 0.5
    near_index = solid & (u < 0.3) & (v > 0.75)
    near_little = solid & (u > 0.8) & (v > 0.75)
    rise = ((full - sweep) @ n)[near_index].mean()
    assert rise >= 0.02 * w
    assert np.linalg.norm(full - sweep, axis=1)[near_little].max() < 0.1 * rise


def test_palm_stage_keeps_the_fist_palm_from_collapsing(hand):
    """Fig. 10(b). The palm-collapse figure (rig/palm.py, ``palm_collapse``): with sweeps
    alone a full fist squeezes palm skin into folds (the 1st-percentile palm edge keeps under
    60% of its rest length) and the palm does not swell; with the palm surface the distal palm
    bulges (thicker by 3% or more of its rest thickness), folds less, and no triangle flips."""
    rig, tris = hand
    sweep = palm_collapse(rig, tris, deform(rig, FIST, ["sweep"])[0])
    palm = palm_collapse(rig, tris, deform(rig, FIST, ["sweep", "palm"])[0])
    print(f"palm collapse, sweep only: {sweep}; with palm: {palm}")
    assert sweep.crumple < 0.6
    assert palm.crumple >= sweep.crumple + 0.03
    assert palm.thickness >= sweep.thickness + 0.03
    assert palm.flipped == 0


def _spread(n: int, e: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Per vertex: max / min of the edge values x over the edges e that meet there."""
    ends, xx = np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([x, x])
    hi, lo = np.full(n, -np.inf), np.full(n, np.inf)
    np.maximum.at(hi, ends, xx)
    np.minimum.at(lo, ends, xx)
    out = np.ones(n)
    met = np.isfinite(hi)
    out[met] = hi[met] / lo[met]
    return out


def test_no_seam_at_the_palm_border(hand):
    """Across the blend band the palm stage changes edge lengths smoothly: at every vertex
    of the band, the factors by which it changes its edges' lengths (against the sweep-only
    fist) differ by at most 1.5 between neighbouring edges, except where the sweep-only
    result itself already has such a ratio (its own MP fold, against rest)."""
    rig, tris = hand
    sweep = deform(rig, FIST, ["sweep"])[0]
    full = deform(rig, FIST, PALM_STACK)[0]
    blend = np.zeros(rig.n_points)
    blend[rig.palm.vertices] = rig.palm.blend
    e = _edges(tris)
    band = ((blend[e] > 0) & (blend[e] < 1)).any(axis=1) | \
        ((blend[e[:, 0]] > 0) != (blend[e[:, 1]] > 0))
    e = e[band]

    def length(p):
        return np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)

    change = _spread(rig.n_points, e, length(full) / length(sweep))
    own = _spread(rig.n_points, e, length(sweep) / length(rig.rest_points))
    in_band = np.zeros(rig.n_points, dtype=bool)
    in_band[e.ravel()] = True
    folded = in_band & (own > 1.5)
    worst = float(change[in_band & ~folded].max())
    print(f"largest neighbouring-edge change ratio across the palm border: {worst:.3f} "
          f"({folded.sum()} of {in_band.sum()} band vertices where the sweeps alone fold)")
    assert worst <= 1.5
    assert folded.sum() < 0.5 * in_band.sum()


def test_crease_depth_is_equation_4(hand):
    """The crease stage's depth is eq. (4) to 1e-6 (relative), and it is what moves the
    vertices (to the resolution of float32 points)."""
    from usdhand.deformers.crease import CreaseDeformer
    from usdhand.rig.pose import angles_from_mapping

    rig, _ = hand
    pose = {"thumb_mp_flex": 30.0, "index_mp_flex": 70.0, "ring_mp_flex": 20.0}
    palm, creases = rig.palm, rig.creases
    # eq. (4), written out independently of the crease stage
    ang = np.array([pose.get(d, 0.0) for d in MP_DOFS])
    mp_max = np.array([rig.dofs.upper[rig.dofs.index(d)] for d in MP_DOFS])
    assert np.allclose(creases.mp_max, mp_max)
    profile = np.max([c.depth * crease_profile(palm.uv, c) for c in creases.curves], axis=0)
    expected = profile * palm.blend * (rig.weights[palm.vertices] @ (ang / mp_max))
    stage = CreaseDeformer(rig)
    got = np.zeros(len(palm.vertices))
    on = np.isin(palm.vertices, stage.vertices)
    got[on] = stage.depths(angles_from_mapping(pose))[0]
    sample = np.nonzero(expected > 1e-3 * expected.max())[0]
    assert len(sample) > 5
    np.testing.assert_allclose(got[sample], expected[sample], rtol=1e-6)
    assert np.all(got[expected == 0] == 0)
    before = deform(rig, pose, ["sweep", "palm"])[0]
    after = deform(rig, pose, PALM_STACK)[0]
    moved = np.linalg.norm(after - before, axis=1)[palm.vertices]
    np.testing.assert_allclose(moved, expected, rtol=0, atol=2e-6 * rig.frame.length)


def test_creases_are_flat_at_rest_and_follow_their_joints(hand):
    rig, _ = hand
    palm, creases = rig.palm, rig.creases
    assert np.all(working_depth(creases.vertex_depth, rig.weights[palm.vertices],
                                np.zeros((1, 5)), creases.mp_max) == 0)
    by_name = {c.name: c for c in creases.curves}
    thumb = {"thumb_mp_flex": rig.dofs.upper[rig.dofs.index("thumb_mp_flex")]}
    depth = np.linalg.norm(deform(rig, thumb, PALM_STACK)[0]
                           - deform(rig, thumb, ["sweep", "palm"])[0],
                           axis=1)[palm.vertices]

    def crease_depth(name):
        on = crease_profile(palm.uv, by_name[name]) * palm.blend > 0.5
        return depth[on].max(), by_name[name].depth

    thenar, thenar_max = crease_depth("thenar")
    distal, distal_max = crease_depth("distalTransverse")
    print(f"thumb MP bent: thenar {thenar:.4g} of {thenar_max:.4g}, distal transverse "
          f"{distal:.4g} of {distal_max:.4g}")
    assert thenar > 0.2 * thenar_max
    assert distal <= 0.05 * distal_max


def test_left_hand_palm_mirrors_the_right(sample_left_asset, sample_rig):
    from usdhand.rig.build import build_rig

    left = build_rig(sample_left_asset)
    assert np.abs(deform(left, {})[0] - left.rest_points).max() <= 1e-5 * left.frame.length
    top = left.dofs.upper[left.dofs.index("index_mp_flex")]
    rise = [((deform(r, {"index_mp_flex": top})[0] - deform(r, {"index_mp_flex": top},
                                                             ["sweep"])[0])
             @ r.frame.palm_normal)[r.palm.vertices].max() for r in (left, sample_rig)]
    assert rise[0] == pytest.approx(rise[1], rel=0.02)
    np.testing.assert_allclose(left.palm.uv, sample_rig.palm.uv, atol=1e-6)


def test_foot_points_on_a_known_surface():
    """Eq. (2) on a cylinder patch of radius 2: the foot point of a point at radius 2 + d
    above (u, v) is (u, v) itself, at distance d."""
    rows, cols = 5, 6
    ang = np.linspace(-0.6, 0.6, cols)
    ys = np.linspace(0.0, 3.0, rows)
    grid = np.array([[[2 * np.sin(a), y, 2 * np.cos(a)] for a in ang] for y in ys])
    surface = SplineSurface.through(grid)
    rng = np.random.default_rng(1)
    u, v = rng.uniform(0.1, 0.9, 200), rng.uniform(0.1, 0.9, 200)
    flat = grid.reshape(-1, 3)
    s = surface.evaluate(flat, u, v)
    n = np.cross(surface.evaluate(flat, u, v, 1, 0), surface.evaluate(flat, u, v, 0, 1))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = rng.uniform(-0.3, 0.3, 200)
    fp = foot_points(surface, flat, s + d[:, None] * n, sign=1.0)
    assert fp.converged.all()
    np.testing.assert_allclose(fp.u, u, atol=1e-7)
    np.testing.assert_allclose(fp.v, v, atol=1e-7)
    np.testing.assert_allclose(fp.d, d, atol=1e-7)


def test_surface_interpolates_its_grid():
    """Global interpolation (Piegl & Tiller 9.2.5): S(u_c, v_r) is grid point (r, c)."""
    rng = np.random.default_rng(2)
    grid = np.stack(np.meshgrid(np.linspace(0, 4, 6), np.linspace(0, 3, 5)), axis=-1)
    grid = np.concatenate([grid + rng.normal(0, 0.1, grid.shape),
                           rng.normal(0, 0.2, (5, 6, 1))], axis=-1)
    surface = SplineSurface.through(grid)
    uu, vv = np.meshgrid(surface.u_params, surface.v_params)
    got = surface.evaluate(grid.reshape(-1, 3), uu.ravel(), vv.ravel())
    np.testing.assert_allclose(got, grid.reshape(-1, 3), atol=1e-10)


def test_mask_profile_matches_polyline_profile():
    """A stroke painted around a polyline gives the polyline's crease vertices."""
    crease = Crease("c", np.array([[0.2, 0.3], [0.5, 0.5], [0.8, 0.55]]), 0.05, 1.0)
    size = 1024
    px = (np.arange(size) + 0.5) / size
    uu, vv = np.meshgrid(px, 1.0 - px)
    stroke = crease_profile(np.stack([uu.ravel(), vv.ravel()], axis=1), crease) > 0
    mask = stroke.reshape(size, size).astype(float)
    rng = np.random.default_rng(3)
    uv = rng.uniform(0, 1, (20000, 2))
    from usdhand.rig.creases import polyline_distance

    delta = polyline_distance(uv, crease.points)
    clear = np.abs(delta - crease.width) > 2.0 / size
    a = mask_profile(mask, uv) > 0
    b = crease_profile(uv, crease) > 0
    assert b[clear].sum() > 200
    assert np.array_equal(a[clear], b[clear])


def test_bind_creases_and_load(tmp_path):
    f = tmp_path / "c.json"
    f.write_text('{"creases": [{"name": "x", "points": [[0.1, 0.1], [0.9, 0.9]], '
                 '"width": 0.1, "depth_mm": 2.0}]}')
    (c,) = load_creases(f, meters_per_unit=0.01)
    assert c.depth == pytest.approx(0.2)  # 2 mm in cm
    uv = np.array([[0.5, 0.5], [0.5, 0.9]])
    rig = bind_creases([c], uv, np.array([1.0, 1.0]), np.full(5, 90.0))
    assert rig.vertex_depth[0] == pytest.approx(0.2)
    assert rig.vertex_depth[1] == 0.0
