"""The ``lbs`` and ``dqs`` baseline stages agree with UsdSkel's C++ skinning, carry the input's
skin weights through rig, bake and USD round trips, and a third-party stage runs through
``usdhand bake --deformers`` from an entry point of its own distribution."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt
from scipy.spatial.transform import Rotation

from usdhand.cli import main
from usdhand.deformers.skin_stages import rig_skin_weights
from usdhand.deformers.stack import DeformerStack
from usdhand.geometry.blend_skinning import dqs, lbs
from usdhand.rig.pose import clamp_angles, pose_skeleton
from usdhand.rig.presets import preset_angles
from usdhand.rig.weights import joint_skin_weights
from usdhand.stages.registry import available
from usdhand.usd.rig_check import read_rig
from usdhand.usd.usdskel_skinning import usdskel_skin_points

KERNELS = {"lbs": lbs, "dqs": dqs}


def poses(rig) -> np.ndarray:
    """The full fist and a random pose within the limits, clamped."""
    rng = np.random.default_rng(4)
    fist = preset_angles("fist", 2)[-1]
    rand = rng.uniform(rig.dofs.lower, rig.dofs.upper)
    return clamp_angles(rig.dofs, np.stack([fist, rand]))


def deviation(rig, method: str) -> float:
    """Max distance between the stage's points and UsdSkel's, as a fraction of hand length."""
    angles = poses(rig)
    ours = DeformerStack(rig, [method]).evaluate(angles)
    rot, trans = pose_skeleton(rig, angles)
    idx, w = rig_skin_weights(rig)
    theirs = usdskel_skin_points(method, rig.rest_points, rot, trans, idx, w)
    moved = np.abs(theirs - rig.rest_points).max() / rig.frame.length
    assert moved > 0.1  # the poses really bend the hand
    return float(np.abs(ours - theirs).max() / rig.frame.length)


# ---- the kernels against UsdSkel ---------------------------------------------------------

@pytest.mark.parametrize("method", ["lbs", "dqs"])
@pytest.mark.parametrize("scaled", [False, True])
def test_kernels_match_usdskel_on_random_transforms(method, scaled):
    """Random rotations (every hemisphere, so antipodal joint quaternions occur), random
    influences, and joints with a non-rigid part (UsdSkel blends it linearly before DQS)."""
    rng = np.random.default_rng(7)
    joints, n, k = 7, 300, 4
    rot = Rotation.random(2 * joints, random_state=3).as_matrix().reshape(2, joints, 3, 3)
    if scaled:
        rot = rot @ (np.diag([1.3, 0.8, 1.1]) + 0.1 * rng.normal(size=(joints, 3, 3)))
    trans = rng.normal(size=(2, joints, 3))
    pts = rng.normal(size=(n, 3)).astype(np.float32).astype(np.float64)
    idx = rng.integers(0, joints, size=(n, k)).astype(np.int32)
    w = rng.random((n, k))
    w[rng.random((n, k)) < 0.2] = 0.0
    w[:, 0] += 0.01
    w = (w / w.sum(axis=1, keepdims=True)).astype(np.float32)
    ours = KERNELS[method](pts, rot, trans, idx, w)
    theirs = usdskel_skin_points(method, pts, rot, trans, idx, w)
    assert np.abs(ours - theirs).max() < 2e-6 * np.abs(theirs).max()


def test_dqs_is_rigid_for_one_joint_and_lbs_is_not_for_two():
    """DQS of a vertex split between two joints is a rigid motion (no candy-wrapper collapse):
    the blended point keeps its distance to the shared pivot; LBS shrinks it."""
    rot = np.stack([np.eye(3), Rotation.from_euler("x", 170, degrees=True).as_matrix()])[None]
    trans = np.zeros((1, 2, 3))
    idx, w = np.array([[0, 1]]), np.array([[0.5, 0.5]])
    pts = np.array([[0.0, 1.0, 0.0]])
    assert np.linalg.norm(dqs(pts, rot, trans, idx, w)) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.norm(lbs(pts, rot, trans, idx, w)) < 0.1


# ---- the stages on skinned hands ---------------------------------------------------------

@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_stages_match_usdskel_on_the_gltf_hand(glb_rig, method):
    assert glb_rig.skin_indices is not None  # the input's own weights, not derived ones
    assert deviation(glb_rig, method) < 1e-5


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_stages_match_usdskel_on_the_sample_hand(sample_rig, method):
    assert sample_rig.skin_indices is None  # no input weights: derived from the sweeps
    assert deviation(sample_rig, method) < 1e-5


def test_derived_weights_are_normalized_and_follow_the_sweeps(sample_rig):
    idx, w = joint_skin_weights(sample_rig)
    assert idx.shape == w.shape == (sample_rig.n_points, 4)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-6)
    assert idx.min() >= 0 and idx.max() < len(sample_rig.joint_names)
    # a fingertip vertex is skinned to its own finger's distal joint
    tip = np.argmax(sample_rig.rest_points @ sample_rig.frame.finger_dir)
    names = {sample_rig.joint_names[j] for j in idx[tip][w[tip] > 0.5]}
    assert names and all(n.endswith(("_dip", "_ip")) for n in names)


def test_stages_are_entry_points():
    from importlib.metadata import entry_points

    names = {ep.name: ep.value for ep in entry_points(group="usdhand.deformers")}
    assert names["lbs"] == "usdhand.deformers.skin_stages:LbsDeformer"
    assert names["dqs"] == "usdhand.deformers.skin_stages:DqsDeformer"
    assert {"lbs", "dqs"} <= set(available())


# ---- skin weights through rig, bake and USD ----------------------------------------------

def _mesh(stage) -> Usd.Prim:
    return next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)
                and UsdGeom.Imageable(p).ComputePurpose() != UsdGeom.Tokens.guide)


@pytest.fixture(scope="module")
def glb_files(glb_path, tmp_path_factory):
    d = tmp_path_factory.mktemp("glbskin")
    assert main(["rig", str(glb_path), "-o", str(d / "rig.usda")]) == 0
    assert main(["animate", str(d / "rig.usda"), "--preset", "fist", "-o",
                 str(d / "fist.usda"), "--frames", "1:3"]) == 0
    return d


def test_rig_stores_the_input_weights_and_usdskel_binding_agrees(glb_files, glb_asset):
    stage = Usd.Stage.Open(str(glb_files / "rig.usda"))
    prim = _mesh(stage)
    rig = read_rig(prim)
    np.testing.assert_array_equal(rig.skin_indices, glb_asset.skin_indices)
    np.testing.assert_allclose(rig.skin_weights, glb_asset.skin_weights, atol=1e-7)
    binding = UsdSkel.BindingAPI(prim)
    k = binding.GetJointIndicesPrimvar().GetElementSize()
    np.testing.assert_array_equal(
        np.array(binding.GetJointIndicesAttr().Get()).reshape(-1, k), rig.skin_indices)
    np.testing.assert_allclose(
        np.array(binding.GetJointWeightsAttr().Get()).reshape(-1, k), rig.skin_weights)


def test_rig_of_a_usdskel_mesh_keeps_its_joint_weights(glb_files, tmp_path):
    """A USD input bound to a Skeleton (the rigged glb itself): skel:jointIndices/jointWeights
    become hand:skin:*, unchanged."""
    out = tmp_path / "again.usda"
    assert main(["rig", str(glb_files / "rig.usda"), "-o", str(out)]) == 0
    first, again = Usd.Stage.Open(str(glb_files / "rig.usda")), Usd.Stage.Open(str(out))
    a, b = read_rig(_mesh(first)), read_rig(_mesh(again))
    np.testing.assert_array_equal(a.skin_indices, b.skin_indices)
    np.testing.assert_allclose(a.skin_weights, b.skin_weights, atol=1e-7)


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_bake_glb_matches_usdskel(glb_files, tmp_path, method):
    """``usdhand bake --deformers lbs|dqs`` on the rigged glb: the baked fist frame is
    UsdSkel's skinning of the same pose with the input's weights; the baked output (no
    skeleton binding left) still carries them."""
    out = tmp_path / f"{method}.usdc"
    assert main(["bake", str(glb_files / "fist.usda"), "-o", str(out), "--deformers",
                 method]) == 0
    stage = Usd.Stage.Open(str(out))
    prim = _mesh(stage)
    rig = read_rig(prim)
    assert rig.skin_indices is not None
    from usdhand.usd.poseio import pose_times, read_pose

    times = pose_times(prim)
    angles = read_pose(prim, times, rig)
    rot, trans = pose_skeleton(rig, clamp_angles(rig.dofs, angles))
    theirs = usdskel_skin_points(method, rig.rest_points, rot, trans, rig.skin_indices,
                          rig.skin_weights)
    baked = np.stack([np.array(UsdGeom.Mesh(prim).GetPointsAttr().Get(t)) for t in times])
    assert np.abs(baked - theirs).max() < 1e-5 * rig.frame.length
    assert np.abs(baked[-1] - rig.rest_points).max() > 0.1 * rig.frame.length


@pytest.mark.parametrize("method", ["lbs", "dqs"])
def test_bake_sample_hand(tmp_path, method):
    hand, rigged, fist = (str(tmp_path / n) for n in ("h.usda", "r.usda", "f.usda"))
    assert main(["sample", "-o", hand, "--vertices", "1500"]) == 0
    assert main(["rig", hand, "-o", rigged]) == 0
    assert main(["animate", rigged, "--preset", "fist", "-o", fist, "--frames", "1:3"]) == 0
    out = tmp_path / f"{method}.usdc"
    assert main(["bake", fist, "-o", str(out), "--deformers", method]) == 0
    stage = Usd.Stage.Open(str(out))
    prim = _mesh(stage)
    rig = read_rig(prim)
    assert rig.skin_indices is None
    mesh = UsdGeom.Mesh(prim)
    baked = np.array(mesh.GetPointsAttr().Get(3))
    rot, trans = pose_skeleton(rig, clamp_angles(rig.dofs, preset_angles("fist", 3)[-1:]))
    idx, w = joint_skin_weights(rig)
    theirs = usdskel_skin_points(method, rig.rest_points, rot, trans, idx, w)[0]
    assert np.abs(baked - theirs).max() < 1e-5 * rig.frame.length


def test_rig_without_stored_weights_still_skins(glb_files, tmp_path):
    """A rig written before hand:skin:* existed reads with no skin weights and runs lbs/dqs
    on weights derived from the sweeps."""
    path = _mesh(Usd.Stage.Open(str(glb_files / "rig.usda"))).GetPath()
    copy = tmp_path / "old_rig.usda"
    Sdf.Layer.FindOrOpen(str(glb_files / "rig.usda")).Export(str(copy))
    old_rig = Sdf.Layer.FindOrOpen(str(copy))
    spec = old_rig.GetPrimAtPath(path)
    for name in ("hand:skin:jointIndices", "hand:skin:jointWeights"):
        spec.RemoveProperty(spec.properties[name])
    old_rig.Save()
    assert main(["animate", str(copy), "--preset", "fist", "-o", str(tmp_path / "f.usda"),
                 "--frames", "1:2"]) == 0
    stage = Usd.Stage.Open(str(copy))
    rig = read_rig(_mesh(stage))
    assert rig.skin_indices is None
    for method in ("lbs", "dqs"):
        out = tmp_path / f"{method}.usdc"
        assert main(["bake", str(tmp_path / "f.usda"), "-o", str(out), "--deformers",
                     method]) == 0
        baked = Usd.Stage.Open(str(out))
        pts = np.array(UsdGeom.Mesh(_mesh(baked)).GetPointsAttr().Get(2))
        assert np.all(np.isfinite(pts))
        assert np.abs(pts - rig.rest_points).max() > 0.1 * rig.frame.length


@pytest.mark.parametrize("damage, words", [
    (lambda i, w: (i, w * 1.5), ["hand:skin:jointWeights", "do not sum to 1"]),
    (lambda i, w: (i + 100, w), ["hand:skin:jointIndices", "outside"]),
    (lambda i, w: (i[:-1], w[:-1]), ["hand:skin:jointIndices", "not a multiple"]),
])
def test_damaged_skin_weights_are_refused(glb_files, tmp_path, capsys, damage, words):
    copy = tmp_path / "bad.usda"
    Sdf.Layer.FindOrOpen(str(glb_files / "rig.usda")).Export(str(copy))
    stage = Usd.Stage.Open(str(copy))
    prim = _mesh(stage)
    ia, wa = prim.GetAttribute("hand:skin:jointIndices"), prim.GetAttribute(
        "hand:skin:jointWeights")
    i, w = damage(np.array(ia.Get()), np.array(wa.Get()))
    ia.Set(Vt.IntArray.FromNumpy(i.astype(np.int32)))
    wa.Set(Vt.FloatArray.FromNumpy(w.astype(np.float32)))
    stage.GetRootLayer().Save()
    capsys.readouterr()
    assert main(["info", str(copy)]) == 1
    report = capsys.readouterr().out
    assert all(x in report for x in words), report
    fist = tmp_path / "f.usda"
    assert main(["animate", str(copy), "--preset", "fist", "-o", str(fist)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words[0] in err[0]


def test_info_names_the_skin_weights(glb_files, capsys):
    assert main(["info", str(glb_files / "rig.usda")]) == 0
    out = capsys.readouterr().out
    assert "skin weights:" in out and "4 influences per vertex" in out


# ---- a third-party stage through its own entry point ---------------------------------------

PLUGIN = '''
import numpy as np
from usdhand.stages.base import Deformer, FrameBatch


class Lift(Deformer):
    """Moves every point by a tenth of the hand's length along the palm normal."""

    name = "mystage"

    def deform(self, batch: FrameBatch) -> np.ndarray:
        return batch.points + 0.1 * self.rig.frame.length * self.rig.frame.palm_normal
