"""Property and fuzz tests (hypothesis): poses within the limits, continuity in the angles,
random corruption of rig arrays and of whole USD files, and hostile glTF files (buffer URIs,
the node graph, transforms, accessors).

The suite runs a modest, derandomized number of examples per test (conftest profile
``usdhand``). The fuzz run, >= 5,000 cases in all, is::

    .venv/bin/python -m pytest tests/test_fuzz.py --hypothesis-profile=fuzz \
        --hypothesis-show-statistics -q

(1,500 examples for each of the tests below.)
"""
from __future__ import annotations

import contextlib
import io
import itertools
import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, event, given
from hypothesis import strategies as st
from pxr import Sdf, Usd, UsdGeom, Vt

import usdhand
from usdhand.cli import main
from usdhand.deformers.stack import deform
from usdhand.errors import RigError
from usdhand.geometry.bspline import interpolation_operator
from usdhand.rig.pose import PoseError
from usdhand.rig.skeleton import DOF_NAMES
from usdhand.usd.poseio import read_pose
from usdhand.usd.rig_check import ATTRIBUTES, read_rig
from usdhand.usd.stage import UsdInputError

MESH = "/Hand/SampleHand"
CLEAN_ERRORS = (RigError, UsdInputError, PoseError)


@pytest.fixture(scope="module")
def rig():
    return usdhand.build_rig(usdhand.make_sample_hand(1500, "right"))


@pytest.fixture(scope="module")
def bound_terms(rig):
    """Per sweep k: which DOFs move it, its reach and Lebesgue constant; per (vertex, k) the
    offset length (see :func:`displacement_bound`)."""
    chains = []
    for s in rig.sweeps:
        chain = set()
        for j in s.joints:
            j = int(j)
            while j >= 0:
                chain.add(j)
                j = int(rig.parents[j])
        chains.append(chain)
    on_chain = np.array([[int(rig.dofs.joints[d]) in c for d in range(len(DOF_NAMES))]
                         for c in chains])
    reach = []
    for s in rig.sweeps:
        best = 0.0
        for p, j in zip(s.positions, s.joints):
            j = int(j)
            if j < 0:
                continue
            length = float(np.linalg.norm(p - rig.joint_positions[j]))
            while rig.parents[j] >= 0:
                length += float(np.linalg.norm(rig.joint_positions[j]
                                               - rig.joint_positions[rig.parents[j]]))
                j = int(rig.parents[j])
            best = max(best, length)
        reach.append(best)
    lebesgue = np.array([
        np.abs(interpolation_operator(s.params, rig.bind_t[rig.weights[:, k] > 0, k]))
        .sum(axis=1).max() for k, s in enumerate(rig.sweeps)])
    offset = np.hypot(rig.bind_tdh[..., 1], rig.bind_tdh[..., 2])
    return on_chain, np.array(reach), lebesgue, offset


def displacement_bound(rig, terms, change_deg: np.ndarray) -> np.ndarray:
    """Largest distance each vertex can move for a change of the DOF angles.

    Derivation. A rotation by a about a pivot c moves a point x by at most |a| |x - c|. A key
    rides one bone; the joints from the wrist to that bone rotate it, and |x - c| is at most
    the path length along the bones from the pivot to the key, itself at most the sweep's
    *reach* R_k (the longest wrist-to-key path). So a key of sweep k moves at most
    Phi_k R_k, Phi_k = sum of |angle change| (radians) over the DOFs of the joints on the
    sweep's chain (wrist included). The position curve is the linear operator W on the keys
    (T(t) = W(t) keys), so T moves at most Lambda_k Phi_k R_k, Lambda_k = max_t sum_i |W_i(t)|
    (its Lebesgue constant). The orientation curve (slerp between key frames) turns by at most
    2 Phi_k (a key frame by Phi_k, the interpolated twist between two keys by as much again), so
    the offset l = (d cos theta, d sin theta, h) moves at most 2 Phi_k |l|. The weights are a
    convex combination, so vertex i moves at most max over its weighted sweeps k of
    Phi_k (Lambda_k R_k + 2 |l_ik|). A vertex whose sweeps' chains do not change must not move.
    """
    on_chain, reach, lebesgue, offset = terms
    phi = (np.abs(np.radians(change_deg))[None, :] * on_chain).sum(axis=1)
    per = phi[None, :] * (lebesgue * reach)[None, :] + 2 * phi[None, :] * offset
    return np.where(rig.weights > 0, per, 0.0).max(axis=1)


