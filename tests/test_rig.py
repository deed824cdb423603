"""The sweep rig (paper sections 2.1-2.4, 2.6) on the sample hand and the skinned glTF hands."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import GLB_RIGS, finger_vertex_mask

from usdhand.anatomy import FINGERS, JOINT_NAMES, joint_parents
from usdhand.deformers.stack import deform
from usdhand.geometry.rotations import axis_angle_matrices
from usdhand.rig.build import build_rig
from usdhand.rig.pose import pose_keys, pose_skeleton
from usdhand.rig.presets import FIST
from usdhand.rig.skeleton import DOF_NAMES, JOINT_INDEX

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
