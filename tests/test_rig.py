"""The sweep rig (paper sections 2.1-2.4, 2.6) on the sample hand and the skinned glTF hands,
and the thumb's opposition DOF (``thumb_cmc_rot``)."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import GLB_RIGS, finger_vertex_mask
from pxr import Usd, UsdGeom, Vt

from usdhand.anatomy import FINGERS, JOINT_NAMES, joint_parents
from usdhand.deformers.stack import deform
from usdhand.geometry.rotations import axis_angle, axis_angle_matrices
from usdhand.rig.build import build_rig
from usdhand.rig.pose import pose_keys, pose_skeleton
from usdhand.rig.presets import FIST
from usdhand.rig.skeleton import ANATOMICAL_LIMITS, DOF_NAMES, JOINT_INDEX
from usdhand.usd.poseio import pose_times, read_pose, write_pose
from usdhand.usd.rig_check import read_rig
from usdhand.usd.rigio import write_rig

RIGS = ["sample_rig", *GLB_RIGS, "left_rig"]


@pytest.fixture(scope="module")
def left_rig(sample_left_asset):
    return build_rig(sample_left_asset)


@pytest.fixture(params=RIGS)
def rig(request):
    return request.getfixturevalue(request.param)


def test_rest_pose_reproduces_rest_mesh(rig):
    points = deform(rig, {})[0]
    err = np.abs(points - rig.rest_points).max()
    assert err <= 1e-5 * rig.frame.length


def test_weights_are_a_partition_of_unity(rig):
    w = rig.weights
    assert np.all(w >= 0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("finger", FINGERS)
def test_finger_vertices_weigh_one_on_their_sweep(rig, finger):
    mask = finger_vertex_mask(rig, finger)
    assert mask.sum() > 20
    k = FINGERS.index(finger)
    assert np.all(rig.weights[mask, k] == 1.0)


def _subtree(j: int) -> set[int]:
    parents = joint_parents()
    out = {j}
    for i in range(len(parents)):
        if parents[i] in out:
            out.add(i)
    return out


@pytest.mark.parametrize("dof", ["index_mp_flex", "middle_pip_flex", "thumb_mp_flex",
                                 "little_dip_flex", "ring_mp_abd", "thumb_cmc_abd",
                                 "thumb_cmc_rot"])
def test_one_dof_rotates_distal_keys_exactly(rig, dof):
    angle = 60.0 if dof.endswith("flex") else 15.0
    d = DOF_NAMES.index(dof)
    angles = np.zeros((1, len(DOF_NAMES)))
    angles[0, d] = angle
    j = rig.dofs.joints[d]
    axis = {"flex": rig.axes.flex, "abd": rig.axes.abd, "rot": rig.axes.twist}[
        rig.dofs.kinds[d]][j]
    rot = axis_angle_matrices(axis, np.radians(angle))
    pivot = rig.joint_positions[j]
    R, t = pose_skeleton(rig, angles)
    below = _subtree(j)
    checked = 0
    for keys in rig.sweeps:
        pos, frames = pose_keys(keys, rig.parents, R, t)
        for k in range(len(keys.positions)):
            r = keys.joints[k]
            if r not in below or (r == j and keys.blend[k] != 1.0):
                continue
            expect = rot @ (keys.positions[k] - pivot) + pivot
            np.testing.assert_allclose(pos[0, k], expect, atol=1e-4 * rig.frame.length)
            np.testing.assert_allclose(frames[0, k], rot @ keys.frames[k], atol=1e-4)
            checked += 1
    assert checked >= 2


@pytest.mark.parametrize("finger", FINGERS)
def test_flexing_one_joint_moves_only_its_finger(rig, finger):
    """The sweep stage's locality (the palm stage moves the palm near a bent finger too:
    tests/test_palm.py)."""
    # the thumb's MP range may be short of 60 degrees on a hand that rests with it flexed
    dof = "thumb_ip_flex" if finger == "thumb" else f"{finger}_mp_flex"
    points = deform(rig, {dof: 60.0}, ["sweep"])[0]
    k = FINGERS.index(finger)
    still = rig.weights[:, k] == 0
    assert np.abs(points[still] - rig.rest_points[still]).max() <= 1e-6 * rig.frame.length
    # fingertip vertices follow the joint rotation, seen from the joint
    mp = rig.joint_positions[JOINT_INDEX[dof.rsplit("_", 1)[0]]]
    tip = rig.joint_positions[JOINT_INDEX[f"{finger}_tip"]]
    near_tip = np.argsort(np.linalg.norm(rig.rest_points - tip, axis=1))[:10]
    # seen from the joint along its axis: the angle swept in the plane normal to the axis
    axis = rig.axes.flex[JOINT_INDEX[dof.rsplit("_", 1)[0]]]
    v0 = rig.rest_points[near_tip] - mp
    v1 = points[near_tip] - mp
    v0 -= np.outer(v0 @ axis, axis)
    v1 -= np.outer(v1 @ axis, axis)
    cos = np.sum(v0 * v1, 1) / np.linalg.norm(v0, axis=1) / np.linalg.norm(v1, axis=1)
    seen = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert np.all(np.abs(seen - 60.0) < 2.0), seen


def _fist_angles():
    a = np.zeros((1, len(DOF_NAMES)))
    for k, v in FIST.items():
        a[0, DOF_NAMES.index(k)] = v
    return a


def test_fist_bends_every_finger_toward_the_palm(rig):
    R, t = pose_skeleton(rig, _fist_angles())
    n = rig.frame.palm_normal
    posed_joints = np.einsum("jab,jb->ja", R[0], rig.joint_positions) + t[0]
    # the thumb folds over the fingers: its tip comes close to the middle finger's PIP
    tip, pip = JOINT_INDEX["thumb_tip"], JOINT_INDEX["middle_pip"]
    before = np.linalg.norm(rig.joint_positions[tip] - rig.joint_positions[pip])
    after = np.linalg.norm(posed_joints[tip] - posed_joints[pip])
    assert after < 0.5 * before
    # at MP 90 degrees each proximal phalanx points out of the palm (backwards would be < 0)
    for f in FINGERS[1:]:
        mp, pip = JOINT_INDEX[f"{f}_mp"], JOINT_INDEX[f"{f}_pip"]
        length = np.linalg.norm(rig.joint_positions[pip] - rig.joint_positions[mp])
        assert (posed_joints[pip] - posed_joints[mp]).dot(n) > 0.7 * length, f
    points = deform(rig, _fist_angles())[0]
    for f in FINGERS[1:]:
        mask = finger_vertex_mask(rig, f)
        moved = (points[mask] - rig.rest_points[mask]) @ n
        assert np.median(moved) > 0.05 * rig.frame.length, f


def _polyline_distance(p, chain_points):
    best = np.full(len(p), np.inf)
    for a, b in zip(chain_points[:-1], chain_points[1:]):
        ab = b - a
        s = np.clip((p - a) @ ab / ab.dot(ab), 0, 1)
        best = np.minimum(best, np.linalg.norm(p - (a + s[:, None] * ab), axis=1))
    return best


def test_fist_keeps_finger_vertices_on_their_finger(rig):
    from usdhand.anatomy import chain

    R, t = pose_skeleton(rig, _fist_angles())
    posed_joints = np.einsum("jab,jb->ja", R[0], rig.joint_positions) + t[0]
    # the volume stage widens the fold regions on purpose (tested in test_folds)
    points = deform(rig, _fist_angles(), ["sweep", "palm", "crease", "selfIntersection"])[0]
    for k, f in enumerate(FINGERS):
        mask = finger_vertex_mask(rig, f)
        assert np.all(np.argmax(rig.weights[mask], axis=1) == k)
        ids = [JOINT_INDEX[n] for n in chain(f)[1:]]
        own = _polyline_distance(points[mask], posed_joints[ids])
        rest = _polyline_distance(rig.rest_points[mask], rig.joint_positions[ids])
        assert np.all(own <= rest + 0.01 * rig.frame.length), f


def test_left_hand_is_the_mirror_of_the_right(sample_rig, left_rig):
    assert sample_rig.frame.side == "right" and left_rig.frame.side == "left"
    mirror = np.array([-1.0, 1.0, 1.0])
    right = deform(sample_rig, _fist_angles())[0]
    left = deform(left_rig, _fist_angles())[0]
    np.testing.assert_allclose(left, right * mirror, atol=1e-6 * sample_rig.frame.length)


def test_joint_names_are_canonical(rig):
    assert rig.joint_names == JOINT_NAMES


# ---- the thumb's opposition: thumb_cmc_rot ----------------------------------------------------
# The thumb metacarpal's axial rotation at the CMC turns everything after it about the
# metacarpal's own axis (bones, sweep keys, skin) and nothing else; positive is opposition on
# either hand; 0 costs no float change; rigs and pose files written before it existed read it
# as 0 with its anatomical range.

ROT = DOF_NAMES.index("thumb_cmc_rot")
THUMB_AFTER_CMC = ("thumb_mp", "thumb_ip", "thumb_tip")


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
    finger; the volume stage, which restores each bone's volume (the palm's among them, which
    the twist shears at the thumb's base), moves them by less than two thousandths of the
    hand's length."""
    local = [s for s in rig.deformers if s != "volume"]
    for stages in (local, rig.deformers):
        rest = deform(rig, {}, stages)[0]
        turned = deform(rig, {"thumb_cmc_rot": 30.0}, stages)[0]
        for f in FINGERS[1:]:
            m = finger_vertex_mask(rig, f)
            if stages is local:
                assert np.array_equal(turned[m], rest[m]), f  # bit-identical
            else:
                assert np.abs(turned[m] - rest[m]).max() <= 2e-3 * rig.frame.length, f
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
