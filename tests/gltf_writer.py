"""A minimal glTF 2.0 writer for the tests, and the generated skinned hand they run on.

:func:`gltf_doc` + :func:`pack` write any mesh and flat joint list as .glb or .gltf (damaged
variants are made by editing the document). :func:`write_generated_hand` writes the sample hand
as a skinned GLB laid out like the WebXR generic hand, so every test on
a real skinned hand runs in a fresh clone too: WebXR joint names, the 25 joints flat siblings
under an ``Armature`` node (chains inferred from the names), node TRS rotations in WebXR's
joint convention (-Z along the bone), JOINTS_0 (u8) / WEIGHTS_0 with 4 influences, inverse
bind matrices, NORMAL, TEXCOORD_0 with its vertices split along UV seams (welded by position
the mesh is closed), metres, u16 indices, a placed and turned hand (not the sample's axes).
"""
from __future__ import annotations

import base64
import copy
import json
import struct
from pathlib import Path

import numpy as np

from usdhand.anatomy import FINGERS, JOINT_NAMES
from usdhand.io.asset import HandAsset

WEBXR = {
    "wrist": "wrist", "thumb_cmc": "thumb-metacarpal", "thumb_mp": "thumb-phalanx-proximal",
    "thumb_ip": "thumb-phalanx-distal", "thumb_tip": "thumb-tip",
}
for _f, _w in zip(FINGERS[1:], ("index", "middle", "ring", "pinky")):
    WEBXR.update({f"{_f}_cmc": f"{_w}-finger-metacarpal",
                  f"{_f}_mp": f"{_w}-finger-phalanx-proximal",
                  f"{_f}_pip": f"{_w}-finger-phalanx-intermediate",
                  f"{_f}_dip": f"{_w}-finger-phalanx-distal", f"{_f}_tip": f"{_w}-finger-tip"})
"""Canonical joint name -> WebXR XRHand joint name (the real hand's glTF node names)."""

GENERATED_VERTICES = 2000
"""Vertex count of the sample hand the generated GLB is made from (before seam splits)."""


