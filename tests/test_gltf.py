"""The glTF/GLB importer (usdhand.io.gltf): the skinned hands, the format's variants and
bad files."""
from __future__ import annotations

import copy
import json
import struct
import warnings

import numpy as np
import pytest
from gltf_writer import GENERATED_VERTICES, WEBXR, doc_for, gltf_doc, pack, trs_world_positions
from hand_files import (
    IDX,
    dense_skin,
    welded_edge_uses,
)

from usdhand.anatomy import JOINT_NAMES
from usdhand.io.gltf import read_gltf
from usdhand.io.loaders import load_hand

pxr = pytest.importorskip("pxr")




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
