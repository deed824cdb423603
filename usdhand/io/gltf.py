"""glTF 2.0 / GLB hand importer: pure Python (json, struct, base64, numpy; no pxr).

:func:`read_gltf` returns a :class:`~usdhand.io.asset.HandAsset` from a ``.glb`` or a ``.gltf``
(buffers embedded as ``data:`` URIs or in files beside it); :func:`read_gltf_mesh` the mesh of
one without a skin, its rest joints given (``usdhand rig MESH --joints``).

Conventions
-----------
* **Space.** glTF is right-handed, Y up, meters: the asset gets ``up_axis="Y"``,
  ``meters_per_unit=1.0``. Skinned vertices are stored in the skeleton's bind space (the glTF
  spec ignores the skinned mesh node's own transform), so they are the rest points as they are.
  An unskinned mesh is brought to world space by its node's world transform (normals by the
  inverse transpose; winding reversed when the transform mirrors).
* **Joints.** The rest (bind) world matrix of a skin joint is the inverse of its
  ``inverseBindMatrices`` entry. glTF matrices are column-major and act on column vectors
  (``p' = M p``, translation in the last column); ``HandAsset.joint_matrices`` follows USD's
  row-vector convention (``p' = p M``, translation in the last row), i.e. the transpose. The 16
  floats of a glTF matrix read in order and reshaped row-major to 4x4 therefore give the USD
  matrix directly. The node hierarchy's world transforms are computed too and compared; a
  disagreement above 1e-4 of the hand size is warned about (the IBMs win: they define skinning).
  Skins without ``inverseBindMatrices`` (identity by the spec) fall back to the node transforms.
* **Names.** Joint nodes are matched to the canonical joints by :func:`usdhand.io.jointmap.
  match_joints` on their names (skin joints first, then any other node for joints the skin
  lacks, e.g. unweighted fingertips). ``source_joint_names`` holds the glTF node names.
* **Skin.** ``JOINTS_n``/``WEIGHTS_n`` (all sets) are merged per canonical joint, renormalized
  to sum to 1 and stored densest-first as ``(N, K)`` with K the largest number of non-zero
  influences of a vertex. Weight on skin joints that are not hand joints (an extra root, a
  helper) moves to the nearest mapped ancestor node, else to ``wrist``, with a warning.
* **Texture coordinates.** glTF's v axis points down the image, USD's ``st`` up:
  ``uvs = (u, 1 - v)`` so the array can be written as ``primvars:st`` unchanged.
* Seam-duplicated vertices are kept (no welding); several primitives of the mesh are merged.
"""
from __future__ import annotations

import base64
import json
import re
import struct
import urllib.parse
import warnings
from pathlib import Path

import numpy as np

from usdhand.anatomy import JOINT_NAMES
from usdhand.errors import UsdhandError
from usdhand.io.asset import TRANSFORM_RANGE, HandAsset
from usdhand.io.confine import ConfinementError, read_regular, resolve_inside
from usdhand.io.jointmap import (
    brief_list,
    detect_side,
    load_joint_map,
    match_joints,
    missing_joints,
    resolve_name,
)
from usdhand.io.skinweights import compact_weights, dense_weights, nearest_hand_joints, normalize

__all__ = ["GltfError", "MAX_ELEMENTS", "MAX_FILE_BYTES", "MAX_NODES", "MAX_VALUES",
           "read_gltf"]

MAX_FILE_BYTES = 1 << 31
"""Largest .glb/.gltf file (and external buffer) read: 2 GiB (a hand is a few MB)."""
MAX_NODES = 200_000
"""Most nodes a glTF may hold (a hand rig has about 30; a whole scene a few thousand)."""
MAX_ELEMENTS = 1 << 22
"""Most elements in one accessor (4M; the largest sample hand has 200k vertices)."""
MAX_VALUES = 1 << 25
"""Most numbers all of a file's accessors may hold together (32M: 256 MB as float64), what
bounds zero-filled (sparse) accessors and accessors sharing one bufferView."""
RANGE = TRANSFORM_RANGE
"""Transforms are refused as out of range beyond this: joint and mesh translations farther
than RANGE x the hand's size, matrix entries larger than RANGE (a scale of a million)."""
_LABEL_CHARS = 256
"""Joint labels are node paths (``Armature/wrist``) up to this length, else the node name."""

_GLB_MAGIC = 0x46546C67  # b"glTF"
_CHUNK_JSON = 0x4E4F534A
_CHUNK_BIN = 0x004E4942

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16,
              5125: np.uint32, 5126: np.float32}
_NORMALIZE = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0, 5125: 4294967295.0}
# type -> (columns, rows); matrices are column-major with each column 4-byte aligned
_TYPE = {"SCALAR": (1, 1), "VEC2": (1, 2), "VEC3": (1, 3), "VEC4": (1, 4),
         "MAT2": (2, 2), "MAT3": (3, 3), "MAT4": (4, 4)}
_MODES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP", 4: "TRIANGLES",
          5: "TRIANGLE_STRIP", 6: "TRIANGLE_FAN"}
_UNSUPPORTED_EXT = {"KHR_draco_mesh_compression", "EXT_meshopt_compression",
                    "KHR_meshopt_compression"}


class GltfError(UsdhandError):
    """A glTF file that cannot be read (always names the file)."""


def _valid_identifier(name: str, fallback: str = "Hand") -> str:
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name or "")
    if not ident or not ident.strip("_"):
        return fallback
    if ident[0].isdigit():
        ident = "_" + ident
    return ident


