"""Every user mistake: one line on stderr naming the file, prim or attribute, exit code 2, no
traceback (``--debug`` shows one), and no output file. Degenerate triangles and non-manifold
edges only warn."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt

import usdhand
from usdhand.cli import main

MESH = "/Hand/SampleHand"


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("errors")
    f = {"hand": d / "hand.usda", "rigged": d / "rigged.usda", "anim": d / "anim.usda"}
    usdhand.write_sample(usdhand.make_sample_hand(1500, "right"), str(f["hand"]))
    usdhand.rig_file(str(f["hand"]), str(f["rigged"]))
    usdhand.animate_file(str(f["rigged"]), "fist", str(f["anim"]), frames="1:12")
    baked = d / "baked.usdc"
    usdhand.bake(str(f["anim"]), str(baked))
    f["baked"] = baked
    return f


def over(src: Path, out: Path, edit) -> Path:
    """A user layer that sublayers ``src`` and changes the mesh prim with ``edit(prim)``."""
    layer = Sdf.Layer.CreateNew(str(out))
    layer.subLayerPaths.append(str(src))
    stage = Usd.Stage.Open(layer)
    edit(stage.GetPrimAtPath(MESH))
    layer.Save()
    return out


def one_line_error(capsys, args: list[str], *words: str) -> str:
    """Run the CLI in-process; assert exit 2 and a single error line containing ``words``."""
    rc = main(args)
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("usdhand: warning:")]
    assert rc == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"usdhand {args[0]}: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def test_missing_file(capsys, tmp_path):
    one_line_error(capsys, ["info", str(tmp_path / "none.usda")], "none.usda", "no such file")


@pytest.mark.parametrize("verb", ["rig", "bake", "info"])
def test_a_folder_is_not_an_input(capsys, tmp_path, verb):
    folder = tmp_path / "d.usda"
    folder.mkdir()
    args = [verb, str(folder)] + ([] if verb == "info" else ["-o", str(tmp_path / "o.usda")])
    one_line_error(capsys, args, "d.usda", "not a file")


def test_unreadable_file(capsys, files, tmp_path, monkeypatch):
    """A file without read permission (simulated when running as root, who reads anyway)."""
    src = tmp_path / "locked.usda"
    shutil.copy(files["anim"], src)
    src.chmod(0)
    real_access = os.access
    if os.geteuid() == 0:
        monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if str(p) == str(src)
                            else real_access(p, mode, **kw))
    one_line_error(capsys, ["bake", str(src), "-o", str(tmp_path / "o.usdc")], "locked.usda",
                   "not readable")


@pytest.mark.parametrize("name,content,words", [
    ("hand.txt", b"hello", ["hand.txt", "unsupported file type"]),
    ("hand.usda", b"this is not usd\n", ["hand.usda", "not a valid usda layer"]),
    ("hand.usdc", b"PXR-USDC" + bytes(100), ["hand.usdc", "cannot open as USD"]),
    ("hand.glb", b"garbage!" * 4, ["hand.glb", "not a glTF/GLB file"]),
    ("hand.gltf", b"{not json", ["hand.gltf", "not a glTF/GLB file"]),
])
def test_not_usd_or_gltf(capsys, tmp_path, name, content, words):
    src = tmp_path / name
    src.write_bytes(content)
    one_line_error(capsys, ["rig", str(src), "-o", str(tmp_path / "o.usda")], *words)
    assert not (tmp_path / "o.usda").exists()


def test_gltf_where_usd_is_needed(capsys, glb_path, tmp_path):
    one_line_error(capsys, ["bake", str(glb_path), "-o", str(tmp_path / "o.usdc")],
                   glb_path.name, "not USD", "usdhand rig")


@pytest.mark.parametrize("cut", [0.5, 0.99])
def test_corrupted_usdc(capsys, files, tmp_path, cut):
    data = files["baked"].read_bytes()
    bad = tmp_path / "baked.usdc"
    bad.write_bytes(data[:int(len(data) * cut)])
    for args in (["info", str(bad)], ["bake", str(bad), "-o", str(tmp_path / "o.usdc")]):
        one_line_error(capsys, args, "baked.usdc", "corrupt")
    assert not (tmp_path / "o.usdc").exists()


def test_missing_sublayer(capsys, files, tmp_path):
    moved = tmp_path / "anim.usda"
    shutil.copy(files["anim"], moved)  # its sublayer ./rigged.usda is not beside it
    one_line_error(capsys, ["bake", str(moved), "-o", str(tmp_path / "o.usdc")],
                   "anim.usda", "rigged.usda", "not found")


def test_no_mesh(capsys, tmp_path):
    src = tmp_path / "empty.usda"
    stage = Usd.Stage.CreateNew(str(src))
    UsdGeom.Xform.Define(stage, "/World")
    stage.Save()
    one_line_error(capsys, ["rig", str(src), "-o", str(tmp_path / "o.usda")], "empty.usda",
                   "no UsdGeom.Mesh")
    one_line_error(capsys, ["info", str(src)], "empty.usda", "no mesh with a HandRigAPI rig")


def test_several_meshes_need_prim(capsys, files, tmp_path):
    two = tmp_path / "two.usda"
    layer = Sdf.Layer.CreateNew(str(two))
    layer.subLayerPaths.append(str(files["rigged"]))
    stage = Usd.Stage.Open(layer)
    stage.DefinePrim("/Hand2").GetReferences().AddReference(str(files["rigged"]), "/Hand")
    layer.Save()
    for args in (["rig", str(two), "-o", str(tmp_path / "o.usda")],
                 ["animate", str(two), "--preset", "fist", "-o", str(tmp_path / "o.usda")],
                 ["info", str(two)]):
        one_line_error(capsys, args, "two.usda", "several", "--prim")
    assert main(["info", str(two), "--prim", "/Hand2/SampleHand"]) == 0


@pytest.mark.parametrize("keep,missing", [
    (lambda n: "little" not in n, "little_cmc"),
    (lambda n: n.count("/") < 2, "thumb_mp"),
])
def test_skeleton_not_a_whole_hand(capsys, files, tmp_path, keep, missing):
    def cut(prim):
        skel = UsdSkel.Skeleton(prim.GetStage().GetPrimAtPath("/Hand/Skeleton"))
        joints = list(skel.GetJointsAttr().Get())
        idx = [i for i, n in enumerate(joints) if keep(n)]
        skel.GetJointsAttr().Set([joints[i] for i in idx])
        for attr in (skel.GetBindTransformsAttr(), skel.GetRestTransformsAttr()):
            v = attr.Get()
            attr.Set([v[i] for i in idx])

    src = over(files["hand"], tmp_path / "cut.usda", cut)
    one_line_error(capsys, ["rig", str(src), "-o", str(tmp_path / "o.usda")],
                   "/Hand/Skeleton", "not a complete hand", missing)


def _set_points(prim, change):
    attr = prim.GetAttribute("points")
    a = np.array(attr.Get(), dtype=np.float32)
    change(a)
    attr.Set(Vt.Vec3fArray.FromNumpy(a))


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_points(capsys, files, tmp_path, value):
    def bad(a):
        a[7, 1] = value

    src = over(files["hand"], tmp_path / "p.usda", lambda p: _set_points(p, bad))
    one_line_error(capsys, ["rig", str(src), "-o", str(tmp_path / "o.usda")], "p.usda",
                   "points", "NaN or infinite")
    anim = over(files["anim"], tmp_path / "a.usda", lambda p: _set_points(p, bad))
    one_line_error(capsys, ["bake", str(anim), "-o", str(tmp_path / "o.usdc")], "a.usda",
                   f"{MESH}.points", "NaN or infinite")
    assert not (tmp_path / "o.usda").exists() and not (tmp_path / "o.usdc").exists()


def _angles(values_at):
    def edit(prim):
        attr = prim.GetAttribute("hand:pose:angles")
        for t in attr.GetTimeSamples():
            a = np.array(attr.Get(t), dtype=np.float32)
            attr.Set(Vt.FloatArray.FromNumpy(values_at(t, a)), t)
    return edit


def _poke(t, a, value, frame=5.0):
    if t == frame:
        a = a.copy()
        a[3] = value
    return a


@pytest.mark.parametrize("edit,words", [
    (_angles(lambda t, a: _poke(t, a, np.nan)), ["NaN or infinite angle", "time 5"]),
    (_angles(lambda t, a: _poke(t, a, -np.inf)), ["NaN or infinite angle", "time 5"]),
    (_angles(lambda t, a: a[:-2] if t == 7 else a), ["23 angles at time 7", "expected 25"]),
    (lambda p: p.GetAttribute("hand:pose:dofs").Set(["index_mp_flex", "bogus_flex"]),
     ["hand:pose:dofs", "bogus_flex"]),
])
def test_bad_pose(capsys, files, tmp_path, edit, words):
    src = over(files["anim"], tmp_path / "pose.usda", edit)
    one_line_error(capsys, ["bake", str(src), "-o", str(tmp_path / "o.usdc")], "pose.usda",
                   "hand:pose:", *words)
    assert not (tmp_path / "o.usdc").exists()
    assert main(["info", str(src)]) == 1


def test_no_pose_samples(capsys, files, tmp_path):
    one_line_error(capsys, ["bake", str(files["rigged"]), "-o", str(tmp_path / "o.usdc")],
                   "rigged.usda", "hand:pose:angles", "no pose time samples")


@pytest.mark.parametrize("verb,spec,words", [
    ("bake", "1:x", ["expected A:B"]), ("bake", "7", ["expected A:B"]),
    ("bake", "0:12", ["outside the stage's range 1:12"]),
    ("bake", "5:40", ["outside the stage's range"]), ("bake", "9:3", ["A <= B"]),
    ("bake", "nan:3", ["finite"]), ("animate", "1:2:3", ["expected integers A:B"]),
    ("animate", "5:5", ["A < B"]),
])
def test_bad_frames(capsys, files, tmp_path, verb, spec, words):
    src = files["anim"] if verb == "bake" else files["rigged"]
    args = [verb, str(src), "-o", str(tmp_path / "o.usda"), "--frames", spec]
    if verb == "animate":
        args += ["--preset", "fist"]
    one_line_error(capsys, args, "--frames", *words)
    assert not (tmp_path / "o.usda").exists()


@pytest.mark.parametrize("target", ["anim", "rigged", "hand"])
def test_output_is_an_input(capsys, files, target):
    """The input itself, or any layer it sublayers, is never overwritten."""
    before = files[target].read_bytes()
    one_line_error(capsys, ["bake", str(files["anim"]), "-o", str(files[target])],
                   files[target].name, "output path is an input")
    assert files[target].read_bytes() == before


def test_output_in_a_missing_folder(capsys, files, tmp_path):
    one_line_error(capsys, ["bake", str(files["anim"]), "-o", str(tmp_path / "no" / "o.usdc")],
                   "o.usdc", "does not exist")


def test_output_in_a_read_only_folder(capsys, files, tmp_path, monkeypatch):
    """A read-only folder (simulated when running as root, for whom it is writable)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    real_access = os.access
    if os.geteuid() == 0:
        monkeypatch.setattr(os, "access", lambda p, mode, **kw: False
                            if str(p) == str(ro) and mode & os.W_OK
                            else real_access(p, mode, **kw))
    try:
        one_line_error(capsys, ["bake", str(files["anim"]), "-o", str(ro / "o.usdc")],
                       "o.usdc", "not writable")
        assert os.listdir(ro) == []
    finally:
        ro.chmod(0o755)


