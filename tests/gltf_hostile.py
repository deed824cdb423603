"""Hostile glTF fixtures built from the sample hand (no outside data needed): a valid skinned
glTF of the sample hand, and the confinement attacks on it. Used by tests/test_confinement.py,
tests/test_fuzz.py and benchmarks/bench_gltf.py; the glTF writer is tests/gltf_writer.py."""
from __future__ import annotations

import copy

import numpy as np
from gltf_writer import doc_for, pack  # noqa: F401  (pack is re-exported for the users)

import usdhand

HOSTILE_URIS = {
    "dotdot": "../../../../../../../../etc/passwd",
    "absolute": "/etc/passwd",
    "percent": "%2e%2e/%2e%2e/%2e%2e/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
    "percent_slash": "..%2f..%2f..%2f..%2f..%2f..%2f..%2fetc%2fpasswd",
    "environ": "/proc/self/environ",
    "zero": "/dev/zero",
    "stdin": "/dev/stdin",
    "file_scheme": "file:///etc/passwd",
    "http": "http://127.0.0.1:9/hand.bin",
    "drive": "C:/Windows/win.ini",
    "backslash": "..\\..\\etc\\passwd",
    "nul": "hand.bin%00.png",
    "empty": "",
}
"""Buffer URIs that must never be read (name -> uri)."""


def sample_doc(vertices: int = 1000) -> tuple[dict, bytes]:
    """A valid skinned glTF (document, binary blob) of the sample hand, with uvs; joints are
    translation-only matrix nodes at the sample's joint positions."""
    asset = usdhand.make_sample_hand(vertices, "right")
    m = np.tile(np.eye(4), (len(asset.joint_positions), 1, 1))
    m[:, 3, :3] = asset.joint_positions
    asset.joint_matrices = m
    return doc_for(asset)


def leak_doc(doc: dict, blob: bytes, uri: str, length: int) -> tuple[dict, bytes]:
    """The issue's exfiltration: TEXCOORD_0 becomes a sparse, normalized uint8 accessor whose
    values come from ``buffers[1] = {uri, byteLength: length}``, so a buffer read from
    anywhere would come back out of ``primvars:st``."""
    doc = copy.deepcopy(doc)
    prim0 = doc["meshes"][0]["primitives"][0]
    n = doc["accessors"][prim0["attributes"]["POSITION"]]["count"]
    k = min(length, 2 * n) // 2
    idx = np.arange(k, dtype="<u4").tobytes()
    blob = blob + b"\0" * (-len(blob) % 4)
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(idx)})
    blob += idx
    doc["buffers"][0]["byteLength"] = len(blob)
    doc["buffers"].append({"uri": uri, "byteLength": length})
    doc["bufferViews"].append({"buffer": 1, "byteLength": length})
    views = len(doc["bufferViews"])
    doc["accessors"].append({
        "componentType": 5121, "normalized": True, "type": "VEC2", "count": n,
        "sparse": {"count": k, "indices": {"bufferView": views - 2, "componentType": 5125},
                   "values": {"bufferView": views - 1}}})
    for prim in doc["meshes"][0]["primitives"]:
        prim["attributes"]["TEXCOORD_0"] = len(doc["accessors"]) - 1
    return doc, blob


def chain_doc(doc: dict, n: int, rename: str | None = None) -> dict:
    """The joints and the mesh hang below an ``n``-node parent chain under ``Armature``;
    joint ``rename`` (a source joint name) gets another name, so the matcher also searches
    every non-skin node (the chain) for it."""
    doc = copy.deepcopy(doc)
    nodes = doc["nodes"]
    arm = next(i for i, nd in enumerate(nodes) if nd.get("name") == "Armature")
    kids = nodes[arm]["children"]
    first = len(nodes)
    for i in range(n):
        nodes.append({"name": f"link{i}", "children": [first + i + 1] if i + 1 < n else kids})
    nodes[arm]["children"] = [first]
    if rename:
        for nd in nodes:
            if nd.get("name") == rename:
                nd["name"] = "renamed_joint"
    return doc


def deep_json(depth: int) -> bytes:
    """A glTF JSON whose ``extras`` nest ``depth`` arrays deep."""
    return b'{"asset": {"version": "2.0"}, "extras": ' + b"[" * depth + b"]" * depth + b"}"


def ibm_doc(doc: dict, blob: bytes, joint: int = 0, value: float = 1e30) -> tuple[dict, bytes]:
    """Inverse bind matrix ``joint`` gets a translation of ``value`` (column-major: floats
    12..14 of the matrix)."""
    acc = doc["accessors"][doc["skins"][0]["inverseBindMatrices"]]
    at = doc["bufferViews"][acc["bufferView"]]["byteOffset"] + (16 * joint + 12) * 4
    b = bytearray(blob)
    b[at:at + 4] = np.float32(value).tobytes()
    return copy.deepcopy(doc), bytes(b)