def _json(path: Path, text: str, what: str):
    """``json.loads`` with every failure as one GltfError line (nesting too deep included)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise GltfError(f"{path}: not a glTF/GLB file (bad {what}: {exc})") from None
    except RecursionError:
        raise GltfError(f"{path}: not a glTF/GLB file ({what} nested too deeply)") from None


class _Gltf:
    """Parsed glTF document plus its buffers; accessors read lazily."""

    def __init__(self, path: Path):
        self.path = path
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such file")
        try:
            raw = read_regular(path, str(path), limit=MAX_FILE_BYTES)
        except ConfinementError as exc:
            raise GltfError(str(exc)) from None
        self.glb_bin: bytes | None = None
        self._values = 0  # numbers read by accessors so far (bounded by MAX_VALUES)
        if raw[:4] == b"glTF":
            self.doc = self._parse_glb(raw)
        else:
            if path.suffix.lower() == ".glb":
                raise GltfError(f"{path}: not a glTF/GLB file (bad magic {raw[:4]!r}, "
                                "expected b'glTF')")
            try:
                text = raw.decode("utf-8-sig")
            except UnicodeDecodeError as exc:
                raise GltfError(f"{path}: not a glTF/GLB file (bad JSON: {exc})") from None
            self.doc = _json(path, text, "JSON")
        if not isinstance(self.doc, dict) or not isinstance(self.doc.get("asset"), dict):
            raise GltfError(f"{path}: not a glTF/GLB file (no 'asset' object in the JSON)")
        version = str(self.doc["asset"].get("version", ""))
        if not version.startswith("2."):
            raise GltfError(f"{path}: glTF version {version!r} is not supported (need 2.x)")
        required = set(self.doc.get("extensionsRequired", [])) & _UNSUPPORTED_EXT
        if required:
            raise GltfError(f"{path}: unsupported required extension(s) {sorted(required)} "
                            "(compressed geometry; decompress it first, e.g. with gltf-transform)")
        self._buffers: dict[int, bytes] = {}
        self._views: dict[int, bytes] = {}

    # -- container -------------------------------------------------------------------------
    def _parse_glb(self, raw: bytes) -> dict:
        p = self.path
        if len(raw) < 20:
            raise GltfError(f"{p}: not a glTF/GLB file (truncated header, {len(raw)} bytes)")
        _, version, length = struct.unpack_from("<III", raw, 0)
        if version != 2:
            raise GltfError(f"{p}: GLB container version {version} is not supported (need 2)")
        if length > len(raw):
            raise GltfError(f"{p}: truncated GLB ({len(raw)} bytes, header says {length})")
        offset, doc, chunk_no = 12, None, 0
        while offset + 8 <= length:
            clen, ctype = struct.unpack_from("<II", raw, offset)
            start, end = offset + 8, offset + 8 + clen
            if end > length:
                raise GltfError(f"{p}: truncated GLB (chunk {chunk_no} needs bytes "
                                f"{start}..{end}, file has {length})")
            if chunk_no == 0:
                if ctype != _CHUNK_JSON:
                    raise GltfError(f"{p}: not a glTF/GLB file (first chunk is not JSON)")
                try:
                    text = raw[start:end].decode("utf-8")
                except UnicodeDecodeError as exc:
                    raise GltfError(f"{p}: not a glTF/GLB file (bad JSON chunk: {exc})") from None
                doc = _json(p, text, "JSON chunk")
            elif ctype == _CHUNK_BIN and self.glb_bin is None:
                self.glb_bin = raw[start:end]
            offset = end
            chunk_no += 1
        if doc is None:
            raise GltfError(f"{p}: not a glTF/GLB file (no JSON chunk)")
        return doc

    def get(self, kind: str, index, what: str) -> dict:
        items = self.doc.get(kind)
        if not isinstance(index, int) or not isinstance(items, list) or not (
                0 <= index < len(items)) or not isinstance(items[index], dict):
            raise GltfError(f"{self.path}: {what} refers to {kind}[{index}], which does not "
                            f"exist ({len(items) if isinstance(items, list) else 0} {kind})")
        return items[index]

    def int_field(self, obj: dict, key: str, what: str, lo: int = 0, hi: int = MAX_FILE_BYTES,
                  default: int | None = None) -> int:
        """``obj[key]`` as an int in [lo, hi] (a JSON integer), or a one-line GltfError."""
        value = obj.get(key, default)
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            shown = "missing" if value is None else repr(value)[:40]
            raise GltfError(f"{self.path}: {what} {key} must be an integer in [{lo}, {hi}] "
                            f"({shown})")
        return value

    def buffer(self, index: int, what: str = "a bufferView") -> bytes:
        """Buffer ``index``: the GLB binary chunk, a ``data:`` URI or a file inside the glTF's
        folder (:func:`usdhand.io.confine.resolve_inside`), exactly ``byteLength`` bytes."""
        if index in self._buffers:
            return self._buffers[index]
        buf = self.get("buffers", index, what)
        label = f"buffers[{index}]"
        length = self.int_field(buf, "byteLength", f"{what}: {label}")
        uri = buf.get("uri")
        if uri is None:
            if self.glb_bin is None:
                raise GltfError(f"{self.path}: {label} has no uri and there is no "
                                "GLB binary chunk")
            data = self.glb_bin
        elif not isinstance(uri, str):
            raise GltfError(f"{self.path}: {label} uri must be a string, not "
                            f"{type(uri).__name__}")
        elif uri.startswith("data:"):
            data = self._data_uri(uri, length, label)
        else:
            try:
                what = f"{self.path}: {label} uri {uri[:200]!r}"
                data = read_regular(resolve_inside(self.path.parent, uri, what), what,
                                    size=length)
            except ConfinementError as exc:
                raise GltfError(str(exc)) from None
        if len(data) < length:
            raise GltfError(f"{self.path}: {what}: {label} is truncated "
                            f"({len(data)} bytes, byteLength says {length})")
        self._buffers[index] = data
        return data

    def _data_uri(self, uri: str, length: int, label: str) -> bytes:
        """A ``data:`` URI's bytes, refused before decoding when it would exceed ``length``
        (plus base64 padding) bytes."""
        head, _, payload = uri.partition(",")
        b64 = head.endswith(";base64")
        bound = (len(payload) * 3) // 4 if b64 else len(payload)
        if not b64 and "%" in payload:
            bound = len(payload) - 2 * payload.count("%")
        if bound > length + 3:
            raise GltfError(f"{self.path}: {label} data URI holds about {bound} bytes, more "
                            f"than its byteLength {length}")
        try:
            data = (base64.b64decode(payload, validate=False) if b64
                    else urllib.parse.unquote_to_bytes(payload))
        except ValueError as exc:
            raise GltfError(f"{self.path}: {label} has a bad data URI ({exc})") from None
        return data[:length] if len(data) > length else data

    def view(self, index: int, what: str) -> tuple[bytes, int, int, int | None]:
        """(buffer bytes, start, length, byteStride) of a bufferView."""
        bv = self.get("bufferViews", index, what)
        label = f"{what}: bufferViews[{index}]"
        data = self.buffer(self.int_field(bv, "buffer", label, hi=1 << 30), what)
        start = self.int_field(bv, "byteOffset", label, default=0)
        length = self.int_field(bv, "byteLength", label)
        if start + length > len(data):
            raise GltfError(f"{self.path}: {what}: bufferViews[{index}] (bytes {start}.."
                            f"{start + length}) runs past the end of its buffer "
                            f"({len(data)} bytes): truncated file")
        stride = self.int_field(bv, "byteStride", label, 0, 252, default=0)
        return data, start, length, (stride or None)

    # -- accessors -------------------------------------------------------------------------
    def accessor(self, index: int, what: str) -> np.ndarray:
        """Accessor ``index`` as a (count, components) array (float64 when normalized/float)."""
        label = f"accessors[{index}] ({what})"
        acc = self.get("accessors", index, what)
        try:
            ctype = int(acc["componentType"])
            dtype = np.dtype(_COMPONENT[ctype]).newbyteorder("<")
            cols, rows = _TYPE[acc["type"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise GltfError(f"{self.path}: {label} is malformed ({exc!r})") from None
        count = self.int_field(acc, "count", label, hi=MAX_ELEMENTS)
        self._values += count * cols * rows
        if self._values > MAX_VALUES:
            raise GltfError(f"{self.path}: {label}: the accessors read hold more than "
                            f"{MAX_VALUES} numbers in all (too large for a hand)")
        size = dtype.itemsize
        col_bytes = rows * size if cols == 1 else -(-rows * size // 4) * 4
        elem = col_bytes * (cols - 1) + rows * size
        if "bufferView" in acc:
            data, start, length, stride = self.view(
                self.int_field(acc, "bufferView", label, hi=1 << 30), label)
            if stride is not None and stride < elem:
                raise GltfError(f"{self.path}: {label}: byteStride {stride} is shorter than "
                                f"one element ({elem} bytes)")
            stride = stride or (col_bytes * cols if cols > 1 else elem)
            offset = self.int_field(acc, "byteOffset", label, default=0)
            need = offset + (count - 1) * stride + elem if count else 0
            if need > length:
                raise GltfError(f"{self.path}: {label} needs {need} bytes but its bufferView "
                                f"has {length}: truncated or corrupt file")
            arr = np.ndarray((count, cols, rows), dtype=dtype, buffer=data,
                             offset=start + offset, strides=(stride, col_bytes, size))
            out = arr.reshape(count, cols * rows).copy()
        else:
            out = np.zeros((count, cols * rows), dtype=dtype)
        if "sparse" in acc:
            out = self._apply_sparse(acc["sparse"], out, dtype, cols * rows, label)
        if acc.get("normalized") and ctype != 5126:
            scale = _NORMALIZE[ctype]
            out = out.astype(np.float64) / scale
            if dtype.kind == "i":
                out = np.maximum(out, -1.0)
        elif ctype == 5126:
            out = out.astype(np.float64)
        if out.dtype.kind == "f" and not np.all(np.isfinite(out)):
            raise GltfError(f"{self.path}: {label} contains NaN or infinite values")
        return out

    def _apply_sparse(self, sparse: dict, out: np.ndarray, dtype, ncomp: int,
                      label: str) -> np.ndarray:
        n = self.int_field(sparse, "count", f"{label} sparse", hi=len(out))
        try:
            ind, val = sparse["indices"], sparse["values"]
            ictype = int(ind["componentType"])
            idtype = np.dtype(_COMPONENT[ictype]).newbyteorder("<")
            if ictype not in (5121, 5123, 5125):
                raise KeyError("indices.componentType")
        except (KeyError, TypeError, ValueError) as exc:
            raise GltfError(f"{self.path}: {label}: sparse accessor is malformed or "
                            f"unsupported ({exc!r})") from None

        def read(spec, dt, width, part):
            where = f"{label} sparse {part}"
            data, start, length, _ = self.view(
                self.int_field(spec, "bufferView", where, hi=1 << 30), where)
            off = self.int_field(spec, "byteOffset", where, default=0)
            nbytes = n * width * dt.itemsize
            if off + nbytes > length:
                raise GltfError(f"{self.path}: {label}: sparse {part} need {nbytes} bytes, "
                                f"bufferView has {length - off}: truncated file")
            return np.frombuffer(data, dtype=dt, count=n * width, offset=start + off)

        idx = read(ind, idtype, 1, "indices").astype(np.int64)
        if n and (idx.min() < 0 or idx.max() >= len(out)):
            raise GltfError(f"{self.path}: {label}: sparse index out of range")
        values = read(val, dtype, ncomp, "values").reshape(n, ncomp)
        out = out.copy()
        out[idx] = values
        return out

    # -- scene graph -----------------------------------------------------------------------
    def node_name(self, i: int) -> str:
        name = self.doc["nodes"][i].get("name")
        return str(name)[:1024] if name else f"node{i}"  # no joint name is longer

    def node_label(self, i: int) -> str:
        """``nodes[i] (name)`` for messages."""
        return f"nodes[{i}] ({self.node_name(i)[:80]})"

    def hierarchy(self) -> tuple[np.ndarray, list[int]]:
        """Parent index per node (-1 for roots) and the nodes of the default scene.

        One pass over the children lists, one walk from the scene roots: linear in the number
        of nodes (at most :data:`MAX_NODES`). A node with two parents, a bad child index and a
        cycle are errors naming the node."""
        nodes = self.doc.get("nodes", [])
        if not isinstance(nodes, list) or not all(isinstance(nd, dict) for nd in nodes):
            raise GltfError(f"{self.path}: 'nodes' must be a list of objects")
        if len(nodes) > MAX_NODES:
            raise GltfError(f"{self.path}: {len(nodes)} nodes, more than the {MAX_NODES} "
                            "usdhand reads")
        parent = np.full(len(nodes), -1, dtype=np.int64)
        for i, node in enumerate(nodes):
            children = node.get("children", [])
            if not isinstance(children, list):
                raise GltfError(f"{self.path}: {self.node_label(i)} children must be a list")
            for c in children:
                if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c < len(nodes):
                    raise GltfError(f"{self.path}: {self.node_label(i)} has a bad child "
                                    f"{str(c)[:40]!r}")
                if c == i:
                    raise GltfError(f"{self.path}: the node graph has a cycle at "
                                    f"{self.node_label(i)} (its own child)")
                if parent[c] != -1:
                    raise GltfError(f"{self.path}: {self.node_label(c)} has two parents "
                                    f"(nodes {parent[c]} and {i})")
                parent[c] = i
        self.order = self._parents_first(parent)
        scenes = self.doc.get("scenes") or []
        scene = self.doc.get("scene", 0)
        if scenes:
            roots = self.get("scenes", scene, "the default scene").get("nodes", [])
            if not isinstance(roots, list) or not all(
                    isinstance(r, int) and not isinstance(r, bool) and 0 <= r < len(nodes)
                    for r in roots):
                raise GltfError(f"{self.path}: scenes[{scene}].nodes must list node indices")
        else:
            roots = [i for i in range(len(nodes)) if parent[i] == -1]
        in_scene, stack, seen = [], list(roots), np.zeros(len(nodes), bool)
        while stack:
            i = stack.pop()
            if seen[i]:
                raise GltfError(f"{self.path}: {self.node_label(i)} is in the scene twice "
                                "(a scene root that is also a child, or listed twice)")
            seen[i] = True
            in_scene.append(i)
            stack.extend(nodes[i].get("children", []))
        return parent, sorted(in_scene)

    def _parents_first(self, parent: np.ndarray) -> np.ndarray:
        """All nodes, breadth first from the parentless ones (so parents come before their
        children and depths increase); a node left out is on a cycle, refused naming it."""
        nodes = self.doc["nodes"]
        order = [i for i in range(len(nodes)) if parent[i] == -1]
        k = 0
        while k < len(order):
            order.extend(nodes[order[k]].get("children", ()))
            k += 1
        if len(order) < len(nodes):
            reached = np.zeros(len(nodes), bool)
            reached[order] = True
            raise GltfError(f"{self.path}: the node graph has a cycle at "
                            f"{self.node_label(int(np.flatnonzero(~reached)[0]))}")
        return np.asarray(order, dtype=np.int64)

    def _numbers(self, i: int, key: str, size: int) -> np.ndarray:
        try:
            v = np.asarray(self.doc["nodes"][i][key], dtype=np.float64)
            if v.size != size:
                raise ValueError(f"needs {size} numbers, has {v.size}")
            return v.reshape(size)
        except (TypeError, ValueError) as exc:
            raise GltfError(f"{self.path}: {self.node_label(i)}.{key} is malformed "
                            f"({str(exc)[:80]})") from None

    def local_matrices(self) -> np.ndarray:
        """Node-local transforms (N, 4, 4), glTF convention (column vectors, translation in
        column 3). Non-numbers, NaN, infinities and entries beyond :data:`RANGE` are refused,
        naming the node. Vectorized: one Python step per authored field."""
        nodes = self.doc["nodes"]
        n = len(nodes)
        t, s = np.zeros((n, 3)), np.ones((n, 3))
        q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        given = {}
        for i, node in enumerate(nodes):
            if "matrix" in node:
                given[i] = self._numbers(i, "matrix", 16).reshape(4, 4).T  # column-major
                continue
            if "translation" in node:
                t[i] = self._numbers(i, "translation", 3)
            if "rotation" in node:
                q[i] = self._numbers(i, "rotation", 4)
            if "scale" in node:
                s[i] = self._numbers(i, "scale", 3)
        m = np.tile(np.eye(4), (n, 1, 1))
        for name, v in (("translation", t), ("rotation", q), ("scale", s)):
            self._check_rows(v, name)
        norm = np.linalg.norm(q, axis=1)
        x, y, z, w = (q / np.where(norm > 0, norm, 1.0)[:, None]).T
        r = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w),
                                2 * (x * z + y * w)], -1),
                      np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z),
                                2 * (y * z - x * w)], -1),
                      np.stack([2 * (x * z - y * w), 2 * (y * z + x * w),
                                1 - 2 * (x * x + y * y)], -1)], -2)
        m[:, :3, :3] = r * s[:, None, :]
        m[:, :3, 3] = t
        if given:
            idx = np.fromiter(given, dtype=np.int64, count=len(given))
            m[idx] = np.stack(list(given.values()))
            self._check_rows(m[:, :3].reshape(n, 12), "matrix", idx)
        return m

    def _check_rows(self, v: np.ndarray, what: str, idx: np.ndarray | None = None) -> None:
        """Refuse the first node whose row of ``v`` is non-finite or beyond :data:`RANGE`."""
        rows = v if idx is None else v[idx]
        bad = ~np.all(np.isfinite(rows), axis=1) | (np.abs(np.nan_to_num(rows)).max(1) > RANGE)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            i = k if idx is None else int(idx[k])
            _check_range(self, rows[k], f"{self.node_label(i)}.{what}", None)

    def world_matrices(self, parent: np.ndarray) -> np.ndarray:
        """World transforms of all nodes, glTF convention (column vectors), parents first
        (linear in the number of nodes). A product that overflows is refused, naming the
        shallowest such node."""
        local = self.local_matrices()
        world = local.copy()
        up = parent.tolist()
        order = self.order.tolist()
        with np.errstate(over="ignore", invalid="ignore"):  # refused just below
            for i in order:  # parents first: one 4x4 product per node
                if up[i] != -1:
                    world[i] = world[up[i]] @ local[i]
        bad = ~np.all(np.isfinite(world[self.order]), axis=(1, 2))
        if bad.any():
            i = order[int(np.flatnonzero(bad)[0])]
            raise GltfError(f"{self.path}: {self.node_label(i)}: world transform out of range "
                            "(the product of its ancestors' transforms overflows)")
        return world

    def labels(self, parent: np.ndarray) -> list[str]:
        """Each node's path (``Armature/wrist``) for joint matching and joint maps, or its
        name where the path would be longer than :data:`_LABEL_CHARS` (deep chains): built
        parents first, so linear in the number of nodes."""
        out: list[str | None] = [None] * len(parent)
        for i in self.order.tolist():
            name = self.node_name(i)
            j = int(parent[i])
            up = None if j == -1 else out[j]
            out[i] = name if j == -1 else (
                f"{up}/{name}" if up is not None and len(up) + len(name) < _LABEL_CHARS
                else None)
        return [p if p is not None else self.node_name(i) for i, p in enumerate(out)]


def _check_range(g: _Gltf, values: np.ndarray, what: str, limit: float | None) -> None:
    """Refuse non-finite values and values beyond ``limit`` (default :data:`RANGE`)."""
    limit = RANGE if limit is None else limit
    if not np.all(np.isfinite(values)):
        raise GltfError(f"{g.path}: {what} holds NaN or infinite values")
    big = float(np.abs(values).max(initial=0.0))
    if big > limit:
        raise GltfError(f"{g.path}: {what} out of range ({big:.3g} > {limit:.3g})")


def _read_primitives(g: _Gltf, mesh_index: int, node_label: str):
    mesh = g.get("meshes", mesh_index, node_label)
    prims = mesh.get("primitives") or []
    if not prims:
        raise GltfError(f"{g.path}: meshes[{mesh_index}] has no primitives")
    pts, nrm, uvs, tris, joints, weights = [], [], [], [], [], []
    base = 0
    for k, prim in enumerate(prims):
        label = f"meshes[{mesh_index}].primitives[{k}]"
        mode = prim.get("mode", 4)
        if mode != 4:
            raise GltfError(f"{g.path}: {label} has mode {_MODES.get(mode, mode)}; only "
                            "TRIANGLES is supported")
        attrs = prim.get("attributes", {})
        if "POSITION" not in attrs:
            raise GltfError(f"{g.path}: {label} has no POSITION attribute")
        p = g.accessor(attrs["POSITION"], f"{label} POSITION")
        if p.shape[1] != 3:
            raise GltfError(f"{g.path}: {label} POSITION must be VEC3")
        n = len(p)
        if "indices" in prim:
            idx = g.accessor(prim["indices"], f"{label} indices").reshape(-1)
            if idx.dtype.kind == "f":
                raise GltfError(f"{g.path}: {label} indices must be integers")
            idx = idx.astype(np.int64)
        else:
            idx = np.arange(n, dtype=np.int64)
        if idx.size % 3:
            raise GltfError(f"{g.path}: {label} has {idx.size} indices, not a multiple of 3")
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise GltfError(f"{g.path}: {label} indices reach vertex {idx.max()} of {n}")

        def optional(name, width):
            if name not in attrs:
                return None
            a = g.accessor(attrs[name], f"{label} {name}")
            if a.shape != (n, width):
                raise GltfError(f"{g.path}: {label} {name} has shape {a.shape}, "
                                f"expected ({n}, {width})")
            return a

        pts.append(p)
        nrm.append(optional("NORMAL", 3))
        uvs.append(optional("TEXCOORD_0", 2))
        sets, s = [], 0
        while f"JOINTS_{s}" in attrs or f"WEIGHTS_{s}" in attrs:
            if f"JOINTS_{s}" not in attrs or f"WEIGHTS_{s}" not in attrs:
                raise GltfError(f"{g.path}: {label} has JOINTS_{s} or WEIGHTS_{s} without "
                                "its partner")
            j = optional(f"JOINTS_{s}", 4)
            w = optional(f"WEIGHTS_{s}", 4)
            if j.dtype.kind == "f":
                raise GltfError(f"{g.path}: {label} JOINTS_{s} must be unsigned integers")
            if w.dtype.kind != "f":  # unnormalized ints are not valid weights; be lenient
                w = w.astype(np.float64)
            sets.append((j.astype(np.int64), w))
            s += 1
        joints.append(np.concatenate([j for j, _ in sets], axis=1) if sets else None)
        weights.append(np.concatenate([w for _, w in sets], axis=1) if sets else None)
        tris.append(idx.reshape(-1, 3) + base)
        base += n

    def merge(parts, width):
        if all(x is None for x in parts):
            return None
        if any(x is None for x in parts):
            return "partial"
        return np.concatenate(parts, axis=0)

    normals = merge(nrm, 3)
    st = merge(uvs, 2)
    if isinstance(normals, str):
        warnings.warn(f"{g.path}: NORMAL is missing on some primitives; normals dropped",
                      stacklevel=3)
        normals = None
    if isinstance(st, str):
        warnings.warn(f"{g.path}: TEXCOORD_0 is missing on some primitives; uvs dropped",
                      stacklevel=3)
        st = None
    if any(j is not None for j in joints):
        width = max(j.shape[1] for j in joints if j is not None)
        jj = [np.zeros((len(p), width), np.int64) if j is None else
              np.pad(j, ((0, 0), (0, width - j.shape[1]))) for p, j in zip(pts, joints)]
        ww = [np.zeros((len(p), width)) if w is None else
              np.pad(w, ((0, 0), (0, width - w.shape[1]))) for p, w in zip(pts, weights)]
        skin = (np.concatenate(jj), np.concatenate(ww))
    else:
        skin = None
    return (np.concatenate(pts), normals, st, np.concatenate(tris), skin,
            str(mesh.get("name") or ""))


def read_gltf(path, joint_map: dict | str | Path | None = None,
              mesh_node: str | None = None, side: str | None = None) -> HandAsset:
    """Import a skinned (or unskinned) hand from a ``.glb``/``.gltf`` file.

    Parameters
    ----------
    path : the file.
    joint_map : overrides for the joint matching, a dict or a joint-map JSON file
        (see :mod:`usdhand.io.jointmap`).
    mesh_node : name (or index) of the mesh node to use when the file has several candidates.
    side : ``"left"``/``"right"`` to pick one hand from a two-handed skeleton; also the
        declared side when the names do not say.

    Raises ValueError (``GltfError``) naming the file for anything it cannot read, and
    ``FileNotFoundError`` for a missing file.
    """
    path = Path(path)
    g = _Gltf(path)
    overrides = load_joint_map(joint_map) if isinstance(joint_map, (str, Path)) else joint_map
    try:
        return _build_asset(g, overrides, mesh_node, side)
    except GltfError:
        raise
    except ValueError as exc:  # joint matching, joint maps: already naming the file
        if str(path) in str(exc):
            raise GltfError(str(exc)) from None
        raise GltfError(f"{path}: malformed glTF ({exc})") from None
    except (KeyError, IndexError, TypeError, AttributeError, OverflowError) as exc:
        raise GltfError(f"{path}: malformed glTF ({type(exc).__name__}: {exc})") from None


def _build_asset(g: _Gltf, overrides, mesh_node, side) -> HandAsset:
    path = g.path
    nodes = g.doc.get("nodes", [])
    parent, in_scene = g.hierarchy()
    scene_set = set(in_scene)
    node_i = _mesh_node(g, in_scene, mesh_node, skinned_first=True)
    node = nodes[node_i]
    node_name = g.node_name(node_i)
    points, normals, st, tris, skin_attr, mesh_name = _read_primitives(
        g, node["mesh"], f"nodes[{node_i}] ({node_name})")

    world_gl = g.world_matrices(parent)  # column-vector convention
    world_usd = np.transpose(world_gl, (0, 2, 1))  # row-vector convention

    # ---- joints: skin joints first, then other scene nodes -------------------------------
    skin = g.get("skins", node["skin"], f"nodes[{node_i}]") if "skin" in node else None
    skin_joints: list[int] = []
    bind_usd = None
    if skin is not None:
        skin_joints = [int(j) for j in skin.get("joints", [])]
        for j in skin_joints:
            if not 0 <= j < len(nodes):
                raise GltfError(f"{path}: skins[{node['skin']}] names a missing node {j}")
        if len(set(skin_joints)) < len(skin_joints):
            raise GltfError(f"{path}: skins[{node['skin']}] lists a joint node twice")
        if "inverseBindMatrices" in skin:
            ibm = g.accessor(skin["inverseBindMatrices"], "skin inverseBindMatrices")
            if ibm.shape != (len(skin_joints), 16):
                raise GltfError(f"{path}: skin inverseBindMatrices has {len(ibm)} matrices "
                                f"for {len(skin_joints)} joints")
            # column-major floats reshaped row-major = the transpose = USD row-vector matrix
            ibm_usd = ibm.reshape(-1, 4, 4)
            try:
                bind_usd = np.linalg.inv(ibm_usd)
            except np.linalg.LinAlgError:
                raise GltfError(f"{path}: skin inverseBindMatrices contain a singular "
                                "matrix") from None
        else:
            warnings.warn(f"{path}: skin has no inverseBindMatrices; using the node "
                          "hierarchy's world transforms as the bind pose", stacklevel=3)

    labels = g.labels(parent)

    def names_of(idx):
        return [labels[i] for i in idx]

    if side is None:
        side = (detect_side([g.node_name(i) for i in skin_joints])
                or detect_side([node_name, mesh_name, str((skin or {}).get("name", ""))])
                or detect_side([path.name]))
    mapping = match_joints(names_of(skin_joints), side=side, overrides=None,
                           origin=str(path)) if skin_joints else {}
    canon_node = {c: skin_joints[i] for c, i in mapping.items()}
    skin_set = set(skin_joints)
    others = [i for i in in_scene if i not in skin_set and "mesh" not in nodes[i]]
    missing = missing_joints(mapping)
    if missing and others:
        extra = match_joints(names_of(others), side=side, origin=str(path), only=missing)
        for c, k in extra.items():
            canon_node[c] = others[k]
    if overrides:
        pool = sorted(skin_set | set(others))
        pool_names = names_of(pool)
        chosen = {}
        for c, value in overrides.items():
            if c not in JOINT_NAMES:
                raise GltfError(f"{path}: joint map key {c!r} is not a canonical joint")
            chosen[c] = pool[resolve_name(value, pool_names, c, str(path))]
        if len(set(chosen.values())) < len(chosen):
            raise GltfError(f"{path}: the joint map gives one node to several joints: {chosen}")
        for c, node_for in chosen.items():
            for other in [k for k, v in canon_node.items() if v == node_for and k not in chosen]:
                del canon_node[other]
            canon_node[c] = node_for
    missing = [c for c in JOINT_NAMES if c not in canon_node]
    if missing:
        raise GltfError(f"{path}: the skeleton misses canonical joint(s) {', '.join(missing)} "
                        f"(joint nodes: "
                        f"{brief_list(g.node_name(i) for i in (skin_joints or others))}); "
                        "pass a joint map to name them")

    skin_pos = {j: k for k, j in enumerate(skin_joints)}
    joint_m = np.empty((len(JOINT_NAMES), 4, 4))
    for ci, c in enumerate(JOINT_NAMES):
        ni = canon_node[c]
        if ni not in scene_set:
            raise GltfError(f"{path}: joint node {g.node_name(ni)!r} is not in the scene")
        joint_m[ci] = (bind_usd[skin_pos[ni]] if bind_usd is not None and ni in skin_pos
                       else world_usd[ni])
    size = float(np.linalg.norm(points.max(0) - points.min(0))) or 1.0
    for ci, c in enumerate(JOINT_NAMES):
        ni = canon_node[c]
        source = ("the inverse of its inverse bind matrix" if bind_usd is not None
                  and ni in skin_pos else "its world transform")
        where = f"joint {c}, {g.node_label(ni)}: rest transform ({source})"
        _check_range(g, joint_m[ci, :3, :3], where, None)
        _check_range(g, joint_m[ci, 3, :3], f"{where} translation", RANGE * size)
    joint_pos = joint_m[:, 3, :3].copy()
    trs_pos = np.array([world_usd[canon_node[c], 3, :3] for c in JOINT_NAMES])
    dev = np.linalg.norm(joint_pos - trs_pos, axis=1)
    if dev.max() > 1e-4 * size:
        worst = int(dev.argmax())
        warnings.warn(f"{path}: inverse bind matrices and the node hierarchy disagree on the "
                      f"rest joint positions by up to {dev.max():.3g} (at "
                      f"{g.node_name(canon_node[JOINT_NAMES[worst]])!r}; hand size {size:.3g}); "
                      "using the inverse bind matrices", stacklevel=3)

    # ---- geometry space ------------------------------------------------------------------
    if skin is None:
        points, normals, tris = _to_scene(g, node_i, world_gl[node_i], points, normals, tris,
                                          size)
    normals, uvs = _unit_normals(normals), _usd_uvs(st)

    skin_indices = skin_weights = None
    if skin is not None and skin_attr is not None:
        skin_indices, skin_weights = _skin_weights(g, skin_attr, skin_joints, canon_node,
                                                   parent)

    source_names = [g.node_name(canon_node[c]) for c in JOINT_NAMES]
    return HandAsset(
        points=np.ascontiguousarray(points, dtype=np.float64),
        face_counts=np.full(len(tris), 3, dtype=np.int32),
        face_indices=tris.reshape(-1).astype(np.int32),
        joint_positions=joint_pos,
        normals=None if normals is None else np.ascontiguousarray(normals),
        uvs=uvs,
        joint_matrices=joint_m,
        skin_indices=skin_indices,
        skin_weights=skin_weights,
        side=side,
        meters_per_unit=1.0,
        up_axis="Y",
        source_joint_names=source_names,
        name=_valid_identifier(node.get("name") or mesh_name, "Hand"),
        source=str(path),
    )


def _mesh_node(g: _Gltf, in_scene: list[int], mesh_node, skinned_first: bool) -> int:
    """The scene's mesh node called (or numbered) ``mesh_node``; without one, the only
    skinned mesh node (``skinned_first``), else the only mesh node; else a GltfError."""
    path, nodes = g.path, g.doc.get("nodes", [])
    mesh_nodes = [i for i in in_scene if "mesh" in nodes[i]]
    if not mesh_nodes:
        raise GltfError(f"{path}: no mesh node in the scene")
    if mesh_node is not None:
        chosen = [i for i in mesh_nodes
                  if g.node_name(i) == str(mesh_node) or str(i) == str(mesh_node)]
        if not chosen:
            raise GltfError(f"{path}: mesh node {mesh_node!r} not found (mesh nodes: "
                            f"{brief_list(g.node_name(i) for i in mesh_nodes)})")
        return chosen[0]
    skinned = [i for i in mesh_nodes if "skin" in nodes[i]] if skinned_first else []
    if len(skinned) > 1:
        raise GltfError(f"{path}: several skinned meshes "
                        f"{brief_list(g.node_name(i) for i in skinned)}; exactly one is "
                        "supported "
                        "(choose one with --prim, or mesh_node= in Python)")
    if skinned:
        return skinned[0]
    if len(mesh_nodes) == 1:
        return mesh_nodes[0]
    raise GltfError(f"{path}: {'no skinned mesh and ' if skinned_first else ''}several mesh "
                    f"nodes {brief_list(g.node_name(i) for i in mesh_nodes)}; choose one with "
                    "--prim NAME (mesh_node= in Python)")


def _to_scene(g: _Gltf, node_i: int, m: np.ndarray, points: np.ndarray,
              normals: np.ndarray | None, tris: np.ndarray, size: float
              ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """An unskinned mesh's points, normals and triangles carried by its node's world matrix
    ``m`` (column-vector convention) into scene space (a mirroring matrix flips the
    triangles)."""
    _check_range(g, m[:3, :3], f"{g.node_label(node_i)}: mesh transform", None)
    _check_range(g, m[:3, 3], f"{g.node_label(node_i)}: mesh position", RANGE * size)
    points = points @ m[:3, :3].T + m[:3, 3]
    if normals is not None:
        nmat = np.linalg.inv(m[:3, :3]).T
        normals = normals @ nmat.T
    if np.linalg.det(m[:3, :3]) < 0:
        tris = tris[:, [0, 2, 1]]
    return points, normals, tris


def _unit_normals(normals: np.ndarray | None) -> np.ndarray | None:
    if normals is None:
        return None
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.where(length > 0, length, 1.0)


def _usd_uvs(st: np.ndarray | None) -> np.ndarray | None:
    """glTF texture coordinates (origin top left) as USD's (origin bottom left)."""
    return None if st is None else np.stack([st[:, 0], 1.0 - st[:, 1]], axis=1)