def test_newer_schema_version(capsys, files, tmp_path):
    src = over(files["anim"], tmp_path / "new.usda",
               lambda p: p.GetAttribute("hand:schemaVersion").Set(99))
    for args in (["bake", str(src), "-o", str(tmp_path / "o.usdc")],
                 ["animate", str(src), "--preset", "fist", "-o", str(tmp_path / "o.usda")]):
        one_line_error(capsys, args, "new.usda", "hand:schemaVersion", "99",
                       "newer than this usdhand")
    assert main(["info", str(src)]) == 1
    assert "version 99 is newer" in capsys.readouterr().out


def test_info_lists_every_problem(capsys, files, tmp_path):
    def corrupt(prim):
        w = prim.GetAttribute("primvars:hand:sweepWeights")
        a = np.array(w.Get(), dtype=np.float32)
        w.Set(Vt.FloatArray.FromNumpy(a[:-5]))
        t = prim.GetAttribute("hand:binding:t")
        a = np.array(t.Get(), dtype=np.float32)
        a[3] = np.nan
        t.Set(Vt.FloatArray.FromNumpy(a))
        prim.GetAttribute("hand:dof:upperLimits").Set(Vt.FloatArray([1.0, 2.0]))

    src = over(files["anim"], tmp_path / "bad.usda", corrupt)
    assert main(["info", str(src)]) == 1
    out = capsys.readouterr().out
    for words in ("primvars:hand:sweepWeights: 7495 values, expected 7500",
                  "hand:binding:t: 1 values are NaN", "hand:dof:upperLimits: 2 values"):
        assert words in out, out
    assert "validation: FAILED (3 errors" in out
    one_line_error(capsys, ["bake", str(src), "-o", str(tmp_path / "o.usdc")],
                   "bad.usda", "invalid rig", "hand:dof:upperLimits", "2 more problems")