class _Bin:
    """Accumulates a binary buffer with 4-byte aligned bufferViews and accessors."""

    def __init__(self):
        self.data = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, raw: bytes, stride: int | None = None) -> int:
        self.data += b"\0" * (-len(self.data) % 4)
        v = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if stride:
            v["byteStride"] = stride
        self.data += raw
        self.views.append(v)
        return len(self.views) - 1

    def accessor(self, array, ctype: int, type_: str, normalized=False, view=None,
                 offset=0, count=None) -> int:
        dt = {5121: "<u1", 5123: "<u2", 5125: "<u4", 5126: "<f4"}[ctype]
        if view is None:
            view = self.view(np.ascontiguousarray(array, dtype=dt).tobytes())
        acc = {"bufferView": view, "componentType": ctype, "type": type_,
               "count": int(len(array) if count is None else count)}
        if offset:
            acc["byteOffset"] = offset
        if normalized:
            acc["normalized"] = True
        if type_ == "VEC3" and ctype == 5126 and array is not None:
            a = np.asarray(array, dtype=np.float32)
            acc["min"], acc["max"] = a.min(0).tolist(), a.max(0).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _trs(world: np.ndarray) -> dict:
    """glTF ``translation``/``rotation`` of a rigid USD row-vector matrix (p' = p M)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(world[:3, :3]).T).as_quat()  # x, y, z, w
    return {"translation": np.asarray(world[3, :3], float).tolist(), "rotation": q.tolist()}


def gltf_doc(points, triangles, joint_names, joint_world, skin_indices=None, skin_weights=None,
             normals=None, gl_uvs=None, mesh_node="handMeshNode", interleave=False,
             weights_u8=False, primitives=1, skinned=True, mesh_matrix=None, trs=False,
             joints_ctype=5123, index_ctype=5125):
    """A glTF document (dict) + binary blob for one hand mesh and a flat list of joint nodes.

    ``joint_world`` are USD row-vector world matrices; joints become ``matrix`` nodes (``trs``:
    translation + rotation, the matrices must be rigid) under an identity ``Armature`` node;
    the IBMs are their inverses. Skin indices index joint_names. ``joints_ctype`` and
    ``index_ctype`` are the glTF component types of JOINTS_n and of the indices.
    """
    b = _Bin()
    n = len(points)
    attrs: dict[str, int] = {}
    if interleave and normals is not None:
        inter = np.concatenate([np.asarray(points, "<f4"), np.asarray(normals, "<f4")], axis=1)
        view = b.view(inter.tobytes(), stride=24)
        attrs["POSITION"] = b.accessor(points, 5126, "VEC3", view=view)
        attrs["NORMAL"] = b.accessor(None, 5126, "VEC3", view=view, offset=12, count=n)
    else:
        attrs["POSITION"] = b.accessor(points, 5126, "VEC3")
        if normals is not None:
            attrs["NORMAL"] = b.accessor(normals, 5126, "VEC3")
    if gl_uvs is not None:
        attrs["TEXCOORD_0"] = b.accessor(gl_uvs, 5126, "VEC2")
    if skinned and skin_indices is not None:
        k = skin_indices.shape[1]
        width = -(-k // 4) * 4
        ji = np.zeros((n, width), np.int64)
        jw = np.zeros((n, width))
        ji[:, :k], jw[:, :k] = skin_indices, skin_weights
        for s in range(width // 4):
            attrs[f"JOINTS_{s}"] = b.accessor(ji[:, 4 * s:4 * s + 4], joints_ctype, "VEC4")
            if weights_u8:
                q = np.round(jw[:, 4 * s:4 * s + 4] * 255)
                attrs[f"WEIGHTS_{s}"] = b.accessor(q, 5121, "VEC4", normalized=True)
            else:
                attrs[f"WEIGHTS_{s}"] = b.accessor(jw[:, 4 * s:4 * s + 4], 5126, "VEC4")
    tris = np.asarray(triangles)
    prims = []
    for part in np.array_split(np.arange(len(tris)), primitives):
        ind = b.accessor(tris[part].reshape(-1), index_ctype, "SCALAR")
        prims.append({"attributes": dict(attrs), "indices": ind, "mode": 4})
    nj = len(joint_names)
    nodes = [{"name": nm, **(_trs(w) if trs else
                             {"matrix": np.asarray(w, float).reshape(-1).tolist()})}
             for nm, w in zip(joint_names, joint_world)]
    mesh_n = {"name": mesh_node, "mesh": 0}
    if mesh_matrix is not None:
        mesh_n["matrix"] = np.asarray(mesh_matrix, float).reshape(-1).tolist()
    doc = {"asset": {"version": "2.0", "generator": "usdhand tests"}, "scene": 0,
           "scenes": [{"nodes": [nj + 1]}],
           "nodes": nodes + [mesh_n, {"name": "Armature", "children": [nj] + list(range(nj))}],
           "meshes": [{"name": "HandMesh", "primitives": prims}]}
    if skinned:
        ibm = np.linalg.inv(np.asarray(joint_world, float)).reshape(-1, 16)
        doc["skins"] = [{"name": "Armature", "joints": list(range(nj)),
                         "inverseBindMatrices": b.accessor(ibm, 5126, "MAT4")}]
        mesh_n["skin"] = 0
    doc["accessors"], doc["bufferViews"] = b.accessors, b.views
    doc["buffers"] = [{"byteLength": len(b.data)}]
    return doc, bytes(b.data)


def pack(path: Path, doc: dict, blob: bytes, kind: str = "glb") -> Path:
    """Write ``doc`` + ``blob`` as .glb, .gltf with a data: URI, or .gltf + external .bin."""
    doc = copy.deepcopy(doc)
    if kind == "glb":
        js = json.dumps(doc).encode()
        js += b" " * (-len(js) % 4)
        bn = blob + b"\0" * (-len(blob) % 4)
        total = 12 + 8 + len(js) + 8 + len(bn)
        out = struct.pack("<III", 0x46546C67, 2, total)
        out += struct.pack("<II", len(js), 0x4E4F534A) + js
        out += struct.pack("<II", len(bn), 0x004E4942) + bn
        path.write_bytes(out)
    elif kind == "embedded":
        doc["buffers"][0]["uri"] = ("data:application/octet-stream;base64,"
                                    + base64.b64encode(blob).decode())
        path.write_text(json.dumps(doc))
    elif kind == "external":
        bin_path = path.with_suffix(".bin")
        bin_path.write_bytes(blob)
        doc["buffers"][0]["uri"] = bin_path.name
        path.write_text(json.dumps(doc))
    else:  # pragma: no cover
        raise AssertionError(kind)
    return path


def doc_for(asset: HandAsset, mirror=False, names=None, **kw):
    """glTF document of an imported asset (canonical joint order), optionally mirrored in x."""
    pts, nrm = asset.points.copy(), None if asset.normals is None else asset.normals.copy()
    tris = asset.triangles.copy()
    world = asset.joint_matrices.copy()
    if mirror:
        s = np.diag([-1.0, 1.0, 1.0, 1.0])
        pts[:, 0] *= -1
        if nrm is not None:
            nrm[:, 0] *= -1
        tris = tris[:, [0, 2, 1]]
        world = s @ world @ s
    gl_uvs = None if asset.uvs is None else np.stack([asset.uvs[:, 0], 1 - asset.uvs[:, 1]], 1)
    return gltf_doc(pts, tris, names or asset.source_joint_names, world, asset.skin_indices,
                    asset.skin_weights, nrm, gl_uvs, **kw)


def glb_json(path: Path) -> dict:
    """The JSON chunk of a GLB file, read without the importer."""
    raw = Path(path).read_bytes()
    n = struct.unpack_from("<I", raw, 12)[0]
    return json.loads(raw[20:20 + n])


def trs_world_positions(path: Path) -> dict[str, np.ndarray]:
    """World positions of all nodes of a GLB from their TRS or matrix (independent of the
    importer)."""
    from scipy.spatial.transform import Rotation

    nodes = glb_json(path)["nodes"]
    parent = {c: i for i, nd in enumerate(nodes) for c in nd.get("children", [])}

    def local(i):
        nd = nodes[i]
        if "matrix" in nd:  # column-major, column vectors
            return np.asarray(nd["matrix"], float).reshape(4, 4).T
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(nd.get("rotation", [0, 0, 0, 1])).as_matrix() \
            * np.asarray(nd.get("scale", [1, 1, 1]))
        m[:3, 3] = nd.get("translation", [0, 0, 0])
        return m

    def world(i):
        return local(i) if i not in parent else world(parent[i]) @ local(i)

    return {nd.get("name"): world(i)[:3, 3] for i, nd in enumerate(nodes)}


# ---------------------------------------------------------------------------------------------
# the generated skinned hand
# ---------------------------------------------------------------------------------------------
def _placement() -> np.ndarray:
    """Row-vector rigid transform of the sample hand into the real hand's layout: metres,
    fingers along -Y, palm toward -X, thumb toward -Z, tilted a few degrees off the axes and
    the wrist away from the origin (so nothing relies on the sample's own axes)."""
    from scipy.spatial.transform import Rotation

    turn = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])  # column vectors
    tilt = Rotation.from_euler("xyz", [4.0, -3.0, 6.0], degrees=True).as_matrix()
    m = np.eye(4)
    m[:3, :3] = (tilt @ turn).T * 0.01  # centimetres -> metres
    m[3, :3] = [0.039, 0.056, 0.009]
    return m