def pose_strategy(rig):
    """Angles inside the limits, with about half the DOFs at 0 (so some digits stay still)."""
    unit = st.lists(st.floats(0, 1), min_size=len(DOF_NAMES), max_size=len(DOF_NAMES))
    mask = st.lists(st.booleans(), min_size=len(DOF_NAMES), max_size=len(DOF_NAMES))
    lo, hi = rig.dofs.lower, rig.dofs.upper
    return st.tuples(unit, mask).map(
        lambda um: np.where(um[1], lo + np.array(um[0]) * (hi - lo), 0.0))


BOUNDED = ["sweep", "palm", "crease"]
"""The stages :func:`displacement_bound` is derived for (the palm's grid rides the sweeps)."""
FOLD_LIPSCHITZ = 3.0
"""The default stack's moves for a 0.1 deg change stay within this multiple of the bound."""


@given(data=st.data())
def test_random_poses_give_finite_bounded_points(rig, bound_terms, data):
    """Every pose inside the limits deforms to finite points, no vertex moves farther than
    :func:`displacement_bound` of the pose (relative to rest), and vertices driven only by
    joints at rest stay exactly where they are."""
    angles = data.draw(pose_strategy(rig))
    pts = deform(rig, angles[None], deformers=BOUNDED)[0]
    assert np.all(np.isfinite(pts))
    assert np.all(np.isfinite(deform(rig, angles[None])[0]))  # the default stack too
    moved = np.linalg.norm(pts - rig.rest_points, axis=1)
    bound = displacement_bound(rig, bound_terms, angles)
    tol = 1e-6 * rig.frame.length
    assert np.all(moved <= bound + tol), float((moved - bound).max())


@given(data=st.data())
def test_deformation_is_continuous_in_the_angles(rig, bound_terms, data):
    """A change of at most 0.1 deg per DOF from any pose inside the limits moves no vertex
    farther than :func:`displacement_bound` of the change, which is at most
    0.1 deg x (DOFs on one chain) x max_k (Lambda_k R_k + 2 max |l|) -- a small fraction of
    the hand's size (checked below against its length)."""
    angles = data.draw(pose_strategy(rig))
    step = np.array(data.draw(st.lists(st.floats(-0.1, 0.1), min_size=len(DOF_NAMES),
                                       max_size=len(DOF_NAMES))))
    poses = np.stack([angles, np.clip(angles + step, rig.dofs.lower, rig.dofs.upper)])
    a, b = deform(rig, poses, deformers=BOUNDED)
    moved = np.linalg.norm(b - a, axis=1)
    bound = displacement_bound(rig, bound_terms, np.full(len(DOF_NAMES), 0.1))
    assert np.all(moved <= bound + 1e-6 * rig.frame.length)
    assert bound.max() <= 0.1 * rig.frame.length  # 0.1 deg never moves a vertex 10% of L
    # the fold stages add moves that are continuous too (no jump where a rule switches on)
    fa, fb = deform(rig, poses)
    assert np.all(np.isfinite(fb))
    assert np.linalg.norm(fb - fa, axis=1).max() <= FOLD_LIPSCHITZ * bound.max() + \
        1e-6 * rig.frame.length


# --- corruption of the stored rig arrays ----------------------------------------------------