def read_gltf_mesh(path, joint_positions_m: np.ndarray, side: str,
                   mesh_node: str | None = None) -> HandAsset:
    """A hand mesh without a skin from a ``.glb``/``.gltf`` file (``mesh_node``, else the
    scene's only mesh node) as a HandAsset whose rest joints are ``joint_positions_m``
    ((25, 3) metres, in the scene's space: the mesh's node transforms applied): no skin
    weights. A skinned mesh is refused (it has its own joints)."""
    path = Path(path)
    g = _Gltf(path)
    try:
        parent, in_scene = g.hierarchy()
        node_i = _mesh_node(g, in_scene, mesh_node, skinned_first=False)
        node = g.doc["nodes"][node_i]
        if "skin" in node:
            raise GltfError(f"{path}: mesh node {g.node_name(node_i)!r} is bound to a skin "
                            f"(skins[{node['skin']}]); rig it without --joints")
        points, normals, st, tris, _, mesh_name = _read_primitives(
            g, node["mesh"], f"nodes[{node_i}] ({g.node_name(node_i)})")
        size = float(np.linalg.norm(points.max(0) - points.min(0))) or 1.0
        points, normals, tris = _to_scene(g, node_i, g.world_matrices(parent)[node_i], points,
                                          normals, tris, size)
    except GltfError:
        raise
    except (KeyError, IndexError, TypeError, AttributeError, OverflowError, ValueError) as exc:
        raise GltfError(f"{path}: malformed glTF ({type(exc).__name__}: {exc})") from None
    return HandAsset(
        points=np.ascontiguousarray(points, dtype=np.float64),
        face_counts=np.full(len(tris), 3, dtype=np.int32),
        face_indices=tris.reshape(-1).astype(np.int32),
        joint_positions=np.asarray(joint_positions_m, dtype=np.float64),
        normals=_unit_normals(normals), uvs=_usd_uvs(st), side=side, meters_per_unit=1.0,
        up_axis="Y", name=_valid_identifier(node.get("name") or mesh_name, "Hand"),
        source=str(path))