def _split_seams(asset: HandAsset, palm_side: np.ndarray):
    """Duplicate the vertices where the sample's UV layout is discontinuous (palm half and
    back half of the atlas). ``palm_side`` says per vertex which half its own UV is in; a
    triangle is in the half most of its corners are in; each vertex used by triangles of the
    other half, whose UV there differs, gets a copy with that UV. -> (source vertex of each
    output vertex, output triangles, output UVs)."""
    u, v = asset.uvs[:, 0], asset.uvs[:, 1]
    s = np.where(palm_side, 2.0 * u, 2.0 - 2.0 * u)  # the sample's u = s / 2 or 1 - s / 2
    u_palm, u_back = 0.5 * s, 1.0 - 0.5 * s
    tris = asset.triangles.copy()
    tri_palm = palm_side[tris].sum(axis=1) >= 2
    n = len(u)
    # a vertex none of whose triangles is in its own half moves to the other half (no orphans)
    own = np.zeros(n, bool)
    own[tris[palm_side[tris] == tri_palm[:, None]]] = True
    palm_side = np.where(own, palm_side, ~palm_side)
    # corners whose vertex is in the other half than the triangle, with a UV that differs
    corner_other = palm_side[tris] != tri_palm[:, None]
    corner_other &= np.abs(u_palm - u_back)[tris] > 1e-6
    moved = np.unique(tris[corner_other])
    copy_of = np.full(n, -1)
    copy_of[moved] = n + np.arange(len(moved))
    tris[corner_other] = copy_of[tris[corner_other]]
    source = np.concatenate([np.arange(n), moved])
    own_u = np.where(palm_side, u_palm, u_back)
    other_u = np.where(palm_side, u_back, u_palm)
    uvs = np.stack([np.concatenate([own_u, other_u[moved]]), v[source]], axis=1)
    return source, tris, np.clip(uvs, 0.0, 1.0)