@pytest.fixture(scope="module")
def anim_files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("fuzz")
    usdhand.write_sample(usdhand.make_sample_hand(1500, "right"), str(d / "hand.usda"))
    usdhand.rig_file(str(d / "hand.usda"), str(d / "rigged.usda"))
    usdhand.animate_file(str(d / "rigged.usda"), "fist", str(d / "anim.usda"), frames="1:4")
    stage = Usd.Stage.Open(str(d / "anim.usda"))
    out = {"anim": d / "anim.usda", "dir": d}
    for ext in ("usda", "usdc"):  # one self-contained file each (the whole rig in it)
        out[ext] = d / f"flat.{ext}"
        stage.Export(str(out[ext]))
    return out


ARRAY_KINDS = ["nan", "inf", "truncate", "extend", "empty", "block", "scale", "perturb",
               "set"]
MUST_REJECT = {"nan", "inf", "truncate", "extend", "empty", "block"}
NOT_LENGTH_CHECKED = {"hand:deformers", "hand:sourceJoints"}


def _corrupt(value, kind: str, draw):
    """A corrupted copy of an attribute value (a Vt array, or a scalar)."""
    if isinstance(value, (str, int, float)) or hasattr(value, "GetLength"):  # scalars
        bad = {"nan": np.nan, "inf": np.inf}.get(kind)
        if bad is not None:
            if isinstance(value, float):
                return bad
            if hasattr(value, "GetLength"):  # a Gf vector
                v = type(value)(value)
                v[draw(st.integers(0, len(v) - 1))] = bad
                return v
            return None
        if kind != "set":
            return None
        if isinstance(value, str):
            return draw(st.sampled_from(["", "bogus", "left", "right", "skin"]))
        if isinstance(value, int):
            return draw(st.integers(-5, 9))
        return value * draw(st.sampled_from([-1.0, 0.0, 1e-9, 1e9]))
    items = list(value)
    n = len(items)
    if kind == "truncate" and n:
        return items[:draw(st.integers(0, n - 1))]
    if kind == "extend":
        return items + items[-1:] * draw(st.integers(1, 3)) if n else None
    if kind == "empty":
        return []
    i = draw(st.integers(0, max(n - 1, 0))) if n else 0
    first = items[0] if n else None
    if isinstance(first, str):
        items[i] = "bogus"
        return items if kind in ("set", "perturb") else None
    if isinstance(first, (int, np.integer)) and not isinstance(first, bool):
        items[i] = draw(st.integers(-1000, 1000))
        return items if kind in ("set", "scale", "perturb") else None
    a = np.array(value, dtype=np.float64)
    if a.size == 0:
        return None
    flat = a.reshape(len(a), -1)
    c = draw(st.integers(0, flat.shape[1] - 1))
    if kind == "nan":
        flat[i, c] = np.nan
    elif kind == "inf":
        flat[i, c] = draw(st.sampled_from([np.inf, -np.inf]))
    elif kind == "scale":
        flat *= draw(st.sampled_from([-1.0, 0.0, 1e-6, 3.0, 1e6]))
    elif kind == "perturb":
        flat[i, c] += draw(st.floats(-1.0, 1.0))
    elif kind == "set":
        flat[i, c] = draw(st.floats(-1e6, 1e6))
    return a.reshape(np.shape(np.array(value)))


def _to_vt(attr, new):
    """``new`` (list/array) in the attribute's own value type."""
    vt = attr.GetTypeName().type.pythonClass
    if isinstance(new, np.ndarray):
        if attr.GetTypeName() == Sdf.ValueTypeNames.QuatdArray:
            from pxr import Gf

            return Vt.QuatdArray([Gf.Quatd(float(q[3]), Gf.Vec3d(*map(float, q[:3])))
                                  for q in new])
        if hasattr(vt, "FromNumpy"):
            dtype = np.float32 if "float" in str(attr.GetTypeName()) or \
                "3f" in str(attr.GetTypeName()) else np.float64
            return vt.FromNumpy(np.ascontiguousarray(new, dtype=dtype))
    return vt(new) if vt is not None else new


def _names_attribute(exc: Exception, name: str) -> bool:
    text = " ".join([str(exc)] + [str(p) for p in getattr(exc, "problems", [])])
    return name in text


