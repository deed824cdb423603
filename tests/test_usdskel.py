"""The UsdSkel importer (usdhand.io.usdskel) and the asset writer: write, validate, read
back."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from gltf_writer import doc_for, pack
from hand_files import (
    IDX,
    assert_same_asset,
    dense_skin,
    restrict_skeleton,
    save,
    synthetic_asset,
    validation_errors,
)

from usdhand.anatomy import JOINT_NAMES
from usdhand.io.gltf import read_gltf
from usdhand.io.loaders import load_hand
from usdhand.io.usdskel import find_hand_mesh, read_usdskel

pxr = pytest.importorskip("pxr")
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt  # noqa: E402

from usdhand.usd.assetio import joint_paths, new_stage_for, write_asset  # noqa: E402


# ---------------------------------------------------------------------------------------------
# UsdSkel: write, validate, read back
# ---------------------------------------------------------------------------------------------
def test_usd_round_trip_real(right, tmp_path):
    path = save(right, tmp_path / "hand.usda")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        back = read_usdskel(path)
    assert_same_asset(right, back)
    np.testing.assert_allclose(back.joint_matrices, right.joint_matrices, atol=1e-9)
    np.testing.assert_allclose(back.normals, right.normals, atol=1e-6)
    np.testing.assert_allclose(back.uvs, right.uvs, atol=1e-6)
    assert back.name == right.name and back.source == str(path)
    assert find_hand_mesh(Usd.Stage.Open(str(path))).GetPath() == Sdf.Path("/Hand/r_handMeshNode")
    assert back.source_joint_names == joint_paths()
    assert load_hand(path).points.shape == right.points.shape
    # the written layout
    stage = Usd.Stage.Open(str(path))
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Hand")
    assert stage.GetDefaultPrim().IsA(UsdSkel.Root)
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Hand/r_handMeshNode"))
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
    assert mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.rightHanded
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    assert st.GetTypeName() == Sdf.ValueTypeNames.TexCoord2fArray
    assert st.GetInterpolation() == UsdGeom.Tokens.vertex
    ext = np.array(mesh.GetExtentAttr().Get())
    np.testing.assert_allclose(ext, [right.points.min(0), right.points.max(0)], atol=1e-7)
    binding = UsdSkel.BindingAPI(mesh)
    assert binding.GetJointIndicesPrimvar().GetElementSize() == right.skin_indices.shape[1]
    assert binding.GetGeomBindTransformAttr().Get() == Gf.Matrix4d(1)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Hand/Skeleton"))
    assert list(skel.GetJointsAttr().Get())[:3] == ["wrist", "wrist/thumb_cmc",
                                                    "wrist/thumb_cmc/thumb_mp"]
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 1
    assert validation_errors(stage) == []


def test_usdskel_rest_pose_reproduces_points(right, tmp_path):
    path = save(right, tmp_path / "hand.usdc")
    stage = Usd.Stage.Open(str(path))
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath("/Hand"))
    cache.Populate(root, Usd.TraverseInstanceProxies())
    (binding,) = cache.ComputeSkelBindings(root, Usd.TraverseInstanceProxies())
    skel_query = cache.GetSkelQuery(binding.GetSkeleton())
    (skinning,) = binding.GetSkinningTargets()
    xforms = skel_query.ComputeSkinningTransforms(Usd.TimeCode.Default())
    points = Vt.Vec3fArray(UsdGeom.Mesh(skinning.GetPrim()).GetPointsAttr().Get())
    assert skinning.ComputeSkinnedPoints(xforms, points, Usd.TimeCode.Default())
    np.testing.assert_allclose(np.asarray(points), right.points, atol=1e-6)
    # restTransforms and bindTransforms agree: skel-space rest = bind
    rest_world = np.array(skel_query.ComputeJointSkelTransforms(Usd.TimeCode.Default(), True))
    np.testing.assert_allclose(rest_world, right.joint_matrices, atol=1e-9)


def test_usd_round_trip_synthetic_without_skin(tmp_path):
    asset = synthetic_asset()
    path = save(asset, tmp_path / "synthetic.usda")
    back = read_usdskel(path)
    assert_same_asset(asset, back, skin=False)
    assert back.skin_indices is None and back.skin_weights is None and back.uvs is None
    assert back.name == "synthetic_hand" and back.side == "left"
    m = back.joint_matrices
    np.testing.assert_allclose(m[:, :3, :3] @ np.transpose(m[:, :3, :3], (0, 2, 1)),
                               np.broadcast_to(np.eye(3), (25, 3, 3)), atol=1e-9)
    assert np.all(np.linalg.det(m[:, :3, :3]) > 0.999)
    # +Y along the bone to the child, tips along the parent bone
    for child, joint in ((IDX["index_pip"], IDX["index_mp"]), (IDX["index_tip"], IDX["index_dip"])):
        bone = asset.joint_positions[child] - asset.joint_positions[joint]
        np.testing.assert_allclose(m[joint, 1, :3], bone / np.linalg.norm(bone), atol=1e-9)
    np.testing.assert_allclose(m[IDX["index_tip"], 1, :3], m[IDX["index_dip"], 1, :3], atol=1e-9)
    stage = Usd.Stage.Open(str(path))
    mesh = stage.GetPrimAtPath("/Hand/synthetic_hand")
    rel = UsdSkel.BindingAPI(mesh).GetSkeletonRel().GetTargets()
    assert rel == [Sdf.Path("/Hand/Skeleton")]
    assert not UsdSkel.BindingAPI(mesh).GetJointIndicesPrimvar().HasAuthoredValue()
    assert validation_errors(stage) == []
    # with a skin: single influence, rest pose still reproduces (Z-up, centimeters too)
    skinned = synthetic_asset(skin=True)
    skinned.up_axis, skinned.meters_per_unit = "Z", 0.01
    back2 = read_usdskel(save(skinned, tmp_path / "synthetic_skin.usda"))
    assert_same_asset(skinned, back2)


def test_new_stage_for_in_memory():
    asset = synthetic_asset()
    asset.up_axis, asset.meters_per_unit = "Z", 0.01
    stage = new_stage_for(asset)
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Hand")
    # a nested root, on a stage that already has a defaultPrim
    mesh = write_asset(stage, asset, "/World/Left")
    assert mesh.GetPath() == Sdf.Path("/World/Left/synthetic_hand")
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Hand")


def test_usd_joint_map_override(right, tmp_path):
    path = save(right, tmp_path / "renamed.usda")
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Hand/Skeleton"))
    renamed = ["/".join(f"J{JOINT_NAMES.index(c)}" for c in t.split("/"))
               for t in skel.GetJointsAttr().Get()]
    skel.GetJointsAttr().Set(Vt.TokenArray(renamed))
    skel.GetJointNamesAttr().Clear()
    stage.GetRootLayer().Save()
    with pytest.raises(ValueError, match=r"/Hand/Skeleton.*missing canonical joint.*wrist"):
        read_usdskel(path)
    jm = tmp_path / "map.json"
    jm.write_text(json.dumps({c: f"J{i}" for i, c in enumerate(JOINT_NAMES)}))
    back = load_hand(path, joint_map=jm)
    assert_same_asset(right, back)
    assert back.source_joint_names[IDX["index_mp"]] == "J0/J5/J6"


def test_skeleton_missing_ring_is_rejected(tmp_path):
    path = save(synthetic_asset(), tmp_path / "no_ring.usda")
    restrict_skeleton(path, {j for j in JOINT_NAMES if j.startswith("ring")})
    with pytest.raises(ValueError) as err:
        read_usdskel(path)
    msg = str(err.value)
    assert "/Hand/Skeleton" in msg and str(path) in msg
    assert "ring_cmc, ring_mp, ring_pip, ring_dip, ring_tip" in msg


def test_missing_fingertip_is_extrapolated(right, tmp_path):
    path = save(right, tmp_path / "no_tip.usda")
    restrict_skeleton(path, {"index_tip", "thumb_tip"})
    with pytest.warns(UserWarning) as record:
        back = read_usdskel(path)
    messages = " ".join(str(w.message) for w in record)
    assert "no index_tip joint" in messages and "no thumb_tip joint" in messages
    # The extrapolated tip sits where the skin ends along the distal bone. WebXR's tip joints
    # are the centres of fingertip spheres, about 1 cm inside the skin, so the guess is farther
    # out than the true joint, but on the finger's axis and at the mesh surface. On the axis:
    # along the parent bone, so off the true tip by the rest bend of the DIP/IP joint (the real
    # hand's thumb IP: 10.0 degrees; the generated hand's: 14.1, its sample thumb is flexed).
    def angle(a, b):
        return np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))

    for tip, dip, pip in (("index_tip", "index_dip", "index_pip"),
                          ("thumb_tip", "thumb_ip", "thumb_mp")):
        guess, true = back.joint_positions[IDX[tip]], right.joint_positions[IDX[tip]]
        base = right.joint_positions[IDX[dip]]
        reach, true_reach = np.linalg.norm(guess - base), np.linalg.norm(true - base)
        assert true_reach < reach < 2.5 * true_reach
        bend = angle(base - right.joint_positions[IDX[pip]], true - base)
        assert bend < 15.0  # a rest pose: the digit nearly straight
        assert angle(guess - base, true - base) < bend + 0.5
        assert np.linalg.norm(right.points - guess, axis=1).min() < 0.004
        assert back.source_joint_names[IDX[tip]] == ""
    np.testing.assert_allclose(dense_skin(back), dense_skin(right), atol=1e-6)
    # without skin: 0.8 x the parent bone
    syn = synthetic_asset()
    path2 = save(syn, tmp_path / "no_tip_syn.usda")
    restrict_skeleton(path2, {"middle_tip"})
    with pytest.warns(UserWarning, match="0.8"):
        back2 = read_usdskel(path2)
    p = syn.joint_positions
    bone = p[IDX["middle_dip"]] - p[IDX["middle_pip"]]
    np.testing.assert_allclose(back2.joint_positions[IDX["middle_tip"]],
                               p[IDX["middle_dip"]] + 0.8 * bone, atol=1e-9)


def test_mesh_transform_and_geom_bind(right, tmp_path):
    """A mesh with its own xform: points come back in the bind (world) space."""
    path = save(right, tmp_path / "xf.usda")
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Hand/r_handMeshNode"))
    xf = Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d(0, 0, 1), 30)) * \
        Gf.Matrix4d().SetTranslate(Gf.Vec3d(0.1, -0.2, 0.05))
    t = np.array(xf)
    UsdGeom.Xformable(mesh).AddTransformOp().Set(xf)
    local = (np.c_[right.points, np.ones(len(right.points))] @ np.linalg.inv(t))[:, :3]
    mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(local.astype(np.float32)))
    mesh.GetNormalsAttr().Set(Vt.Vec3fArray.FromNumpy(
        (right.normals @ np.linalg.inv(t[:3, :3])).astype(np.float32)))
    UsdSkel.BindingAPI(mesh).GetGeomBindTransformAttr().Set(xf)
    stage.GetRootLayer().Save()
    back = read_usdskel(path)
    np.testing.assert_allclose(back.points, right.points, atol=1e-6)
    np.testing.assert_allclose(back.normals, right.normals, atol=1e-5)
    np.testing.assert_allclose(back.joint_positions, right.joint_positions, atol=1e-9)


def test_face_varying_primvars(tmp_path):
    asset = synthetic_asset()
    rng = np.random.default_rng(1)
    asset.uvs = rng.random((len(asset.points), 2))
    path = save(asset, tmp_path / "fv.usda")
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Hand/synthetic_hand"))
    idx = np.asarray(asset.face_indices)
    from usdhand.geometry.mesh import vertex_normals

    vn = vertex_normals(asset.points, asset.triangles)
    mesh.GetNormalsAttr().Set(Vt.Vec3fArray.FromNumpy(vn[idx].astype(np.float32)))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.faceVarying)
    st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
    st.SetInterpolation(UsdGeom.Tokens.faceVarying)
    st.Set(Vt.Vec2fArray.FromNumpy(asset.uvs[idx].astype(np.float32)))
    stage.GetRootLayer().Save()
    back = read_usdskel(path)
    np.testing.assert_allclose(back.normals, vn, atol=1e-6)
    np.testing.assert_allclose(back.uvs, asset.uvs, atol=1e-6)
    seams = asset.uvs[idx].copy()
    seams[0] += 0.5  # one corner disagrees: no per-vertex st exists
    st.Set(Vt.Vec2fArray.FromNumpy(seams.astype(np.float32)))
    stage.GetRootLayer().Save()
    with pytest.warns(UserWarning, match="faceVarying"):
        assert read_usdskel(path).uvs is None


def test_usd_mesh_selection_errors(tmp_path):
    empty = tmp_path / "empty.usda"
    empty_stage = Usd.Stage.CreateNew(str(empty))
    empty_stage.GetRootLayer().Save()
    with pytest.raises(ValueError, match=r"empty\.usda: no UsdGeom\.Mesh found"):
        read_usdskel(empty)
    two = tmp_path / "two.usda"
    stage = new_stage_for(synthetic_asset(skin=True), two)
    other = synthetic_asset(skin=True)
    other.name = "second"
    write_asset(stage, other, "/Other")
    stage.GetRootLayer().Save()
    with pytest.raises(ValueError,
                       match=r"several skinned meshes.*/Hand/synthetic_hand.*/Other/second"):
        read_usdskel(two)
    assert read_usdskel(two, prim_path="/Other/second").name == "second"
    assert find_hand_mesh(Usd.Stage.Open(str(two)), "/Other/second").GetName() == "second"
    with pytest.raises(ValueError, match="several skinned meshes"):
        find_hand_mesh(Usd.Stage.Open(str(two)))
    with pytest.raises(ValueError, match="not a UsdGeom.Mesh"):
        read_usdskel(two, prim_path="/Other/Skeleton")
    # not a hand at all
    robot = tmp_path / "robot.usda"
    stage = Usd.Stage.CreateNew(str(robot))
    root = UsdSkel.Root.Define(stage, "/Robot")
    skel = UsdSkel.Skeleton.Define(stage, "/Robot/Skel")
    skel.CreateJointsAttr(["base", "base/arm"])
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1), Gf.Matrix4d(1)]))
    mesh = UsdGeom.Mesh.Define(stage, "/Robot/Body")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2])
    UsdSkel.BindingAPI.Apply(mesh.GetPrim()).CreateSkeletonRel().SetTargets([skel.GetPath()])
    del root
    stage.GetRootLayer().Save()
    with pytest.raises(ValueError, match=r"/Robot/Skel.*wrist, thumb_cmc"):
        load_hand(robot)


def test_left_hand_through_usd(right, tmp_path):
    doc, blob = doc_for(right, mirror=True, mesh_node="l_handMeshNode")
    left = read_gltf(pack(tmp_path / "left.glb", doc, blob))
    back = read_usdskel(save(left, tmp_path / "left.usdc"))
    assert back.side == "left"
    assert_same_asset(left, back)



def test_usd_extra_joints_and_joint_order(right, tmp_path):
    """Non-hand joints (a root above the wrist, a helper under index_mp) and skel:joints."""
    path = save(right, tmp_path / "extra.usda")
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Hand/Skeleton"))
    tokens = [str(t) for t in skel.GetJointsAttr().Get()]
    bind = np.array(skel.GetBindTransformsAttr().Get())
    helper = "root/" + tokens[IDX["index_mp"]] + "/helper"
    new_tokens = ["root"] + ["root/" + t for t in tokens] + [helper]
    new_bind = np.concatenate([np.eye(4)[None], bind, bind[IDX["index_mp"]][None]])
    skel.GetJointsAttr().Set(Vt.TokenArray(new_tokens))
    skel.GetJointNamesAttr().Clear()
    skel.GetBindTransformsAttr().Set(Vt.Matrix4dArray.FromNumpy(new_bind))
    skel.GetRestTransformsAttr().Clear()
    # influences written against a shuffled joint order given by skel:joints on the mesh
    rng = np.random.default_rng(0)
    order = rng.permutation(len(new_tokens))  # order[k] = skeleton index of local joint k
    local_of = np.argsort(order)
    ji = right.skin_indices.astype(np.int64) + 1  # canonical -> new skeleton index
    jw = right.skin_weights.copy()
    n = len(right.points)
    ji = np.concatenate([ji, np.zeros((n, 2), np.int64)], axis=1)
    jw = np.concatenate([jw, np.zeros((n, 2))], axis=1)
    ji[:50, -2], jw[:50, -2] = 0, 0.25  # root
    ji[50:90, -1], jw[50:90, -1] = len(new_tokens) - 1, 0.5  # helper
    jw /= jw.sum(1, keepdims=True)
    mesh = stage.GetPrimAtPath("/Hand/r_handMeshNode")
    api = UsdSkel.BindingAPI(mesh)
    api.CreateJointsAttr(Vt.TokenArray([new_tokens[i] for i in order]))
    api.CreateJointIndicesPrimvar(False, 6).Set(
        Vt.IntArray.FromNumpy(local_of[ji].astype(np.int32).ravel()))
    api.CreateJointWeightsPrimvar(False, 6).Set(Vt.FloatArray.FromNumpy(
        jw.astype(np.float32).ravel()))
    stage.GetRootLayer().Save()
    with pytest.warns(UserWarning, match=r"root.*helper|helper.*root"):
        back = read_usdskel(path)
    expect = np.zeros((n, 25))
    canon = np.where(ji == 0, 0, np.where(ji == len(new_tokens) - 1, IDX["index_mp"], ji - 1))
    np.add.at(expect, (np.repeat(np.arange(n), 6), canon.ravel()), jw.ravel())
    np.testing.assert_allclose(dense_skin(back), expect, atol=1e-6)
    np.testing.assert_allclose(back.joint_positions, right.joint_positions, atol=1e-9)
    assert back.source_joint_names[0] == "root/wrist"


def test_usdz_package(tmp_path):
    from pxr import UsdUtils

    usdc = save(synthetic_asset(skin=True), tmp_path / "hand.usdc")
    usdz = tmp_path / "hand.usdz"
    assert UsdUtils.CreateNewUsdzPackage(str(usdc), str(usdz))
    a = load_hand(usdz)
    assert a.points.shape == synthetic_asset().points.shape and a.side == "left"
