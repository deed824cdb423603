"""End to end through the Python API and the CLI: sample -> rig -> animate -> bake."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, assert_valid_usd
from pxr import Usd, UsdGeom

import usdhand
from usdhand.cli import main
from usdhand.deformers.stack import deform


def test_demo_bakes_one_sample_per_frame(demo_dir):
    stage = Usd.Stage.Open(str(demo_dir / "hand_fist_baked.usdc"))
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)
              and UsdGeom.Imageable(p).ComputePurpose() != UsdGeom.Tokens.guide]
    assert len(meshes) == 1
    mesh = UsdGeom.Mesh(meshes[0])
    frames = list(range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1))
    assert len(frames) == 48
    for attr in (mesh.GetPointsAttr(), mesh.GetNormalsAttr(), mesh.GetExtentAttr()):
        assert [int(t) for t in attr.GetTimeSamples()] == frames, attr.GetName()
    rest = np.array(mesh.GetPointsAttr().Get(Usd.TimeCode.Default()))
    for t in frames:
        p = np.array(mesh.GetPointsAttr().Get(t))
        n = np.array(mesh.GetNormalsAttr().Get(t))
        e = np.array(mesh.GetExtentAttr().Get(t))
        assert p.shape == rest.shape and np.all(np.isfinite(p)) and np.all(np.isfinite(n))
        assert np.all(p >= e[0] - 1e-6) and np.all(p <= e[1] + 1e-6)
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    # first frame is the rest pose; the last one is not
    np.testing.assert_allclose(np.array(mesh.GetPointsAttr().Get(frames[0])), rest, atol=1e-4)
    assert np.abs(np.array(mesh.GetPointsAttr().Get(frames[-1])) - rest).max() > 1.0
    assert stage.GetTimeCodesPerSecond() == 24
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)


def test_demo_stages_are_valid_usd(demo_dir):
    for name in ("hand.usda", "hand_rigged.usda", "hand_fist.usda", "hand_fist_baked.usdc"):
        assert_valid_usd(Usd.Stage.Open(str(demo_dir / name)))


def test_fresh_process_sees_hand_rig_api(demo_dir):
    code = ("import usdhand, sys\nfrom pxr import Usd, UsdGeom\n"
            f"s = Usd.Stage.Open({str(demo_dir / 'hand_fist_baked.usdc')!r})\n"
            "m = [p for p in s.Traverse() if p.IsA(UsdGeom.Mesh)][0]\n"
            "sys.exit(0 if m.HasAPI('HandRigAPI') else 3)\n")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_bake_leaves_inputs_untouched(demo_dir, tmp_path):
    inputs = [demo_dir / n for n in ("hand.usda", "hand_rigged.usda", "hand_fist.usda")]
    before = [p.read_bytes() for p in inputs]
    out = tmp_path / "again.usdc"
    assert main(["bake", str(demo_dir / "hand_fist.usda"), "-o", str(out), "--frames",
                 "10:12"]) == 0
    assert [p.read_bytes() for p in inputs] == before
    stage = Usd.Stage.Open(str(out))
    mesh = UsdGeom.Mesh([p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)][0])
    assert list(mesh.GetPointsAttr().GetTimeSamples()) == [10.0, 11.0, 12.0]


def test_bake_refuses_to_overwrite_its_input(demo_dir, capsys):
    target = demo_dir / "hand_fist.usda"
    before = target.read_bytes()
    assert main(["bake", str(target), "-o", str(target)]) == 2
    assert target.read_bytes() == before
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "hand_fist.usda" in err[0]


VERBS = ["demo", "sample", "rig", "animate", "bake", "render", "compare"]


@pytest.mark.parametrize("verb", VERBS)
def test_every_verb_has_help(verb):
    r = subprocess.run([sys.executable, "-m", "usdhand.cli", verb, "--help"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "usage:" in r.stdout


@pytest.mark.parametrize("verb", ["rig", "animate", "bake", "render"])
def test_missing_input_is_one_line_and_exit_2(verb, tmp_path):
    args = [verb, str(tmp_path / "nope.usda"), "-o", str(tmp_path / "out.usda")]
    if verb == "animate":
        args += ["--preset", "fist"]
    r = subprocess.run([sys.executable, "-m", "usdhand.cli", *args], capture_output=True,
                       text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "nope.usda" in lines[0] and "Traceback" not in r.stderr


def test_glb_through_the_cli(glb_path, tmp_path):
    rigged, anim, baked = tmp_path / "r.usda", tmp_path / "a.usda", tmp_path / "b.usdc"
    assert main(["rig", str(glb_path), "-o", str(rigged)]) == 0
    assert main(["animate", str(rigged), "--preset", "fist", "-o", str(anim),
                 "--frames", "1:6"]) == 0
    assert main(["bake", str(anim), "-o", str(baked)]) == 0
    for p in (rigged, anim, baked):
        assert_valid_usd(Usd.Stage.Open(str(p)))
    stage = Usd.Stage.Open(str(baked))
    mesh = UsdGeom.Mesh([p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)][0])
    assert len(mesh.GetPointsAttr().GetTimeSamples()) == 6
    rig = usdhand.read_rig(mesh.GetPrim())
    assert rig.frame.side == "right" and rig.weight_method == "skin"
    # seam duplicates (same rest position) deform identically
    from usdhand.geometry.mesh import weld

    seam, rep = weld(rig.rest_points)
    p = np.array(mesh.GetPointsAttr().Get(6))
    np.testing.assert_allclose(p, p[rep][seam], atol=1e-7)


def test_rig_round_trip_through_usd_keeps_the_rest_pose(demo_dir):
    stage = Usd.Stage.Open(str(demo_dir / "hand_rigged.usda"))
    mesh = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)][0]
    rig = usdhand.read_rig(mesh)
    assert np.abs(deform(rig, {})[0] - rig.rest_points).max() <= 1e-5 * rig.frame.length


def test_readme_example_runs(tmp_path):
    text = (ROOT / "README.md").read_text()
    start = text.index("```python\n", text.index("## Python API")) + len("```python\n")
    code = text[start:text.index("```", start)]
    env = dict(os.environ)
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                       text=True, env=env)
    assert r.returncode == 0, r.stderr


def test_joint_map_names_an_unknown_skeleton(glb_asset, tmp_path):
    """A UsdSkel hand whose joints have names no alias knows: refused without a map (exit 2,
    naming what is missing), rigged with ``--joint-map``."""
    import json

    from pxr import UsdSkel

    from usdhand.anatomy import JOINT_NAMES
    from usdhand.usd.authoring import write_sample

    src = tmp_path / "odd.usda"
    write_sample(glb_asset, str(src))
    stage = Usd.Stage.Open(str(src))
    skel = [UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)][0]
    rename = {n: f"J{i:02d}" for i, n in enumerate(JOINT_NAMES)}
    paths = [str(j) for j in skel.GetJointsAttr().Get()]
    skel.GetJointsAttr().Set(["/".join(rename[c] for c in p.split("/")) for p in paths])
    stage.GetRootLayer().Save()
    out = tmp_path / "rigged.usda"
    assert main(["rig", str(src), "-o", str(out)]) == 2 and not out.exists()
    jmap = tmp_path / "map.json"
    jmap.write_text(json.dumps({c: rename[c] for c in JOINT_NAMES}))
    assert main(["rig", str(src), "-o", str(out), "--joint-map", str(jmap)]) == 0
    rigged = Usd.Stage.Open(str(out))
    rig = usdhand.read_rig([p for p in rigged.Traverse() if p.IsA(UsdGeom.Mesh)][0])
    assert rig.source_joints[JOINT_NAMES.index("index_mp")].endswith("J06")
    assert np.abs(deform(rig, {})[0] - rig.rest_points).max() <= 1e-5 * rig.frame.length