def _deform_finite(prim, r) -> None:
    angles = read_pose(prim, [1.0, 4.0], r)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # clamping warnings
        pts = deform(r, angles)
    assert np.all(np.isfinite(pts)), "an accepted rig produced NaN points"


@given(data=st.data())
def test_corrupted_rig_arrays_are_rejected_with_a_clear_error(anim_files, data):
    """One attribute of the stored rig corrupted at random: the reader either rejects it with
    a RigError/UsdInputError/PoseError naming the attribute (always, for NaN/inf, wrong
    lengths and missing values), or accepts a rig that still deforms to finite points."""
    names = [a.name for a in ATTRIBUTES] + ["points", "hand:pose:angles", "hand:pose:dofs"]
    name = data.draw(st.sampled_from(names))
    kind = data.draw(st.sampled_from(ARRAY_KINDS))
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.subLayerPaths.append(str(anim_files["anim"]))
    stage = Usd.Stage.Open(layer)
    prim = stage.GetPrimAtPath(MESH)
    attr = prim.GetAttribute(name)
    assume(attr.HasAuthoredValue())  # optional data this rig lacks (hand:skin:*, no input weights)
    times = [Usd.TimeCode(t) for t in attr.GetTimeSamples()] or [Usd.TimeCode.Default()]
    tc = data.draw(st.sampled_from(times))
    if kind == "block":
        attr.Block()
    else:
        new = _corrupt(attr.Get(tc), kind, data.draw)
        assume(new is not None)
        attr.Set(_to_vt(attr, new), tc)
    try:
        r = read_rig(prim)
        _deform_finite(prim, r)
    except CLEAN_ERRORS as exc:
        event(f"rejected ({'must' if kind in MUST_REJECT else 'may'} reject)")
        assert MESH in str(exc)
        if kind in MUST_REJECT or _names_attribute(exc, name):
            assert _names_attribute(exc, name), (name, kind, str(exc))
        return
    required = name not in ("hand:sourceJoints", "hand:pose:dofs") and \
        not (name == "hand:pose:angles" and kind == "block")
    must = kind in MUST_REJECT and required and not (
        kind in ("truncate", "extend") and name in NOT_LENGTH_CHECKED)
    assert not must, f"{kind} of {name} was accepted"
    event("accepted, deforms to finite points")


# --- corruption of whole files, through the CLI ---------------------------------------------

_EXAMPLES = itertools.count()


@given(data=st.data())
@pytest.mark.parametrize("fmt", ["usda", "usdc"])
def test_corrupted_usd_files_never_crash_the_cli(anim_files, fmt, data):
    """Random byte damage to a self-contained rigged, animated file (flips, truncation,
    zeroed runs, insertions): ``usdhand bake`` exits 2 with one line naming the file, or
    bakes finite points. Never a traceback, never NaN output."""
    raw = bytearray(anim_files[fmt].read_bytes())
    kind = data.draw(st.sampled_from(["flip", "truncate", "zero", "insert"]))
    at = data.draw(st.integers(0, len(raw) - 1))
    if kind == "flip":
        for _ in range(data.draw(st.integers(1, 16))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    elif kind == "truncate":
        raw = raw[:at]
    elif kind == "zero":
        n = data.draw(st.integers(1, 64))
        raw[at:at + n] = bytes(len(raw[at:at + n]))
    else:
        raw[at:at] = bytes(data.draw(st.lists(st.integers(0, 255), min_size=1, max_size=16)))
    # a new name per example: reloading one name in this process would read each damaged
    # file here, unprobed (the CLI's probe skips layers already open), and could corrupt
    # this process's heap or allocate what a damaged count asks for
    src = anim_files["dir"] / f"broken{next(_EXAMPLES)}.{fmt}"
    out = anim_files["dir"] / f"baked_{fmt}.usdc"
    src.write_bytes(bytes(raw))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["bake", str(src), "-o", str(out), "--frames", "1:2"])
    lines = [ln for ln in err.getvalue().splitlines() if not ln.startswith("usdhand: warning")]
    event(f"exit {rc}")
    if rc == 0:
        stage = Usd.Stage.Open(str(out))
        mesh = UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))
        for t in (1, 2):
            assert np.all(np.isfinite(np.array(mesh.GetPointsAttr().Get(t))))
        del stage
        Sdf.Layer.Find(str(out)) and Sdf.Layer.Find(str(out)).Reload(force=True)
    else:
        assert rc == 2, err.getvalue()
        assert len(lines) == 1 and lines[0].startswith("usdhand bake: error: ")
        assert src.name in lines[0] or MESH in lines[0], lines[0]
    src.unlink()


