"""Hand tracking through the command line, on the sample hand and on the real WebXR hand:
random poses within the limits -> ``export-joints`` -> ``animate --from`` come back within
1 degree (with orientations) and 3 degrees (positions only), fingertips within 2 mm; a pinch
recorded on a hand of other proportions, baked on the rig, leaves the fingertips' skins
within 5 mm; a mesh without a skeleton rigs from a joints file, animates and bakes with its
rest pose exact; bad recordings and joints files are exit 2 and one line naming the file,
the frame and the joint."""
from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import GLB_HANDS, finger_vertex_mask
from pxr import Usd, UsdGeom
from test_confinement import one_line
from tracking_hands import (
    dump,
    pad_pinch_pose,
    pad_skin,
    pinch_pose,
    proportions,
    random_angles,
    tip_gap,
)

from usdhand.anatomy import FINGERS
from usdhand.cli import main
from usdhand.samplehand.hand import make_sample_hand
from usdhand.tracking import HandSequence, joints_from_rig, write
from usdhand.tracking.jointnames import MEDIAPIPE_JOINTS, RIG_NAMES, WEBXR_JOINTS
from usdhand.tracking.restjoints import CMC_FRACTION
from usdhand.tracking.rigjoints import posed_joints
from usdhand.tracking.writers import webxr_document
from usdhand.usd.poseio import pose_times, read_pose, write_pose
from usdhand.usd.rig_check import read_rig
from usdhand.usd.rigio import find_rigged_mesh
from usdhand.usd.stage import export_layer, new_layer_over

FRAMES = 240
HANDS = ["sample"] + (["shared"] if "shared" in GLB_HANDS else [])
"""The rigs the round trips run on: the real hand's only when its file is there."""


def _run(capsys, *args: str) -> str:
    """Run the CLI in-process; exit 0; its stdout."""
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    assert rc == 0, out.err
    return out.out


@pytest.fixture(scope="module")
def rigged(tmp_path_factory):
    """{hand: the rigged USD layer written by ``usdhand rig``}: the sample hand at 1,500
    vertices and, when present, the real WebXR hand."""
    from conftest import SHARED_GLB

    folder = tmp_path_factory.mktemp("rigged")
    out = {}
    assert main(["sample", "-o", str(folder / "sample.usda"), "--vertices", "1500"]) == 0
    assert main(["rig", str(folder / "sample.usda"), "-o", str(folder / "sample-rig.usda")]) == 0
    out["sample"] = folder / "sample-rig.usda"
    if "shared" in GLB_HANDS:
        assert main(["rig", str(SHARED_GLB), "-o", str(folder / "shared-rig.usda")]) == 0
        out["shared"] = folder / "shared-rig.usda"
    return out


def _stage_rig(path: Path):
    stage = Usd.Stage.Open(str(path))
    prim = find_rigged_mesh(stage)
    return stage, prim, read_rig(prim)


def _posed(rigged_path: Path, out: Path, angles: np.ndarray) -> np.ndarray:
    """A layer over ``rigged_path`` with ``angles`` as hand:pose:angles at frames 1..F; the
    angles as stored (float32)."""
    stage, prim, rig = _stage_rig(rigged_path)
    layer = new_layer_over(stage, str(rigged_path))
    over = Usd.Stage.Open(layer)
    write_pose(over.OverridePrim(prim.GetPath()), angles,
               np.arange(1, len(angles) + 1, dtype=np.float64), tuple(rig.dofs.names))
    export_layer(layer, out)
    return angles.astype(np.float32).astype(np.float64)


def _angles(path: Path) -> np.ndarray:
    stage, prim, rig = _stage_rig(path)
    return read_pose(prim, pose_times(prim), rig)