'''


def test_third_party_stage_runs_through_bake(tmp_path):
    """A temporary distribution (a package and a dist-info declaring the entry point) on
    PYTHONPATH of a ``usdhand bake --deformers sweep,mystage`` subprocess."""
    site = tmp_path / "site"
    (site / "usdhand_lift").mkdir(parents=True)
    (site / "usdhand_lift" / "__init__.py").write_text(PLUGIN)
    info = site / "usdhand_lift-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: usdhand-lift\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""\
        [usdhand.deformers]
        mystage = usdhand_lift:Lift
        """))
    hand, rigged, fist = (str(tmp_path / n) for n in ("h.usda", "r.usda", "f.usda"))
    assert main(["sample", "-o", hand, "--vertices", "1500"]) == 0
    assert main(["rig", hand, "-o", rigged]) == 0
    assert main(["animate", rigged, "--preset", "fist", "-o", fist, "--frames", "1:2"]) == 0
    env = dict(os.environ, PYTHONPATH=str(site))
    outs = {}
    for stack in ("sweep", "sweep,mystage"):
        out = tmp_path / f"{stack.replace(',', '_')}.usdc"
        run = subprocess.run([sys.executable, "-m", "usdhand.cli", "bake", fist, "-o",
                              str(out), "--deformers", stack], env=env, capture_output=True,
                             text=True, check=False)
        assert run.returncode == 0, run.stderr
        assert f"({', '.join(stack.split(','))})" in run.stdout
        stage = Usd.Stage.Open(str(out))
        prim = _mesh(stage)
        outs[stack] = np.array(UsdGeom.Mesh(prim).GetPointsAttr().Get(2))
    rig = read_rig(prim)
    lift = 0.1 * rig.frame.length * rig.frame.palm_normal
    np.testing.assert_allclose(outs["sweep,mystage"] - outs["sweep"],
                               np.broadcast_to(lift, outs["sweep"].shape),
                               atol=1e-5 * rig.frame.length)
    # without the distribution on the path the stage is unknown: one line, exit 2
    run = subprocess.run([sys.executable, "-m", "usdhand.cli", "bake", fist, "-o",
                          str(tmp_path / "x.usdc"), "--deformers", "sweep,mystage"],
                         capture_output=True, text=True, check=False)
    assert run.returncode == 2 and "mystage" in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