# --- hostile glTF files: URIs, the node graph, accessors -------------------------------------

GLTF_URIS = ["inside.bin", "./inside.bin", "sub/../inside.bin", "inside%2Ebin",
             "../outside/secret.bin", "%2e%2e/outside/secret.bin", "link.bin", "/etc/passwd",
             "/proc/self/environ", "/dev/zero", "/dev/stdin", "file:inside.bin",
             "http://127.0.0.1:9/x", "data:application/octet-stream;base64,AAAA", "", "pipe",
             "sub", "inside.bin%00", "%ff%fe", "C:inside.bin", "..\\inside.bin"]
"""Buffer URIs the fuzzer picks from (plus random text); only the first four name the
in-folder buffer."""
LEAK = b"LEAK" + bytes(range(255, -1, -1)) * 8


@pytest.fixture(scope="module")
def gltf_base(tmp_path_factory):
    """A sample-hand glTF whose TEXCOORD_0 reads ``buffers[1]`` (tests/gltf_hostile.py), its
    in-folder buffer, a canary outside the folder, a symlink to it, a FIFO and a folder."""
    from gltf_hostile import leak_doc, sample_doc

    root = tmp_path_factory.mktemp("gltf_fuzz")
    (root / "in" / "sub").mkdir(parents=True)
    (root / "outside").mkdir()
    (root / "outside" / "secret.bin").write_bytes(LEAK)
    inside = bytes(reversed(LEAK))
    (root / "in" / "inside.bin").write_bytes(inside)
    (root / "in" / "link.bin").symlink_to(root / "outside" / "secret.bin")
    os.mkfifo(root / "in" / "pipe")
    doc, blob = leak_doc(*sample_doc(), "inside.bin", len(LEAK))
    return {"root": root, "doc": doc, "blob": blob}


