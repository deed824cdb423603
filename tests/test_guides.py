"""Rig guides for usdview: purpose-guide prims beside the mesh, animated by bake."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_valid_usd, finger_vertex_mask
from pxr import Usd, UsdGeom

import usdhand
from usdhand.anatomy import FINGERS
from usdhand.geometry.mesh import triangulate
from usdhand.rig.skeleton import DOF_NAMES
from usdhand.usd.guides import CURVE_SAMPLES, GUIDE_KINDS, guide_points, guides_path, weight_colors


def winding_numbers(points: np.ndarray, vertices: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Generalized winding number of a closed triangle mesh at each point (1 inside, 0 out):
    the sum of the triangles' signed solid angles (Van Oosterom-Strackee) over 4 pi."""
    a = vertices[tris[:, 0]][None] - points[:, None]
    b = vertices[tris[:, 1]][None] - points[:, None]
    c = vertices[tris[:, 2]][None] - points[:, None]
    la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
    det = np.einsum("pti,pti->pt", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("pti,pti->pt", a, b) * lc
           + np.einsum("pti,pti->pt", b, c) * la + np.einsum("pti,pti->pt", c, a) * lb)
    return 2 * np.arctan2(det, den).sum(axis=1) / (4 * np.pi)


def _mesh(stage) -> UsdGeom.Mesh:
    return UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))


def _finger_part(rig, points: np.ndarray, finger: str) -> tuple[np.ndarray, np.ndarray]:
    """The sampled points of ``finger``'s curve from its PIP (thumb: IP) joint to its tip, and
    their t (``joint_params`` holds t of wrist, CMC, MP, PIP/IP, ..., tip)."""
    k = FINGERS.index(finger)
    keys = rig.sweeps[k]
    t = np.linspace(keys.params[0], keys.params[-1], CURVE_SAMPLES)
    seg = points[k * CURVE_SAMPLES:(k + 1) * CURVE_SAMPLES]
    keep = (t >= keys.joint_params[3]) & (t <= keys.joint_params[-1])
    return seg[keep], t[keep]


def assert_inside_finger(rig, skin: np.ndarray, curve: np.ndarray, finger: str) -> None:
    """Each curve point from PIP to tip lies inside its own finger: inside the convex hull of
    that finger's skin vertices bound near its t (a short slab of the finger)."""
    from scipy.spatial import ConvexHull

    k = FINGERS.index(finger)
    part, t = _finger_part(rig, curve, finger)
    assert len(part) >= 4
    mine = skin[finger_vertex_mask(rig, finger)]
    mine_t = rig.bind_t[finger_vertex_mask(rig, finger), k]
    for p, ti in zip(part, t):
        gap = np.abs(mine_t - ti)
        # one curve sample either side, widened to 30 vertices on a coarse mesh
        half = max(1.0 / (CURVE_SAMPLES - 1), np.sort(gap)[29])
        planes = ConvexHull(mine[gap <= half]).equations  # outward normals n, offsets c
        assert np.all(planes[:, :3] @ p + planes[:, 3] < 0), (finger, ti)


def test_rigged_layer_has_guides_beside_the_mesh(demo_dir):
    stage = Usd.Stage.Open(str(demo_dir / "hand_rigged.usda"))
    mesh = _mesh(stage)
    rig = usdhand.read_rig(mesh.GetPrim())
    root = stage.GetPrimAtPath(guides_path(mesh.GetPath()))
    assert root and root.GetParent() == mesh.GetPrim().GetParent()
    kinds = {k.name: k for k in GUIDE_KINDS}
    assert sorted(c.GetName() for c in root.GetChildren()) == sorted(kinds)
    for child in root.GetChildren():
        img = UsdGeom.Imageable(child)
        assert img.GetPurposeAttr().Get() == UsdGeom.Tokens.guide
        assert img.ComputePurpose() == UsdGeom.Tokens.guide
        assert child.GetTypeName() == kinds[child.GetName()].prim_type
    curves = UsdGeom.BasisCurves(root.GetChild("sweepCurves"))
    assert list(curves.GetCurveVertexCountsAttr().Get()) == [CURVE_SAMPLES] * 5
    assert curves.GetTypeAttr().Get() == UsdGeom.Tokens.linear
    assert len(curves.GetPointsAttr().Get()) == 5 * CURVE_SAMPLES
    keys = UsdGeom.Points(root.GetChild("sweepKeys"))
    rest_keys = np.concatenate([s.positions for s in rig.sweeps])
    np.testing.assert_allclose(np.array(keys.GetPointsAttr().Get()), rest_keys, atol=1e-4)
    assert len(keys.GetDisplayColorPrimvar().Get()) == len(rest_keys)
    # weights a usdview user can display: the handDisplay variant "weights"
    vset = mesh.GetPrim().GetVariantSets().GetVariantSet("handDisplay")
    assert vset.GetVariantNames() == ["skin", "weights"]
    assert vset.GetVariantSelection() == "skin"
    assert not UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor").HasAuthoredValue()
    vset.SetVariantSelection("weights")
    pv = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor")
    assert pv.GetInterpolation() == UsdGeom.Tokens.vertex
    np.testing.assert_allclose(np.array(pv.Get()), weight_colors(rig.weights), atol=1e-6)


