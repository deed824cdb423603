"""Importers: glTF/GLB, UsdSkel (write + read back), joint-name mapping, the loader registry."""
from __future__ import annotations

import copy
import json
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from gltf_writer import GENERATED_VERTICES, WEBXR, doc_for, gltf_doc, pack, trs_world_positions

from usdhand.anatomy import JOINT_NAMES, chain, joint_parents
from usdhand.io.asset import HandAsset
from usdhand.io.gltf import read_gltf
from usdhand.io.jointmap import (
    DEFAULT_ALIASES,
    detect_side,
    load_joint_map,
    match_joints,
    missing_joints,
    split_side,
)
from usdhand.io.loaders import load_hand, supported_extensions
from usdhand.io.usdskel import find_hand_mesh, read_usdskel

pxr = pytest.importorskip("pxr")
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdValidation, Vt  # noqa: E402

from usdhand.usd.assetio import joint_paths, new_stage_for, write_asset  # noqa: E402

IDX = {n: i for i, n in enumerate(JOINT_NAMES)}


# ---------------------------------------------------------------------------------------------
# helpers: dense skin, stage editing (the glTF writer is tests/gltf_writer.py)
# ---------------------------------------------------------------------------------------------
def dense_skin(asset: HandAsset) -> np.ndarray:
    d = np.zeros((len(asset.points), len(JOINT_NAMES)))
    k = asset.skin_indices.shape[1]
    np.add.at(d, (np.repeat(np.arange(len(asset.points)), k), asset.skin_indices.ravel()),
              asset.skin_weights.ravel())
    return d


def validation_errors(stage) -> list[str]:
    ctx = UsdValidation.ValidationContext(
        UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return sorted(f"{e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(stage))


def save(asset: HandAsset, path: Path) -> Path:
    stage = new_stage_for(asset, path)
    stage.GetRootLayer().Save()
    return path


def restrict_skeleton(path: Path, drop: set[str]) -> None:
    """Remove canonical joints ``drop`` from the written Skeleton (and remap influences)."""
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Hand/Skeleton"))
    tokens = list(skel.GetJointsAttr().Get())
    keep = [i for i, t in enumerate(tokens) if t.split("/")[-1] not in drop]
    new_index = np.full(len(tokens), -1)
    new_index[keep] = np.arange(len(keep))
    skel.GetJointsAttr().Set(Vt.TokenArray([tokens[i] for i in keep]))
    skel.GetJointNamesAttr().Set(Vt.TokenArray([tokens[i].split("/")[-1] for i in keep]))
    for attr in (skel.GetBindTransformsAttr(), skel.GetRestTransformsAttr()):
        m = np.array(attr.Get())
        attr.Set(Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(m[keep])))
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh) and prim.HasAPI(UsdSkel.BindingAPI):
            api = UsdSkel.BindingAPI(prim)
            pv = api.GetJointIndicesPrimvar()
            if pv and pv.HasAuthoredValue():
                ji = np.array(pv.Get())
                w = np.array(api.GetJointWeightsPrimvar().Get())
                assert np.all(new_index[ji[w > 0]] >= 0), "dropping weighted joints"
                pv.Set(Vt.IntArray.FromNumpy(np.maximum(new_index[ji], 0).astype(np.int32)))
    stage.GetRootLayer().Save()


def synthetic_asset(skin=False) -> HandAsset:
    """A small made-up hand: a straight-finger skeleton and a box per bone."""
    spread = {"thumb": -0.035, "index": -0.02, "middle": 0.0, "ring": 0.02, "little": 0.04}
    lengths = {"thumb": [0.0, 0.03, 0.035, 0.03, 0.025],
               "index": [0.0, 0.02, 0.06, 0.04, 0.025, 0.02]}
    pos = {"wrist": np.zeros(3)}
    for f, x in spread.items():
        steps = lengths.get(f, lengths["index"])
        y = 0.0
        for j, step in zip(chain(f), steps[1:]):
            y += step
            pos[j] = np.array([x * (1 + y * 5), y, 0.004 * (f == "thumb")])
    joints = np.array([pos[n] for n in JOINT_NAMES])
    pts, faces = [], []
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    owner = []
    for i, par in enumerate(joint_parents()):
        if par < 0:
            continue
        c = 0.5 * (joints[i] + joints[par])
        base = len(pts) * 8
        pts.append(c + cube * 0.004)
        faces += [[base + q for q in quad] for quad in quads]
        owner += [par] * 8
    points = np.concatenate(pts)
    asset = HandAsset(points=points, face_counts=np.full(len(faces), 4, np.int32),
                      face_indices=np.array(faces, np.int32).ravel(), joint_positions=joints,
                      side="left", name="synthetic_hand", source="test")
    if skin:
        asset.skin_indices = np.array(owner, np.int32)[:, None]
        asset.skin_weights = np.ones((len(points), 1))
    return asset