def _mutate_gltf(doc: dict, draw) -> list[str]:
    """Apply 1-4 random mutations to ``doc`` in place; return what was done (for events)."""
    done = []
    nodes = doc["nodes"]
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["uri", "uri_text", "byte_length", "edge", "cut",
                                     "chain", "matrix", "trs", "name", "accessor", "scene"]))
        done.append(kind)
        if kind == "uri":
            doc["buffers"][1]["uri"] = draw(st.sampled_from(GLTF_URIS))
        elif kind == "uri_text":
            doc["buffers"][1]["uri"] = draw(st.text(max_size=30))
        elif kind == "byte_length":
            doc["buffers"][draw(st.integers(0, 1))]["byteLength"] = draw(st.one_of(
                st.integers(-5, 1 << 40), st.floats(allow_nan=False), st.none()))
        elif kind == "edge":  # a child edge anywhere: cycles, two parents, self loops
            a, b = draw(st.integers(0, len(nodes) - 1)), draw(st.integers(-2, len(nodes) + 2))
            nodes[a].setdefault("children", []).append(b)
        elif kind == "cut":  # a node loses its children (joints leave the scene)
            nodes[draw(st.integers(0, len(nodes) - 1))].pop("children", None)
        elif kind == "chain":  # a long parent chain above a node
            below = draw(st.integers(0, len(nodes) - 1))
            parent = next((i for i, nd in enumerate(nodes) if below in nd.get("children", [])),
                          None)
            n, first = draw(st.sampled_from([1, 10, 300, 3000])), len(nodes)
            for i in range(n):
                nodes.append({"name": draw(st.sampled_from([f"l{i}", "wrist", "index_tip"])),
                              "children": [first + i + 1] if i + 1 < n else [below]})
            if parent is not None:
                kids = nodes[parent]["children"]
                kids[kids.index(below)] = first
        elif kind == "matrix":
            node = nodes[draw(st.integers(0, len(nodes) - 1))]
            m = node.get("matrix")
            if not (isinstance(m, list) and len(m) == 16):  # an earlier mutation broke it
                m = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
            m = list(m)
            m[draw(st.integers(0, 15))] = draw(st.sampled_from(
                [1e30, -1e30, 1e300, 1e400, float("nan"), 0.0, 1e6, "x", None]))
            node["matrix"] = m if draw(st.booleans()) else m[:draw(st.integers(0, 15))]
        elif kind == "trs":
            node = nodes[draw(st.integers(0, len(nodes) - 1))]
            node.pop("matrix", None)
            field, size = draw(st.sampled_from([("translation", 3), ("rotation", 4),
                                                ("scale", 3)]))
            node[field] = draw(st.lists(st.sampled_from([0.0, 1.0, -1.0, 1e5, 1e30, 1e400,
                                                         float("nan")]),
                                        min_size=size - 1, max_size=size + 1))
        elif kind == "name":
            nodes[draw(st.integers(0, len(nodes) - 1))]["name"] = draw(st.sampled_from(
                ["wrist", "index_tip", "", "_" * 5000, "Left_wrist", 7, None]))
        elif kind == "accessor":
            acc = doc["accessors"][draw(st.integers(0, len(doc["accessors"]) - 1))]
            field = draw(st.sampled_from(["count", "byteOffset", "bufferView",
                                          "componentType"]))
            acc[field] = draw(st.one_of(st.integers(-3, 1 << 41), st.sampled_from(
                [None, "7", 1.5, 5121, 5126])))
        else:
            doc["scenes"][0]["nodes"] = draw(st.lists(st.integers(-1, len(nodes)),
                                                      max_size=3))
    return done


@given(data=st.data())
def test_mutated_gltf_files_are_read_or_refused_in_one_line(gltf_base, data):
    """A sample-hand glTF mutated at random (buffer URIs, byte lengths, the node graph:
    extra edges, cycles, cut subtrees, parent chains up to 3,000 nodes; matrices and TRS with
    huge, infinite or NaN values; names; accessor fields; the scene's roots): the reader
    either returns a hand with finite points and rest joints within range, whose uvs never
    carry the canary outside the folder, or refuses it with one GltfError line naming the
    file. Never another exception, never a hang on the FIFO, never a read outside."""
    from gltf_hostile import pack

    from usdhand.io.gltf import RANGE, GltfError, read_gltf

    doc = json.loads(json.dumps(gltf_base["doc"]))
    done = _mutate_gltf(doc, data.draw)
    kind = data.draw(st.sampled_from(["glb", "embedded"]))
    src = gltf_base["root"] / "in" / f"fuzz.{'glb' if kind == 'glb' else 'gltf'}"
    pack(src, doc, gltf_base["blob"], kind)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            asset = read_gltf(src)
    except GltfError as exc:
        event("refused")
        assert str(exc).startswith(f"{src}: ") and "\n" not in str(exc), str(exc)
        return
    event(f"read ({', '.join(sorted(set(done)))})")
    assert np.all(np.isfinite(asset.points)) and np.all(np.isfinite(asset.joint_matrices))
    size = float(np.linalg.norm(np.ptp(asset.points, axis=0))) or 1.0
    assert np.abs(asset.joint_matrices[:, 3, :3]).max() <= RANGE * size
    if asset.uvs is not None:
        gl = np.stack([asset.uvs[:, 0], 1.0 - asset.uvs[:, 1]], axis=1)
        got = np.round(gl * 255).astype(np.uint8).tobytes()
        assert LEAK[:64] not in got, "a buffer outside the folder was read"
