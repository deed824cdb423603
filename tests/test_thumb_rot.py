"""The thumb's opposition DOF ``thumb_cmc_rot``: the thumb metacarpal's axial rotation at the
CMC turns everything after it about the metacarpal's own axis (bones, sweep keys, skin) and
nothing else; positive is opposition on either hand; 0 costs no float change; rigs and pose
files written before it existed read it as 0 with its anatomical range."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import GLB_RIGS, finger_vertex_mask
from pxr import Usd, UsdGeom, Vt

from usdhand.anatomy import FINGERS
from usdhand.deformers.stack import deform
from usdhand.geometry.rotations import axis_angle
from usdhand.rig.build import build_rig
from usdhand.rig.pose import pose_keys, pose_skeleton
from usdhand.rig.skeleton import ANATOMICAL_LIMITS, DOF_NAMES, JOINT_INDEX
from usdhand.usd.poseio import pose_times, read_pose, write_pose
from usdhand.usd.rig_check import read_rig
from usdhand.usd.rigio import write_rig

RIGS = ["sample_rig", *GLB_RIGS, "left_rig"]
ROT = DOF_NAMES.index("thumb_cmc_rot")
THUMB_AFTER_CMC = ("thumb_mp", "thumb_ip", "thumb_tip")


@pytest.fixture(scope="module")
def left_rig(sample_left_asset):
    return build_rig(sample_left_asset)


@pytest.fixture(params=RIGS)
def rig(request):
    return request.getfixturevalue(request.param)


def _angles(**dofs: float) -> np.ndarray:
    a = np.zeros((1, len(DOF_NAMES)))
    for k, v in dofs.items():
        a[0, DOF_NAMES.index(k)] = v
    return a


def _metacarpal_axis(rig) -> np.ndarray:
    p = rig.joint_positions
    b = p[JOINT_INDEX["thumb_mp"]] - p[JOINT_INDEX["thumb_cmc"]]
    return b / np.linalg.norm(b)


def test_limits_and_axis(rig):
    lo, hi = ANATOMICAL_LIMITS["thumb_cmc_rot"]
    assert (rig.dofs.lower[ROT], rig.dofs.upper[ROT]) == (lo, hi) == (-10.0, 45.0)
    assert rig.dofs.kinds[ROT] == "rot" and rig.dofs.joints[ROT] == JOINT_INDEX["thumb_cmc"]
    twist = rig.axes.twist
    assert abs(abs(twist[JOINT_INDEX["thumb_cmc"]] @ _metacarpal_axis(rig)) - 1.0) < 1e-12
    assert np.count_nonzero(np.linalg.norm(twist, axis=1)) == 1


def test_thirty_degrees_turn_the_thumb_after_the_cmc_about_the_metacarpal(rig):
    """Every bone and sweep key after the CMC turns by 30 degrees (within 0.5) about the
    metacarpal's axis through the CMC; the metacarpal's direction (the MP) stays."""
    rot, trans = pose_skeleton(rig, _angles(thumb_cmc_rot=30.0))
    b = _metacarpal_axis(rig)
    cmc = rig.joint_positions[JOINT_INDEX["thumb_cmc"]]
    for name in ("thumb_cmc", *THUMB_AFTER_CMC):
        axis, angle = axis_angle(rot[0, JOINT_INDEX[name]])
        assert abs(np.degrees(angle) - 30.0) < 0.5, name
        assert abs(abs(axis @ b) - 1.0) < np.radians(0.5) ** 2, name
        assert np.linalg.norm(rot[0, JOINT_INDEX[name]] @ cmc + trans[0, JOINT_INDEX[name]]
                              - cmc) < 1e-9 * rig.frame.length  # the pivot stays
    mp = JOINT_INDEX["thumb_mp"]
    np.testing.assert_allclose(rot[0, mp] @ rig.joint_positions[mp] + trans[0, mp],
                               rig.joint_positions[mp], atol=1e-9 * rig.frame.length)
    keys = rig.sweep("thumb")
    _, frames = pose_keys(keys, rig.parents, rot, trans)
    after = [k for k, j in enumerate(keys.joints)
             if rig.joint_names[j] in THUMB_AFTER_CMC and keys.blend[k] == 1.0]
    assert after
    for k in after:
        axis, angle = axis_angle(frames[0, k] @ keys.frames[k].T)
        assert abs(np.degrees(angle) - 30.0) < 0.5 and abs(abs(axis @ b) - 1.0) < 1e-4


def test_it_moves_the_thumb_skin_and_no_other_finger(rig):
    """The other fingers' vertices are bit-identical through every stage that works per
    finger (the volume stage, which balances volume over the whole hand, moves them by far
    less than a micrometre per metre of hand, as it does for any thumb DOF)."""
    local = [s for s in rig.deformers if s != "volume"]
    for stages in (local, rig.deformers):
        rest = deform(rig, {}, stages)[0]
        turned = deform(rig, {"thumb_cmc_rot": 30.0}, stages)[0]
        flexed = deform(rig, {"thumb_cmc_flex": 30.0}, stages)[0]
        for f in FINGERS[1:]:
            m = finger_vertex_mask(rig, f)
            if stages is local:
                assert np.array_equal(turned[m], rest[m]), f  # bit-identical
            else:
                assert np.abs(turned[m] - rest[m]).max() <= max(
                    np.abs(flexed[m] - rest[m]).max(), 1e-4 * rig.frame.length), f
        thumb = finger_vertex_mask(rig, "thumb")
        moved = np.linalg.norm(turned[thumb] - rest[thumb], axis=1)
        assert moved.max() > 0.01 * rig.frame.length


def test_zero_costs_no_float_change(rig):
    """A pose with thumb_cmc_rot = 0 bakes to the same bytes as the pose without it, and
    the rest pose is the rest mesh."""
    pose = {"index_mp_flex": 40.0, "thumb_cmc_flex": 20.0, "thumb_ip_flex": 30.0}
    a = deform(rig, pose)
    assert np.array_equal(a, deform(rig, {**pose, "thumb_cmc_rot": 0.0}))
    assert np.abs(deform(rig, {"thumb_cmc_rot": 0.0})[0] - rig.rest_points).max() \
        <= 1e-5 * rig.frame.length


def test_positive_is_opposition_on_either_hand(sample_rig, left_rig):
    """Positive turns the thumb's pad (the palm side of its IP) toward the palm and the
    fingers: out of the palm normal's side, on a right and a left hand alike."""
    for rig in (sample_rig, left_rig):
        ip = JOINT_INDEX["thumb_ip"]
        pad = rig.axes.palm_side[ip]
        before = pose_skeleton(rig, _angles())[0][0, ip] @ pad
        after = pose_skeleton(rig, _angles(thumb_cmc_rot=30.0))[0][0, ip] @ pad
        n = rig.frame.palm_normal
        assert after @ n < before @ n - 0.1, rig.frame.side
        index = rig.joint_positions[JOINT_INDEX["index_mp"]] - rig.joint_positions[ip]
        assert after @ index > before @ index, rig.frame.side