def test_degenerate_and_non_manifold_faces_warn_and_go_on(capsys, files, tmp_path):
    def add_faces(prim):
        mesh = UsdGeom.Mesh(prim)
        idx = list(mesh.GetFaceVertexIndicesAttr().Get())
        counts = list(mesh.GetFaceVertexCountsAttr().Get())
        # a zero-area triangle, and a third triangle on an existing edge
        mesh.GetFaceVertexIndicesAttr().Set(idx + [0, 0, 1] + idx[:2] + [idx[5]])
        mesh.GetFaceVertexCountsAttr().Set(counts + [3, 3])

    src = over(files["hand"], tmp_path / "faces.usda", add_faces)
    rigged, anim = tmp_path / "r.usda", tmp_path / "a.usda"
    assert main(["rig", str(src), "-o", str(rigged)]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "1 degenerate triangle" in err and "non-manifold edge" in err
    assert main(["animate", str(rigged), "--preset", "fist", "-o", str(anim),
                 "--frames", "1:4"]) == 0
    assert main(["bake", str(anim), "-o", str(tmp_path / "b.usdc")]) == 0
    stage = Usd.Stage.Open(str(tmp_path / "b.usdc"))
    pts = np.array(UsdGeom.Mesh(stage.GetPrimAtPath(MESH)).GetPointsAttr().Get(4))
    assert np.all(np.isfinite(pts))
    assert main(["info", str(anim)]) == 0
    assert "2 warnings" in capsys.readouterr().out


def test_debug_shows_the_traceback(files, tmp_path):
    args = ["bake", str(files["rigged"]), "-o", str(tmp_path / "o.usdc")]
    quiet = subprocess.run([sys.executable, "-m", "usdhand.cli", *args], capture_output=True,
                           text=True, check=False)
    loud = subprocess.run([sys.executable, "-m", "usdhand.cli", "--debug", *args],
                          capture_output=True, text=True, check=False)
    assert quiet.returncode == loud.returncode == 2
    assert "Traceback" not in quiet.stderr and len(quiet.stderr.strip().splitlines()) == 1
    assert "Traceback" in loud.stderr and "InvalidRigError" in loud.stderr


def test_a_crash_of_the_usd_reader_becomes_one_line(tmp_path, monkeypatch, capsys):
    """usd-core's crate reader can die by SIGSEGV on a damaged .usdc (the fuzz run found
    one); crate inputs are opened in a child process first, so such a crash is reported as
    one line and exit 2. The child is made to crash here, as the damaged file would."""
    from pxr import Usd

    import usdhand.usd.stage as stage_mod

    good = tmp_path / "ok.usdc"
    Usd.Stage.CreateInMemory().Export(str(good))
    assert stage_mod.is_crate(good)
    monkeypatch.setattr(stage_mod, "_read_everything",
                        lambda paths: os.kill(os.getpid(), signal.SIGSEGV))
    assert main(["bake", str(good), "-o", str(tmp_path / "out.usdc")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "usd-core's reader crashed on it (SIGSEGV)" in err[0]
    assert str(good) in err[0] and not (tmp_path / "out.usdc").exists()