def test_rest_guides_lie_inside_the_rest_mesh(sample_asset, sample_rig):
    tris = triangulate(sample_asset.face_counts, sample_asset.face_indices)
    curves = guide_points(sample_rig, np.zeros((1, len(sample_rig.dofs.names))))["sweepCurves"][0]
    for finger in FINGERS:
        part, _ = _finger_part(sample_rig, curves, finger)
        assert len(part) >= 4
        w = winding_numbers(part, sample_rig.rest_points, tris)
        assert np.all(w > 0.5), (finger, w)
        assert_inside_finger(sample_rig, sample_rig.rest_points, curves, finger)


def test_baked_guides_follow_the_mesh(demo_dir):
    """One sample per baked frame, and every finger's curve stays inside that finger."""
    stage = Usd.Stage.Open(str(demo_dir / "hand_fist_baked.usdc"))
    assert_valid_usd(stage)
    mesh = _mesh(stage)
    rig = usdhand.read_rig(mesh.GetPrim())
    frames = list(mesh.GetPointsAttr().GetTimeSamples())
    root = guides_path(mesh.GetPath())
    curves = UsdGeom.BasisCurves(stage.GetPrimAtPath(root.AppendChild("sweepCurves")))
    keys = UsdGeom.Points(stage.GetPrimAtPath(root.AppendChild("sweepKeys")))
    for geom in (curves, keys):
        assert list(geom.GetPointsAttr().GetTimeSamples()) == frames
        assert list(geom.GetExtentAttr().GetTimeSamples()) == frames
    tris = triangulate(np.array(mesh.GetFaceVertexCountsAttr().Get()),
                       np.array(mesh.GetFaceVertexIndicesAttr().Get()))
    rest_curve = np.array(curves.GetPointsAttr().Get(frames[0]))
    for t in (frames[len(frames) // 2], frames[-1]):
        skin = np.array(mesh.GetPointsAttr().Get(t), dtype=np.float64)
        pts = np.array(curves.GetPointsAttr().Get(t), dtype=np.float64)
        ext = np.array(curves.GetExtentAttr().Get(t))
        assert np.all(pts >= ext[0]) and np.all(pts <= ext[1])
        for finger in FINGERS:
            part, _ = _finger_part(rig, pts, finger)
            w = winding_numbers(part, skin, tris)
            assert np.all(w > 0.5), (finger, t, w)  # inside the hand ...
            assert_inside_finger(rig, skin, pts, finger)  # ... and inside its finger
    moved = np.array(curves.GetPointsAttr().Get(frames[-1])) - rest_curve
    assert np.linalg.norm(moved, axis=1).max() > 0.2 * rig.frame.length


def test_baked_palm_guides_follow_the_palm(demo_dir):
    """The palm surface, its interpolation points and the creases are guides too: one sample
    per baked frame; at every frame each interpolation point where the palm surface fully
    drives the skin is where its rest triangle puts it on the baked skin (within 2% of the
    palm width; at the palm's border the skin eases back to the sweeps and the control points
    need not lie on it), and the crease curves run over the palm (within 10% of the palm
    width of a skin vertex)."""
    from scipy.spatial import cKDTree

    stage = Usd.Stage.Open(str(demo_dir / "hand_fist_baked.usdc"))
    mesh = _mesh(stage)
    rig = usdhand.read_rig(mesh.GetPrim())
    frames = list(mesh.GetPointsAttr().GetTimeSamples())
    root = guides_path(mesh.GetPath())
    prims = {n: stage.GetPrimAtPath(root.AppendChild(n))
             for n in ("palmSurface", "palmPoints", "creaseCurves")}
    assert prims["palmSurface"].IsA(UsdGeom.Mesh)
    assert prims["palmPoints"].IsA(UsdGeom.Points)
    assert prims["creaseCurves"].IsA(UsdGeom.BasisCurves)
    for prim in prims.values():
        geom = UsdGeom.PointBased(prim)
        assert UsdGeom.Imageable(prim).ComputePurpose() == UsdGeom.Tokens.guide
        assert list(geom.GetPointsAttr().GetTimeSamples()) == frames
    w = rig.frame.palm_width
    blend = np.zeros(rig.n_points)
    blend[rig.palm.vertices] = rig.palm.blend
    driven = (blend[rig.palm.host_triangles] >= 0.99).all(axis=1)
    assert driven.sum() >= 4 and driven[rig.palm.changeable].any()
    for t in (frames[0], frames[len(frames) // 2], frames[-1]):
        skin = np.array(mesh.GetPointsAttr().Get(t), dtype=np.float64)
        grid = np.array(UsdGeom.PointBased(prims["palmPoints"]).GetPointsAttr().Get(t))
        on_skin = rig.palm.grid_on(skin)
        assert np.linalg.norm(grid - on_skin, axis=1)[driven].max() < 0.02 * w, t
        crease = np.array(UsdGeom.PointBased(prims["creaseCurves"]).GetPointsAttr().Get(t))
        assert cKDTree(skin).query(crease)[0].max() < 0.1 * w, t
    # the bake's guides (from the stack's own sweep output) equal a fresh evaluation
    from usdhand.usd.poseio import read_pose

    last = frames[-1]
    fresh = guide_points(rig, read_pose(mesh.GetPrim(), [last], rig))
    for name, prim in prims.items():
        baked = np.array(UsdGeom.PointBased(prim).GetPointsAttr().Get(last))
        np.testing.assert_allclose(baked, fresh[name][0], atol=1e-5 * rig.frame.length)


def test_guides_on_the_real_hand(glb_path, tmp_path):
    rigged, anim, baked = tmp_path / "r.usda", tmp_path / "a.usda", tmp_path / "b.usdc"
    usdhand.rig_file(str(glb_path), str(rigged))
    usdhand.animate_file(str(rigged), "fist", str(anim), frames="1:4")
    usdhand.bake(str(anim), str(baked))
    stage = Usd.Stage.Open(str(baked))
    mesh = _mesh(stage)
    root = stage.GetPrimAtPath(guides_path(mesh.GetPath()))
    assert UsdGeom.Imageable(root).ComputePurpose() == UsdGeom.Tokens.guide
    curves = UsdGeom.BasisCurves(root.GetChild("sweepCurves"))
    assert list(curves.GetPointsAttr().GetTimeSamples()) == [1.0, 2.0, 3.0, 4.0]
    rig = usdhand.read_rig(mesh.GetPrim())
    pts = np.array(curves.GetPointsAttr().Get(4.0), dtype=np.float64)
    skin = np.array(mesh.GetPointsAttr().Get(4.0), dtype=np.float64)
    for finger in FINGERS:
        assert_inside_finger(rig, skin, pts, finger)


def test_bake_of_a_rig_without_guides_still_works(demo_dir, tmp_path):
    """Layers rigged before guides existed: bake animates what is there (nothing)."""
    from pxr import Sdf

    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.subLayerPaths.append(str(demo_dir / "hand_fist.usda"))
    stage = Usd.Stage.Open(layer)
    mesh = _mesh(stage)
    stage.GetPrimAtPath(guides_path(mesh.GetPath())).SetActive(False)
    src = tmp_path / "noguides.usda"
    layer.Export(str(src))
    out = tmp_path / "b.usdc"
    usdhand.bake(str(src), str(out), frames="1:3")
    baked = Usd.Stage.Open(str(out))
    assert len(_mesh(baked).GetPointsAttr().GetTimeSamples()) == 3
    assert not baked.GetPrimAtPath(guides_path(mesh.GetPath())).IsActive()


@pytest.mark.parametrize("kind", [k.name for k in GUIDE_KINDS])
def test_guide_points_shapes(sample_rig, kind):
    angles = np.zeros((3, len(DOF_NAMES)))
    angles[:, DOF_NAMES.index("index_mp_abd")] = [0, 30, 60]
    pts = guide_points(sample_rig, angles)[kind]
    assert pts.ndim == 3 and pts.shape[0] == 3 and pts.shape[2] == 3
    assert np.all(np.isfinite(pts))
    assert np.abs(pts[2] - pts[0]).max() > 0  # the pose moves it