def test_a_rig_and_pose_stored_without_it_read_it_as_zero(sample_rig, tmp_path):
    """A rig whose hand:dof:names lack thumb_cmc_rot (written before it existed) loads with
    it at its anatomical range; a pose without it poses as before, to the byte."""
    stage = Usd.Stage.CreateNew(str(tmp_path / "old.usda"))
    prim = _rigged_mesh(stage, sample_rig)
    old = [d for d in DOF_NAMES if d != "thumb_cmc_rot"]
    keep = [DOF_NAMES.index(d) for d in old]
    for name in ("lowerLimits", "upperLimits"):
        attr = prim.GetAttribute(f"hand:dof:{name}")
        attr.Set(Vt.FloatArray([attr.Get()[i] for i in keep]))
    prim.GetAttribute("hand:dof:names").Set(old)
    fist = np.zeros((2, len(old)))
    fist[1, old.index("index_mp_flex")] = 70.0
    fist[1, old.index("thumb_ip_flex")] = 40.0
    write_pose(prim, fist, np.array([1.0, 2.0]), tuple(old))
    stage.GetRootLayer().Save()
    reopened = Usd.Stage.Open(str(tmp_path / "old.usda"))
    again = reopened.GetPrimAtPath("/Hand")
    rig = read_rig(again)
    assert rig.dofs.names == DOF_NAMES
    assert (rig.dofs.lower[ROT], rig.dofs.upper[ROT]) == (-10.0, 45.0)
    np.testing.assert_array_equal(rig.axes.twist, sample_rig.axes.twist)
    angles = read_pose(again, pose_times(again), rig)
    assert angles.shape == (2, len(DOF_NAMES)) and np.all(angles[:, ROT] == 0.0)
    new = np.zeros_like(angles)
    new[:, keep] = fist.astype(np.float32)
    assert np.array_equal(angles, new)
    # written again by today's usdhand: all 25 DOFs, the same bytes posed
    new_stage = Usd.Stage.CreateNew(str(tmp_path / "new.usda"))
    today = _rigged_mesh(new_stage, rig)
    assert list(today.GetAttribute("hand:dof:names").Get()) == list(DOF_NAMES)
    assert np.array_equal(deform(rig, angles), deform(read_rig(today), new))


def _rigged_mesh(stage: Usd.Stage, rig) -> Usd.Prim:
    """``rig`` written by today's usdhand on a mesh /Hand of ``stage``."""
    mesh = UsdGeom.Mesh.Define(stage, "/Hand")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(rig.rest_points.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(rig.triangles)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
        np.ascontiguousarray(rig.triangles.reshape(-1), dtype=np.int32)))
    write_rig(mesh.GetPrim(), rig)
    return mesh.GetPrim()