def _tip_mm(rig, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    tips = [list(rig.joint_names).index(f"{f}_tip") for f in FINGERS]
    pa, pb = posed_joints(rig, a)[0][:, tips], posed_joints(rig, b)[0][:, tips]
    return np.linalg.norm(pa - pb, axis=2) * rig.meters_per_unit * 1e3


def _printed_residual(out: str) -> tuple[float, float, int]:
    m = re.search(r"median ([\d.]+) mm, worst ([\d.]+) mm .*; (\d+) frames filled", out)
    assert m, out
    return float(m.group(1)), float(m.group(2)), int(m.group(3))


@pytest.mark.parametrize("hand", HANDS)
@pytest.mark.parametrize("fmt,limit", [("webxr-hand", 1.0), ("openxr-hand", 1.0),
                                       ("csv", 1.0), ("mediapipe-hand", 3.0)])
def test_round_trip_through_the_cli(tmp_path, capsys, rigged, hand, fmt, limit):
    """240 random poses within the limits: export-joints -> animate --from gives the angles
    back (the wrist DOFs are 0: a tracker sees no forearm) and puts the fingertips where
    they were in the hand's frame."""
    path = rigged[hand]
    _, _, rig = _stage_rig(path)
    truth = _posed(path, tmp_path / "posed.usda",
                   random_angles(rig, FRAMES, seed=5 if hand == "sample" else 6))
    joints = tmp_path / ("joints.csv" if fmt == "csv" else "joints.json")
    _run(capsys, "export-joints", tmp_path / "posed.usda", "-o", joints, "--format", fmt)
    out = _run(capsys, "animate", path, "--from", joints, "-o", tmp_path / "back.usda")
    got = _angles(tmp_path / "back.usda")
    assert got.shape == truth.shape
    hand_truth = truth.copy()
    hand_truth[:, -2:] = 0.0
    err = np.abs(got - hand_truth).max(axis=0)
    assert err.max() < limit, dict(zip(rig.dofs.names, err.round(2)))
    rot = rig.dofs.index("thumb_cmc_rot")  # the opposition, over its whole range
    assert np.ptp(hand_truth[:, rot]) > 50.0 and err[rot] < limit
    tip = _tip_mm(rig, got, hand_truth)
    assert tip.max() < 2.0, tip.max()
    median, worst, filled = _printed_residual(out)
    assert worst < 2.0 and median <= worst and filled == 0
    back = Usd.Stage.Open(str(tmp_path / "back.usda"))
    assert back.GetTimeCodesPerSecond() == Usd.Stage.Open(str(path)).GetTimeCodesPerSecond()
    assert (back.GetStartTimeCode(), back.GetEndTimeCode()) == (1, FRAMES)


def test_fps_start_frame_and_smoothing(tmp_path, capsys, rigged):
    """--fps resamples a 24 fps recording to 60 time codes per second from --start-frame;
    --smooth runs the One Euro filter; the layer bakes."""
    path = rigged["sample"]
    _, _, rig = _stage_rig(path)
    truth = _posed(path, tmp_path / "posed.usda", random_angles(rig, 25, seed=2))
    _run(capsys, "export-joints", tmp_path / "posed.usda", "-o", tmp_path / "j.json")
    out = _run(capsys, "animate", path, "--from", tmp_path / "j.json", "-o",
               tmp_path / "a.usda", "--fps", "60", "--start-frame", "101", "--smooth",
               "1.0,0.01")
    stage = Usd.Stage.Open(str(tmp_path / "a.usda"))
    assert stage.GetTimeCodesPerSecond() == 60 and stage.GetStartTimeCode() == 101
    times = pose_times(find_rigged_mesh(stage))
    assert times == [101.0 + k for k in range(61)]  # 1 s at 24 fps = 60 steps at 60 fps
    assert "60 fps, frames 101:161" in out
    got = _angles(tmp_path / "a.usda")
    assert np.all(got >= rig.dofs.lower - 1e-4) and np.all(got <= rig.dofs.upper + 1e-4)
    assert np.abs(np.diff(got, axis=0)).max() < np.abs(np.diff(truth, axis=0)).max()
    _run(capsys, "bake", tmp_path / "a.usda", "-o", tmp_path / "a.usdc", "--frames",
         "101:103")


@pytest.mark.parametrize("factors", [{"thumb": 1.15, "index": 0.85},
                                     {"thumb": 0.85, "index": 1.15}])
def test_pinch_of_other_proportions_baked_on_the_real_hand(tmp_path, capsys, rigged, factors,
                                                          shared_glb_path):
    """The real hand with its thumb's and index finger's phalanges 15% longer and shorter
    pinches (thumb tip on index tip); animated from that recording and baked on the real
    hand's rig, the two fingertips' skins stay within 5 mm."""
    path = rigged["shared"]
    _, _, rig = _stage_rig(path)
    other = proportions(rig, factors, first_bone=1)
    pose, gap = min((pinch_pose(other, p) for p in [(55, 0, 60, 30), (60, 0, 80, 40),
                                                     (70, 0, 85, 45)]), key=lambda r: r[1])
    assert gap < 0.1
    write(tmp_path / "pinch.json", joints_from_rig(other, np.repeat(pose[None], 3, axis=0)))
    _run(capsys, "animate", path, "--from", tmp_path / "pinch.json", "-o",
         tmp_path / "pinch.usda")
    assert tip_gap(rig, _angles(tmp_path / "pinch.usda")).max() < 1.0
    baked = _baked(capsys, tmp_path / "pinch.usda", tmp_path / "pinch.usdc")
    rest = np.asarray(rig.rest_points)
    names = list(rig.joint_names)

    def tip_skin(finger: str) -> np.ndarray:
        tip, dip = (names.index(f"{finger}_{k}") for k in
                    ("tip", "ip" if finger == "thumb" else "dip"))
        near = np.linalg.norm(rest - rig.joint_positions[tip], axis=1) < \
            np.linalg.norm(rig.joint_positions[tip] - rig.joint_positions[dip])
        return baked[finger_vertex_mask(rig, finger) & near]

    thumb, index = tip_skin("thumb"), tip_skin("index")
    assert len(thumb) > 5 and len(index) > 5
    gap_mm = np.linalg.norm(thumb[:, None] - index[None], axis=2).min() \
        * rig.meters_per_unit * 1e3
    assert gap_mm < 5.0, gap_mm


def _baked(capsys, anim: Path, out: Path, time: float = 2.0) -> np.ndarray:
    """``anim`` baked to ``out``: the rigged mesh's points at ``time``."""
    _run(capsys, "bake", anim, "-o", out)
    stage = Usd.Stage.Open(str(out))
    mesh = UsdGeom.Mesh(find_rigged_mesh(stage))
    return np.array(mesh.GetPointsAttr().Get(Usd.TimeCode(time)), dtype=np.float64)


@pytest.mark.parametrize("family", ["webxr", "mediapipe"])
@pytest.mark.parametrize("factors", [{"thumb": 1.15, "index": 0.85},
                                     {"thumb": 0.85, "index": 1.15}])
def test_pad_pinch_of_other_proportions_baked_on_the_real_hand(tmp_path, capsys, rigged,
                                                              factors, family,
                                                              shared_glb_path):
    """Pad to pad: the thumb's pad on the index finger's pad, the pads facing within 45
    degrees (which takes the thumb's opposition, thumb_cmc_rot), on the real hand with its
    thumb's and index finger's phalanges 15% longer and shorter; animated from that
    recording (with orientations, and positions only) and baked on the real hand's rig, the
    two pads' skins stay within 5 mm."""
    path = rigged["shared"]
    _, _, rig = _stage_rig(path)
    other = proportions(rig, factors, first_bone=1)
    pose, gap, facing = pad_pinch_pose(other, rig)
    rot = rig.dofs.index("thumb_cmc_rot")
    assert gap < 0.5 and facing < 45.0 and pose[rot] > 10.0, (gap, facing, pose[rot])
    write(tmp_path / "pinch.json", joints_from_rig(other, np.repeat(pose[None], 3, axis=0),
                                                   family))
    _run(capsys, "animate", path, "--from", tmp_path / "pinch.json", "-o",
         tmp_path / "pinch.usda")
    got = _angles(tmp_path / "pinch.usda")
    assert np.abs(got[:, rot] - pose[rot]).max() < 3.0
    baked = _baked(capsys, tmp_path / "pinch.usda", tmp_path / "pinch.usdc")
    thumb, index = (baked[pad_skin(rig, f)[0]] for f in ("thumb", "index"))
    assert len(thumb) >= 3 and len(index) >= 3
    gap_mm = np.linalg.norm(thumb[:, None] - index[None], axis=2).min() \
        * rig.meters_per_unit * 1e3
    assert gap_mm < 5.0, gap_mm


# ---- rigging a mesh without a skeleton ------------------------------------------------------

@pytest.fixture(scope="module")
def bare_mesh(tmp_path_factory):
    """The sample hand's mesh alone (no skeleton, no skin) as a USD layer, its points in the
    sample's units, and its rest joints (metres)."""
    asset = make_sample_hand(1500, "right")
    path = tmp_path_factory.mktemp("bare") / "bare.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, asset.meters_per_unit)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    root = UsdGeom.Xform.Define(stage, "/Scan")
    stage.SetDefaultPrim(root.GetPrim())
    mesh = UsdGeom.Mesh.Define(stage, "/Scan/Hand")
    mesh.CreatePointsAttr([tuple(p) for p in asset.points.tolist()])
    mesh.CreateFaceVertexCountsAttr(asset.face_counts.tolist())
    mesh.CreateFaceVertexIndicesAttr(asset.face_indices.tolist())
    stage.GetRootLayer().Save()
    return path, asset, np.asarray(asset.joint_positions) * asset.meters_per_unit


@pytest.fixture(scope="module")
def bare_glb(tmp_path_factory, bare_mesh):
    """The same mesh as a GLB without a skin (no joint nodes), its points in the sample's
    units under a mesh node whose matrix scales them to metres (the scene's space)."""
    from gltf_writer import gltf_doc, pack

    _, asset, _ = bare_mesh
    mpu = asset.meters_per_unit
    doc, blob = gltf_doc(asset.points, asset.triangles, [], np.zeros((0, 4, 4)),
                         skinned=False, mesh_node="scan", mesh_matrix=np.diag([mpu] * 3 + [1]))
    return pack(tmp_path_factory.mktemp("bare-glb") / "bare.glb", doc, blob)


def _bare(mesh: str, bare_mesh, bare_glb) -> tuple[Path, np.ndarray, np.ndarray, float]:
    """The bare ``mesh`` ("usd" or "glb"): its file, rest points and rest joints in its own
    units, and its units in the sample's (the sample's metres per unit for the GLB)."""
    path, asset, joints_m = bare_mesh
    if mesh == "glb":
        return bare_glb, asset.points * asset.meters_per_unit, joints_m, asset.meters_per_unit
    return path, asset.points, np.asarray(asset.joint_positions), 1.0


def _joints_file(path: Path, family: str, joints_m: np.ndarray, frames: int = 1) -> Path:
    """One frame (or ``frames``) of ``family`` joints at ``joints_m`` (the rig's 25 joints,
    metres) as a tracking file, positions only for MediaPipe, identity frames otherwise."""
    from usdhand.anatomy import JOINT_NAMES

    names = RIG_NAMES[family]
    pos = np.stack([joints_m[JOINT_NAMES.index(n)] for n in names])[None].repeat(frames, 0)
    joints = MEDIAPIPE_JOINTS if family == "mediapipe" else WEBXR_JOINTS
    quat = None if family == "mediapipe" else \
        np.tile([0.0, 0.0, 0.0, 1.0], (frames, len(joints), 1))
    seq = HandSequence(family, joints, np.arange(frames) / 30.0, pos,
                       np.ones((frames, len(joints)), bool), "right", quat)
    write(path, seq)
    return path


@pytest.mark.parametrize("mesh", ["usd", "glb"])
@pytest.mark.parametrize("family", ["webxr", "mediapipe"])
def test_mesh_without_a_skeleton_rigs_animates_and_bakes(tmp_path, capsys, bare_mesh, bare_glb,
                                                         family, mesh):
    """A USD mesh and a GLB mesh without a skin, each with a joints file: rigged (the
    skeleton the joints, funnel weights), animated and baked, the rest pose exact."""
    path, rest, want, unit = _bare(mesh, bare_mesh, bare_glb)
    joints = _joints_file(tmp_path / "rest.json", family, bare_mesh[2])
    out = _run(capsys, "rig", path, "--joints", joints, "-o", tmp_path / "rigged.usda")
    assert "funnel weights" in out
    _, _, rig = _stage_rig(tmp_path / "rigged.usda")
    want = want.copy()
    if family == "mediapipe":  # no metacarpal bases: placed on the wrist-knuckle line
        for f in FINGERS[1:]:
            cmc, mp = (list(rig.joint_names).index(f"{f}_{k}") for k in ("cmc", "mp"))
            want[cmc] = want[0] + CMC_FRACTION * (want[mp] - want[0])
    np.testing.assert_allclose(rig.joint_positions, want, atol=1e-5 * unit)
    _run(capsys, "animate", tmp_path / "rigged.usda", "--preset", "fist", "-o",
         tmp_path / "fist.usda", "--frames", "1:4")
    _run(capsys, "bake", tmp_path / "fist.usda", "-o", tmp_path / "fist.usdc")
    baked = Usd.Stage.Open(str(tmp_path / "fist.usdc"))
    points = UsdGeom.Mesh(find_rigged_mesh(baked)).GetPointsAttr()
    rest = np.asarray(rest, dtype=np.float32)
    # exact to the project's tolerance (float32 storage), as a rig from a skeleton is
    assert np.abs(np.array(points.Get(1)) - rest).max() <= 1e-5 * rig.frame.length
    assert np.abs(np.array(points.Get(4)) - rest).max() > 1.0 * unit


def test_rig_from_joints_equals_rig_from_its_skeleton(tmp_path, capsys, bare_mesh):
    """The bare mesh rigged from a WebXR joints file is the sample hand rigged from its own
    skeleton (same weights, keys, palm)."""
    path, asset, joints_m = bare_mesh
    joints = _joints_file(tmp_path / "rest.json", "webxr", joints_m)
    _run(capsys, "rig", path, "--joints", joints, "-o", tmp_path / "a.usda")
    assert main(["sample", "-o", str(tmp_path / "s.usda"), "--vertices", "1500"]) == 0
    _run(capsys, "rig", tmp_path / "s.usda", "-o", tmp_path / "b.usda")
    a, b = _stage_rig(tmp_path / "a.usda")[2], _stage_rig(tmp_path / "b.usda")[2]
    np.testing.assert_allclose(a.joint_positions, b.joint_positions, atol=1e-5)
    np.testing.assert_allclose(a.weights, b.weights, atol=1e-6)
    np.testing.assert_allclose(a.bind_t, b.bind_t, atol=1e-6)
    np.testing.assert_allclose(a.palm.vertices, b.palm.vertices)


@pytest.mark.parametrize("how,words", [
    ("moved", ["rest.json", "frame 0 (time 0 s)", "joint wrist", "outside the mesh"]),
    ("two frames", ["rest.json", "holds 2 frames"]),
    ("untracked", ["rest.json", "joint thumb-tip", "not tracked"]),
    ("skinned", ["bound to a Skeleton", "without --joints"]),
    ("joint map", ["--joints and --joint-map"]),
    ("moved glb", ["rest.json", "frame 0 (time 0 s)", "joint wrist", "outside the mesh",
                   "bare.glb:scan"]),
    ("skinned glb", ["generated-hand-right.glb", "bound to a skin", "without --joints"]),
    ("unsupported", ["hand.obj", "unsupported file type '.obj'", ".glb"]),
])
def test_bad_joints_files_are_one_line(tmp_path, capsys, bare_mesh, bare_glb,
                                       generated_glb_path, how, words):
    path, _, joints_m = bare_mesh
    if how.startswith("moved"):
        joints_m = joints_m + np.array([0.0, 0.0, 0.3])
    joints = _joints_file(tmp_path / "rest.json", "webxr", joints_m,
                          2 if how == "two frames" else 1)
    if how == "untracked":
        doc = json.loads(joints.read_text())
        doc["frames"][0]["joints"]["thumb-tip"] = {"tracked": False}
        dump(joints, doc)
    args = ["rig", str(path), "--joints", str(joints), "-o", str(tmp_path / "r.usda")]
    if how == "skinned":
        assert main(["sample", "-o", str(tmp_path / "s.usda"), "--vertices", "1500"]) == 0
        args[1] = str(tmp_path / "s.usda")
    if how == "joint map":
        args += ["--joint-map", str(tmp_path / "map.json")]
    if how.endswith("glb"):
        args[1] = str(generated_glb_path if how == "skinned glb" else bare_glb)
    if how == "unsupported":
        args[1] = str(tmp_path / "hand.obj")
        (tmp_path / "hand.obj").write_text("v 0 0 0\n")
    one_line(capsys, args, *words)
    assert not (tmp_path / "r.usda").exists()


# ---- bad recordings ---------------------------------------------------------------------------

def _mutate(doc: dict, how: str) -> dict:
    doc = copy.deepcopy(doc)
    joints = doc["frames"][2]["joints"]
    if how == "nan":
        joints["ring-finger-tip"]["position"][1] = float("nan")
    elif how == "range":
        joints["wrist"]["position"][0] = 1e300
    elif how == "quaternion":
        joints["pinky-finger-tip"]["orientation"] = [0.0, 0.0, 0.0, 0.5]
    elif how == "unknown joint":
        joints["index-finger-knuckle"] = joints["wrist"]
    elif how == "types":
        joints["wrist"]["position"] = [0, 0, "1"]
    elif how == "backwards":
        doc["frames"][2]["time"] = doc["frames"][1]["time"]
    return doc


@pytest.mark.parametrize("how,words", [
    ("nan", ["frame 2", "joint ring-finger-tip", "NaN or infinity"]),
    ("range", ["frame 2", "joint wrist", "out of range"]),
    ("quaternion", ["frame 2", "joint pinky-finger-tip", "unit quaternion"]),
    ("unknown joint", ["frame 2", "joint index-finger-knuckle", "unknown joint name"]),
    ("types", ["frame 2", "joint wrist", "position must be 3 numbers"]),
    ("backwards", ["frame 2", "time goes backwards"]),
])
def test_bad_recordings_are_exit_2_and_one_line(tmp_path, capsys, rigged, how, words):
    rig = _stage_rig(rigged["sample"])[2]
    seq = joints_from_rig(rig, random_angles(rig, 4, seed=1))
    bad = dump(tmp_path / "bad.json", _mutate(webxr_document(seq, "webxr"), how))
    out = tmp_path / "a.usda"
    one_line(capsys, ["animate", str(rigged["sample"]), "--from", bad, "-o", str(out)],
             bad, *words)
    assert not out.exists()


def test_wrong_hand_and_usage_errors(tmp_path, capsys, rigged):
    rig = _stage_rig(rigged["sample"])[2]
    seq = joints_from_rig(rig, random_angles(rig, 3, seed=1))
    seq.positions[..., 0] *= -1  # a left hand now
    seq.orientations = None
    seq.handedness = "left"
    write(tmp_path / "left.csv", seq, "csv")
    src = str(rigged["sample"])
    left = str(tmp_path / "left.csv")
    one_line(capsys, ["animate", src, "--from", left, "-o", str(tmp_path / "a.usda")],
             left, "frame 0", "joint wrist", "--mirror")
    assert main(["animate", src, "--from", left, "--mirror", "-o",
                 str(tmp_path / "a.usda")]) == 0
    capsys.readouterr()
    one_line(capsys, ["animate", src, "--preset", "fist", "--fps", "30", "-o",
                      str(tmp_path / "b.usda")], "--fps goes with --from")
    one_line(capsys, ["animate", src, "--from", left, "--frames", "1:4", "-o",
                      str(tmp_path / "b.usda")], "--frames goes with --preset")
    with pytest.raises(SystemExit) as info:  # argparse's usage error: exit 2, one line
        main(["animate", src, "--from", left, "--smooth", "1", "-o", str(tmp_path / "b.usda")])
    assert info.value.code == 2 and "MINCUTOFF,BETA" in capsys.readouterr().err
    one_line(capsys, ["animate", src, "--from", left, "--smooth", "0,1", "-o",
                      str(tmp_path / "b.usda")], "One Euro parameters")
    one_line(capsys, ["animate", src, "--from", left, "--fps", "0", "-o",
                      str(tmp_path / "b.usda")], "--fps 0")
    one_line(capsys, ["export-joints", src, "-o", str(tmp_path / "j.json")],
             "no pose time samples")
    assert not (tmp_path / "b.usda").exists() and not (tmp_path / "j.json").exists()


def test_sample_recording(tmp_path, capsys, rigged):
    """samples/pinch-mediapipe.json is :func:`pinch_recording` (the README tour's file);
    animated onto the sample rig, the pinch at its middle brings the fingertips within 5 mm."""
    from tracking_hands import PINCH_SAMPLE, pinch_recording

    from usdhand.tracking import read

    path = Path(__file__).resolve().parents[1] / "samples" / PINCH_SAMPLE
    got, want = read(path), pinch_recording()
    np.testing.assert_array_equal(got.times, want.times)
    np.testing.assert_allclose(got.positions, want.positions, atol=1e-12)
    out = _run(capsys, "animate", rigged["sample"], "--from", path, "-o", tmp_path / "p.usda",
               "--smooth", "1.0,0.01")
    assert "37 frames" in out and "24 fps" in out  # 1.5 s at 30 fps resampled to 24
    rig = _stage_rig(rigged["sample"])[2]
    gap = tip_gap(rig, _angles(tmp_path / "p.usda"))
    assert gap[15:22].min() < 5.0 and gap[0] > 50.0, gap.round(1)