@pytest.fixture(scope="module")
def right(glb_path):
    """Each skinned glTF hand (the generated one, and the real one when present)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a real asset must import without any warning
        return read_gltf(glb_path)


def welded_edge_uses(asset: HandAsset) -> tuple[int, np.ndarray]:
    """(distinct positions, how many triangles use each edge of the mesh welded by position)."""
    from usdhand.geometry.mesh import weld

    welded, rep = weld(asset.points)
    t = welded[asset.triangles]
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    return len(rep), np.unique(e, axis=0, return_counts=True)[1]


# ---------------------------------------------------------------------------------------------
# the skinned GLB hands
# ---------------------------------------------------------------------------------------------
def test_real_glb_geometry(right, glb_path):
    n, t = len(right.points), len(right.face_counts)
    assert right.points.shape == (n, 3) and n >= 1000
    assert np.all(right.face_counts == 3)
    assert right.triangles.shape == (t, 3)
    assert right.face_indices.min() >= 0 and right.face_indices.max() < n
    assert right.normals.shape == (n, 3)
    np.testing.assert_allclose(np.linalg.norm(right.normals, axis=1), 1.0, atol=1e-6)
    assert right.uvs.shape == (n, 2) and right.uvs.min() >= 0 and right.uvs.max() <= 1
    assert right.meters_per_unit == 1.0 and right.up_axis == "Y"
    assert right.side == "right"
    assert right.name == "r_handMeshNode"
    assert right.source == str(glb_path)
    from usdhand.geometry.mesh import signed_volume

    assert signed_volume(right.points, right.triangles) > 0  # outward-facing winding
    # split along UV seams, and closed and manifold once welded by position
    distinct, uses = welded_edge_uses(right)
    assert distinct < n
    assert np.all(uses == 2)


def test_generated_glb_is_the_sample_hand_split_at_seams(generated_glb_asset):
    distinct, _ = welded_edge_uses(generated_glb_asset)
    assert distinct == GENERATED_VERTICES
    assert len(generated_glb_asset.points) > 1.1 * GENERATED_VERTICES  # a real seam, not a few
    assert len(generated_glb_asset.face_counts) == 2 * GENERATED_VERTICES - 4  # genus 0


def test_real_glb_counts(shared_glb_asset):
    """Facts of the WebXR generic hand file."""
    a = shared_glb_asset
    assert a.points.shape == (1360, 3) and len(a.face_counts) == 2314
    distinct, uses = welded_edge_uses(a)
    assert distinct == 1159 and np.all(uses == 2)
    span = np.linalg.norm(a.joint_positions[IDX["middle_tip"]] - a.joint_positions[0])
    assert span == pytest.approx(0.178, abs=0.002)


def test_real_glb_joints(right, glb_path):
    assert right.source_joint_names == [WEBXR[c] for c in JOINT_NAMES]
    assert right.joint_positions.shape == (25, 3) and right.joint_matrices.shape == (25, 4, 4)
    np.testing.assert_allclose(right.joint_matrices[:, 3, :3], right.joint_positions)
    np.testing.assert_allclose(right.joint_matrices[:, :3, 3], 0, atol=1e-9)
    trs = trs_world_positions(glb_path)
    expect = np.array([trs[WEBXR[c]] for c in JOINT_NAMES])
    np.testing.assert_allclose(right.joint_positions, expect, atol=1e-5)
    span = np.linalg.norm(right.joint_positions[IDX["middle_tip"]] - right.joint_positions[0])
    assert 0.15 < span < 0.22  # an adult hand, in metres
    lo, hi = right.points.min(0), right.points.max(0)
    assert np.all(right.joint_positions >= lo - 0.01) and np.all(right.joint_positions <= hi + 0.01)


def test_real_glb_skin(right):
    n, k = len(right.points), right.skin_indices.shape[1]
    assert right.skin_weights.shape == (n, k) and 1 <= k <= 8
    assert right.skin_indices.min() >= 0 and right.skin_indices.max() < 25
    np.testing.assert_allclose(right.skin_weights.sum(axis=1), 1.0, atol=1e-9)
    assert right.skin_weights.min() >= 0
    assert np.all(np.diff(right.skin_weights, axis=1) <= 0)  # heaviest first
    per_joint = dense_skin(right).sum(axis=0)
    assert per_joint[IDX["index_mp"]] > 10 and per_joint[IDX["wrist"]] > 10


def test_left_hand_mirrored_glb(right, tmp_path):
    names = [n for n in right.source_joint_names]
    doc, blob = doc_for(right, mirror=True, names=names, mesh_node="l_handMeshNode")
    path = pack(tmp_path / "mirrored.glb", doc, blob)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        left = read_gltf(path)
    assert left.side == "left"
    mirror = np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(left.joint_positions, right.joint_positions * mirror, atol=1e-6)
    np.testing.assert_allclose(left.points, right.points * mirror, atol=1e-7)
    np.testing.assert_allclose(left.normals, right.normals * mirror, atol=1e-6)
    np.testing.assert_array_equal(left.triangles, right.triangles[:, [0, 2, 1]])
    np.testing.assert_allclose(left.uvs, right.uvs, atol=1e-7)
    np.testing.assert_allclose(dense_skin(left), dense_skin(right), atol=1e-6)
    assert np.linalg.det(left.joint_matrices[:, :3, :3]).min() > 0.99  # proper rotations
    from usdhand.geometry.mesh import signed_volume

    assert signed_volume(left.points, left.triangles) == pytest.approx(
        signed_volume(right.points, right.triangles), rel=1e-5)
    # the side also comes from the file name, or a tag on the joints
    doc2, blob2 = doc_for(right, mirror=True, mesh_node="Mesh")
    assert read_gltf(pack(tmp_path / "hand_left.glb", doc2, blob2)).side == "left"
    doc3, blob3 = doc_for(right, mirror=True, mesh_node="Mesh",
                          names=[f"{n}_L" for n in names])
    left3 = read_gltf(pack(tmp_path / "x.glb", doc3, blob3))
    assert left3.side == "left" and left3.source_joint_names[0] == "wrist_L"
    doc4, blob4 = doc_for(right, mesh_node="Mesh")
    assert read_gltf(pack(tmp_path / "x4.glb", doc4, blob4)).side is None


@pytest.mark.parametrize("kind", ["embedded", "external"])
def test_gltf_text_variants(right, tmp_path, kind):
    doc, blob = doc_for(right, mesh_node="r hand.001")
    a = read_gltf(pack(tmp_path / "hand.gltf", doc, blob, kind))
    assert a.name == "r_hand_001"  # a valid USD identifier
    np.testing.assert_allclose(a.points, right.points, atol=1e-7)
    np.testing.assert_array_equal(a.face_indices, right.face_indices)
    np.testing.assert_allclose(a.joint_matrices, right.joint_matrices, atol=1e-6)
    np.testing.assert_allclose(dense_skin(a), dense_skin(right), atol=1e-6)
    assert a.side == "right"


def test_gltf_stride_normalized_weights_sets_and_primitives(right, tmp_path):
    ji = np.concatenate([right.skin_indices, np.zeros_like(right.skin_indices)], axis=1)
    jw = np.concatenate([right.skin_weights, np.zeros_like(right.skin_weights)], axis=1)
    asset = copy.copy(right)
    asset.skin_indices, asset.skin_weights = ji, jw  # 8 influences: JOINTS_0 and JOINTS_1
    doc, blob = doc_for(asset, interleave=True, weights_u8=True, primitives=2)
    assert "JOINTS_1" in doc["meshes"][0]["primitives"][0]["attributes"]
    assert doc["bufferViews"][0]["byteStride"] == 24
    a = read_gltf(pack(tmp_path / "h.glb", doc, blob))
    n = len(right.points)
    assert a.points.shape == (2 * n, 3)  # two primitives, each with its own copy of the vertices
    np.testing.assert_allclose(a.points[n:], right.points, atol=1e-7)
    np.testing.assert_allclose(a.normals[:n], right.normals, atol=1e-6)
    tris = a.triangles
    half = len(np.array_split(np.arange(len(right.triangles)), 2)[0])
    np.testing.assert_array_equal(tris[:half], right.triangles[:half])
    np.testing.assert_array_equal(tris[half:], right.triangles[half:] + n)
    np.testing.assert_allclose(a.skin_weights.sum(1), 1.0, atol=1e-9)
    np.testing.assert_allclose(dense_skin(a)[:n], dense_skin(right), atol=3 / 255)


def test_gltf_sparse_accessor(right, tmp_path):
    doc, blob = doc_for(right)
    blob = bytearray(blob) + b"\0" * (-len(blob) % 4)
    iv = len(blob)
    blob += struct.pack("<HH", 0, 5)
    vv = len(blob)
    blob += struct.pack("<6f", 1, 2, 3, 4, 5, 6)
    doc["bufferViews"] += [{"buffer": 0, "byteOffset": iv, "byteLength": 4},
                           {"buffer": 0, "byteOffset": vv, "byteLength": 24}]
    doc["buffers"][0]["byteLength"] = len(blob)
    pos = doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    nv = len(doc["bufferViews"])
    doc["accessors"][pos]["sparse"] = {"count": 2,
                                       "indices": {"bufferView": nv - 2, "componentType": 5123},
                                       "values": {"bufferView": nv - 1}}
    a = read_gltf(pack(tmp_path / "sparse.glb", doc, bytes(blob)))
    np.testing.assert_allclose(a.points[[0, 5]], [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_allclose(a.points[1:5], right.points[1:5], atol=1e-7)


def test_gltf_extra_root_joint_folds_into_wrist(right, tmp_path):
    names = right.source_joint_names + ["forearm"]
    world = np.concatenate([right.joint_matrices, np.eye(4)[None]], axis=0)
    n = len(right.points)
    ji = np.concatenate([right.skin_indices, np.zeros((n, 1), np.int32)], axis=1)
    jw = np.concatenate([right.skin_weights, np.zeros((n, 1))], axis=1)
    ji[:100, -1] = 25
    jw[:100, -1] = 0.5  # unnormalized on purpose: the importer renormalizes
    doc, blob = gltf_doc(right.points, right.triangles, names, world, ji, jw, right.normals)
    with pytest.warns(UserWarning, match="forearm"):
        a = read_gltf(pack(tmp_path / "root.glb", doc, blob))
    expect = dense_skin(right)
    expect[:100, 0] += 0.5
    expect /= expect.sum(1, keepdims=True)
    np.testing.assert_allclose(dense_skin(a), expect, atol=1e-6)


def test_gltf_joint_errors_and_overrides(right, tmp_path):
    names = list(right.source_joint_names)
    names[IDX["ring_tip"]] = "foo"
    names[IDX["ring_dip"]] = "bar"
    doc, blob = doc_for(right, names=names)
    path = pack(tmp_path / "renamed.glb", doc, blob)
    with pytest.raises(ValueError, match=r"ring_dip, ring_tip") as err:
        read_gltf(path)
    assert str(path) in str(err.value)
    a = read_gltf(path, joint_map={"ring_tip": "foo", "ring_dip": "Armature/bar"})
    np.testing.assert_allclose(a.joint_positions, right.joint_positions)
    jm = tmp_path / "map.json"
    jm.write_text(json.dumps({"ring_tip": "FOO", "ring_dip": "bar"}))
    b = load_hand(path, joint_map=jm)
    np.testing.assert_allclose(b.joint_positions, right.joint_positions)
    assert b.source_joint_names[IDX["ring_tip"]] == "foo"


def test_gltf_several_skinned_meshes(right, tmp_path):
    doc, blob = doc_for(right, mesh_node="handA")
    doc["nodes"].append({"name": "handB", "mesh": 0, "skin": 0})
    doc["nodes"][-2]["children"].append(len(doc["nodes"]) - 1)  # Armature is the last-but-one
    path = pack(tmp_path / "two.glb", doc, blob)
    with pytest.raises(ValueError, match=r"handA.*handB"):
        read_gltf(path)
    assert read_gltf(path, mesh_node="handB").name == "handB"
    assert load_hand(path, prim_path="handA").name == "handA"


def test_gltf_unskinned_mesh_uses_node_transform(right, tmp_path):
    t = np.eye(4)
    t[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])  # row-vector: rotate about z
    t[3, :3] = [0.1, 0.2, 0.3]
    local = np.c_[right.points, np.ones(len(right.points))] @ np.linalg.inv(t)
    doc, blob = gltf_doc(local[:, :3], right.triangles, right.source_joint_names,
                         right.joint_matrices, normals=right.normals @ t[:3, :3].T,
                         skinned=False, mesh_matrix=t)
    a = read_gltf(pack(tmp_path / "static.glb", doc, blob))
    assert a.skin_indices is None and a.skin_weights is None
    np.testing.assert_allclose(a.points, right.points, atol=1e-6)
    np.testing.assert_allclose(a.normals, right.normals, atol=1e-6)
    np.testing.assert_allclose(a.joint_positions, right.joint_positions, atol=1e-6)


def test_gltf_triangle_mode_only(tmp_path):
    pts = np.eye(3)
    doc, blob = gltf_doc(pts, [[0, 1, 2]], ["wrist"], [np.eye(4)], skinned=False)
    doc["meshes"][0]["primitives"][0]["mode"] = 1
    with pytest.raises(ValueError, match="LINES.*TRIANGLES"):
        read_gltf(pack(tmp_path / "lines.glb", doc, blob))


# ---------------------------------------------------------------------------------------------
# bad inputs
# ---------------------------------------------------------------------------------------------
def test_text_file_renamed_glb(tmp_path):
    p = tmp_path / "notes.glb"
    p.write_text("this is not a model\n")
    with pytest.raises(ValueError, match="not a glTF/GLB file") as err:
        load_hand(p)
    assert str(p) in str(err.value)
    q = tmp_path / "notes.gltf"
    q.write_text("{not json")
    with pytest.raises(ValueError, match="not a glTF/GLB file") as err:
        read_gltf(q)
    assert str(q) in str(err.value)
    r = tmp_path / "other.gltf"
    r.write_text(json.dumps({"hello": 1}))
    with pytest.raises(ValueError, match=r"other\.gltf: not a glTF"):
        read_gltf(r)


@pytest.mark.parametrize("cut", [10, 1000, 0.53, 0.99])
def test_truncated_glb(glb_path, tmp_path, cut):
    """Cut in the header, the JSON chunk, the binary chunk, near the end."""
    raw = glb_path.read_bytes()
    p = tmp_path / "cut.glb"
    p.write_bytes(raw[:cut if cut >= 1 else int(cut * len(raw))])
    with pytest.raises(ValueError) as err:
        load_hand(p)
    assert str(p) in str(err.value)


def test_truncated_buffer_names_accessor(right, tmp_path):
    doc, blob = doc_for(right)
    raw = bytearray(pack(tmp_path / "ok.glb", doc, blob).read_bytes())
    cut = bytes(raw[:-3000])  # keep the header honest so the accessors see the damage
    cut = cut[:8] + struct.pack("<I", len(cut)) + cut[12:]
    js_len = struct.unpack_from("<I", cut, 12)[0]
    bin_at = 20 + js_len
    cut = cut[:bin_at] + struct.pack("<I", len(cut) - bin_at - 8) + cut[bin_at + 4:]
    doc_json = json.loads(cut[20:20 + js_len])
    doc_json["buffers"][0]["byteLength"] = len(cut) - bin_at - 8
    p = pack(tmp_path / "short.glb", doc_json, cut[bin_at + 8:])
    with pytest.raises(ValueError, match=r"short\.glb: accessors\[\d+\]"):
        read_gltf(p)


def test_missing_and_unknown_files(tmp_path):
    missing = tmp_path / "nope.glb"
    with pytest.raises(FileNotFoundError, match="nope.glb: no such file"):
        load_hand(missing)
    with pytest.raises(FileNotFoundError, match="no such file"):
        read_usdskel(tmp_path / "nope.usda")
    odd = tmp_path / "hand.fbx"
    odd.write_text("x")
    with pytest.raises(ValueError, match=r"hand\.fbx.*\.glb.*\.usda") as err:
        load_hand(odd)
    assert ".gltf" in str(err.value) and ".usdz" in str(err.value)
    assert set(supported_extensions()) == {".glb", ".gltf", ".usd", ".usda", ".usdc", ".usdz"}
    bad_usd = tmp_path / "bad.usda"
    bad_usd.write_text("this is not usd")
    with pytest.raises(ValueError, match="bad.usda"):
        load_hand(bad_usd)


# ---------------------------------------------------------------------------------------------
# joint names
# ---------------------------------------------------------------------------------------------
def test_aliases_cover_all_joints():
    assert set(DEFAULT_ALIASES) == set(JOINT_NAMES)
    assert match_joints(list(JOINT_NAMES)) == {n: i for i, n in enumerate(JOINT_NAMES)}
    assert match_joints(joint_paths()) == {n: i for i, n in enumerate(JOINT_NAMES)}
    webxr = [WEBXR[c].upper() for c in JOINT_NAMES]
    assert match_joints(webxr) == {n: i for i, n in enumerate(JOINT_NAMES)}


def test_side_tags():
    assert split_side("mixamorig:RightHandIndex1") == ("HandIndex1", "right")
    assert split_side("f_index.01.L") == ("f_index.01", "left")
    assert split_side("r_handMeshNode") == ("handMeshNode", "right")
    assert split_side("ring-finger-tip") == ("ring-finger-tip", None)
    assert split_side("little_mp") == ("little_mp", None)
    assert split_side("Hand/Left_wrist") == ("wrist", "left")
    assert detect_side(["webxr-generic-hand-right.glb"]) == "right"
    assert detect_side(["brightness", "Mesh.001"]) is None
    assert detect_side(["LeftHandMesh"]) == "left"
    assert detect_side(["hand_L", "hand_R"]) is None


def test_dcc_conventions():
    mixamo = ["mixamorig:RightHand"] + [f"mixamorig:RightHand{f}{i}" for f in
                                         ("Thumb", "Index", "Middle", "Ring", "Pinky")
                                         for i in range(1, 5)]
    m = match_joints(mixamo)
    assert missing_joints(m) == ["index_cmc", "middle_cmc", "ring_cmc", "little_cmc"]
    assert mixamo[m["thumb_cmc"]].endswith("Thumb1") and mixamo[m["index_mp"]].endswith("Index1")
    assert mixamo[m["little_tip"]].endswith("Pinky4")
    rigify = ["hand.L", "thumb.01.L", "thumb.02.L", "thumb.03.L", "palm.01.L", "f_index.01.L",
              "f_index.02.L", "f_index.03.L", "palm.04.L", "f_pinky.03.L"]
    r = match_joints(rigify)
    assert rigify[r["wrist"]] == "hand.L" and rigify[r["index_cmc"]] == "palm.01.L"
    assert rigify[r["index_mp"]] == "f_index.01.L" and rigify[r["little_cmc"]] == "palm.04.L"
    assert rigify[r["little_dip"]] == "f_pinky.03.L" and rigify[r["thumb_ip"]] == "thumb.03.L"
    unreal = ["hand_r", "index_metacarpal_r", "index_01_r", "index_02_r", "thumb_01_r"]
    u = match_joints(unreal)
    assert u == {"wrist": 0, "thumb_cmc": 4, "index_cmc": 1, "index_mp": 2, "index_pip": 3}
    openxr = ["Wrist", "IndexProximal", "LittleTip", "ThumbDistal"]
    assert match_joints(openxr) == {"wrist": 0, "thumb_ip": 3, "index_mp": 1, "little_tip": 2}


def test_two_handed_skeleton_needs_side():
    names = ["Root/hand_l", "Root/hand_r", "Root/hand_l/index_01_l", "Root/hand_r/index_01_r"]
    with pytest.raises(ValueError, match="both hands"):
        match_joints(names)
    assert match_joints(names, side="right") == {"wrist": 1, "index_mp": 3}
    assert match_joints(names, side="left") == {"wrist": 0, "index_mp": 2}


def test_overrides():
    names = ["A/B", "A/B/C", "X/C", "wrist"]
    assert match_joints(names, overrides={"index_mp": "A/B/C"}) == {"wrist": 3, "index_mp": 1}
    assert match_joints(names, overrides={"index_mp": "b"}) == {"wrist": 3, "index_mp": 0}
    with pytest.raises(ValueError, match="several joints"):
        match_joints(names, overrides={"index_mp": "C"})
    with pytest.raises(ValueError, match="matches no joint"):
        match_joints(names, overrides={"index_mp": "Z"})
    with pytest.raises(ValueError, match="not a canonical joint"):
        match_joints(names, overrides={"pointer": "A/B"})
    # an override steals its joint from the automatic match
    assert match_joints(names, overrides={"index_tip": "wrist", "wrist": "A/B"}) == {
        "wrist": 0, "index_tip": 3}


def test_load_joint_map(tmp_path):
    p = tmp_path / "map.json"
    p.write_text(json.dumps({"index_mp": "Hand/Index1", "wrist": "Hand"}))
    assert load_joint_map(p) == {"index_mp": "Hand/Index1", "wrist": "Hand"}
    p.write_text(json.dumps({"index_mp": "Hand/Index1", "index_knuckle": "K"}))
    with pytest.raises(ValueError, match=r"map\.json.*index_knuckle"):
        load_joint_map(p)
    p.write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"map\.json"):
        load_joint_map(p)
    p.write_text(json.dumps({"wrist": 3}))
    with pytest.raises(ValueError, match=r"map\.json.*wrist"):
        load_joint_map(p)


# ---------------------------------------------------------------------------------------------
# UsdSkel: write, validate, read back
# ---------------------------------------------------------------------------------------------
def assert_same_asset(a: HandAsset, b: HandAsset, skin=True):
    np.testing.assert_allclose(b.points, a.points, atol=1e-6)
    np.testing.assert_array_equal(b.face_counts, a.face_counts)
    np.testing.assert_array_equal(b.face_indices, a.face_indices)
    np.testing.assert_allclose(b.joint_positions, a.joint_positions, atol=1e-6)
    if skin:
        np.testing.assert_array_equal(b.skin_indices, a.skin_indices)
        np.testing.assert_allclose(b.skin_weights, a.skin_weights, atol=1e-6)
    assert b.meters_per_unit == a.meters_per_unit and b.up_axis == a.up_axis
    assert b.side == a.side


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


def test_ibm_and_node_trs_disagreement_warns(right, tmp_path):
    doc, blob = doc_for(right)
    wrist = doc["nodes"][0]
    assert wrist["name"] == "wrist"
    wrist["matrix"][12] += 0.01  # move the node 1 cm; the IBMs still say where it was bound
    with pytest.warns(UserWarning, match="disagree"):
        a = read_gltf(pack(tmp_path / "moved.glb", doc, blob))
    np.testing.assert_allclose(a.joint_positions, right.joint_positions, atol=1e-6)


def test_gltf_unskinned_several_meshes(right, tmp_path):
    doc, blob = doc_for(right, mesh_node="handA", skinned=False)
    doc["nodes"].append({"name": "handB", "mesh": 0})
    doc["nodes"][-2]["children"].append(len(doc["nodes"]) - 1)
    with pytest.raises(ValueError, match=r"several mesh nodes.*handA.*handB"):
        read_gltf(pack(tmp_path / "two_static.glb", doc, blob))


def test_truncated_bin_chunk_names_accessor(glb_path, tmp_path):
    raw = glb_path.read_bytes()[:-3000]
    raw = raw[:8] + struct.pack("<I", len(raw)) + raw[12:]
    js_len = struct.unpack_from("<I", raw, 12)[0]
    bin_at = 20 + js_len
    raw = raw[:bin_at] + struct.pack("<I", len(raw) - bin_at - 8) + raw[bin_at + 4:]
    p = tmp_path / "short_bin.glb"
    p.write_bytes(raw)
    with pytest.raises(ValueError, match=r"short_bin\.glb: accessors\[0\].*truncated"):
        read_gltf(p)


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