def _skin_weights(g: _Gltf, skin_attr, skin_joints: list[int], canon_node: dict[str, int],
                  parent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """JOINTS_n/WEIGHTS_n on the skin's joints -> compact canonical skin weights
    (:mod:`usdhand.io.skinweights`); weight on nodes that are not hand joints moves to the
    nearest mapped ancestor, with a warning."""
    path = g.path
    jidx, wts = skin_attr
    if jidx.size and (jidx.min() < 0 or jidx.max() >= len(skin_joints)):
        raise GltfError(f"{path}: JOINTS_n reach joint {jidx.max()} but the skin has "
                        f"{len(skin_joints)} joints")
    node_canon = {nd: ci for ci, nd in enumerate(canon_node[c] for c in JOINT_NAMES)}
    canonical = np.full(len(parent), -1, dtype=np.int64)
    for node, ci in node_canon.items():
        canonical[node] = ci
    nearest = nearest_hand_joints(parent, canonical)
    target = nearest[np.asarray(skin_joints, dtype=np.int64)]
    folded = [k for k, node in enumerate(skin_joints) if node not in node_canon]
    wts = np.where(wts > 0, wts, 0.0)
    dense = dense_weights(target[jidx], wts)
    if folded:
        moved = np.isin(jidx, folded) & (wts > 0)
        if moved.any():
            names = [g.node_name(skin_joints[k]) for k in folded]
            dest = sorted({JOINT_NAMES[target[k]] for k in folded})
            warnings.warn(f"{path}: skin joint(s) {names} are not hand joints; their "
                          f"weight ({int(moved.any(axis=1).sum())} vertices) goes to "
                          f"{dest}", stacklevel=4)
    normalize(dense, f"{path}: {{}} vertices have no skin weight; bound to the wrist",
              stacklevel=4)
    return compact_weights(dense)