def generated_hand(vertices: int = GENERATED_VERTICES) -> tuple[dict, bytes]:
    """glTF document + binary blob of the sample right hand as a skinned, seam-split GLB in the
    WebXR generic hand's layout (see the module docstring)."""
    from usdhand.rig.build import build_rig
    from usdhand.rig.weights import joint_skin_weights
    from usdhand.samplehand.hand import make_sample_hand
    from usdhand.usd.assetio import bone_frames

    sample = make_sample_hand(vertices, "right")
    palm_side = sample.normals[:, 2] >= 0.0  # the sample's UV rule (palm faces +Z)
    m = _placement()
    asset = HandAsset(points=sample.points @ m[:3, :3] + m[3, :3],
                      face_counts=sample.face_counts, face_indices=sample.face_indices,
                      joint_positions=sample.joint_positions @ m[:3, :3] + m[3, :3],
                      normals=sample.normals @ (m[:3, :3] / 0.01), uvs=sample.uvs,
                      side="right", meters_per_unit=1.0, name="r_handMeshNode")
    idx, wts = joint_skin_weights(build_rig(asset, weights="funnel"))
    source, tris, uvs = _split_seams(asset, palm_side)
    frames = bone_frames(asset.joint_positions, "right")
    # joint spaces as WebXR's: -Z along the bone (usdhand's own frames have +Y along it)
    world = frames.copy()
    world[:, 1, :3], world[:, 2, :3] = frames[:, 2, :3], -frames[:, 1, :3]
    gl_uvs = np.stack([uvs[:, 0], 1.0 - uvs[:, 1]], axis=1)
    doc, blob = gltf_doc(asset.points[source], tris, [WEBXR[c] for c in JOINT_NAMES], world,
                         idx[source], wts[source], asset.normals[source], gl_uvs,
                         mesh_node="r_handMeshNode", trs=True, joints_ctype=5121,
                         index_ctype=5123)
    doc["asset"]["generator"] = "usdhand tests: the sample hand as a WebXR-style skinned GLB"
    doc["meshes"][0]["name"] = "Mesh.001"
    doc["materials"] = [{"name": "skin", "pbrMetallicRoughness": {
        "baseColorFactor": [0.8, 0.6, 0.5, 1.0], "metallicFactor": 0.0}}]
    doc["meshes"][0]["primitives"][0]["material"] = 0
    return doc, blob


def write_generated_hand(path: Path, vertices: int = GENERATED_VERTICES) -> Path:
    """Write :func:`generated_hand` to ``path`` (.glb)."""
    doc, blob = generated_hand(vertices)
    return pack(Path(path), doc, blob)
