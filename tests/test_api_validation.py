"""The Python API checks its pose arrays as the CLI checks pose files: ``usdhand.deform`` and
``DeformerStack`` refuse None, non-numbers, wrong shapes and NaN/inf angles with a
:class:`PoseError` naming the DOF and the frame, in the array and the dict forms; good poses
deform as before. Skeleton errors name the input."""
from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import usdhand
from usdhand.deformers.stack import DeformerStack, deform
from usdhand.errors import RigError
from usdhand.rig.build import build_rig
from usdhand.rig.pose import PoseError, angles_array
from usdhand.rig.skeleton import DOF_NAMES


@pytest.fixture(scope="module")
def rig():
    return build_rig(usdhand.make_sample_hand(1000, "right"))


N = len(DOF_NAMES)


def _nan_at(frame: int, dof: str, value=np.nan, frames: int = 3) -> np.ndarray:
    a = np.zeros((frames, len(DOF_NAMES)))
    a[frame, DOF_NAMES.index(dof)] = value
    return a


BAD = {
    "all NaN": (np.full((3, N), np.nan), r"^deform: thumb_cmc_flex is nan at frame index 0"),
    "inf at frame 2": (_nan_at(2, "ring_pip_flex", np.inf),
                       r"^deform: ring_pip_flex is inf at frame index 2"),
    "-inf in one pose": (_nan_at(0, "wrist_dev", -np.inf, 1)[0],
                         r"^deform: wrist_dev is -inf at frame index 0"),
    "None": (None, r"^deform: no angles \(None\); expected \(frames, 25\)"),
    "object array": (np.array([[None] * N], dtype=object),
                     r"^deform: angles must be numbers.*an array of objects \(e\.g\. None\)"),
    "object array of numbers": (np.zeros((2, N), dtype=object), r"an array of objects"),
    "strings": (np.array([["10"] * N]), r"an array of strings \(e\.g\. '10'\)"),
    "booleans": (np.zeros((1, N), dtype=bool), r"an array of booleans"),
    "complex": (np.zeros((1, N), dtype=complex), r"an array of complex numbers"),
    "ragged": ([[0.0] * N, [0.0] * (N - 1)], r"^deform: angles are not a \(frames, 25\) array"),
    "24 wide": (np.zeros((2, 24)), r"^deform: 24 angles for 25 DOFs; expected \(frames, 25\)"),
    "26 wide": (np.zeros(26), r"^deform: 26 angles for 25 DOFs"),
    "3-D": (np.zeros((2, 3, N)), r"^deform: shape \(2, 3, 25\) for 25 DOFs"),
    "scalar": (np.float64(1.0), r"^deform: shape \(\) for 25 DOFs"),
    "dict NaN": ({"index_mp_flex": float("nan")}, r"^deform: index_mp_flex is nan at frame "
                 r"index 0"),
    "dict None": ({"index_mp_flex": None}, r"^deform: index_mp_flex = None is not a number"),
    "dict string": ({"thumb_ip_flex": "30"}, r"^deform: thumb_ip_flex = '30' is not a number"),
    "dict bool": ({"thumb_ip_flex": True}, r"thumb_ip_flex = True is not a number"),
    "dict unknown": ({"index_knuckle": 10.0}, r"^deform: unknown DOF name\(s\) index_knuckle"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_deform_refuses_bad_angles_naming_dof_and_frame(rig, case):
    angles, message = BAD[case]
    with pytest.raises(PoseError, match=message) as err:
        deform(rig, angles)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("method", ["evaluate", "batches", "steps"])
def test_the_stack_refuses_them_too(rig, method):
    stack = DeformerStack(rig, ["sweep"])
    with pytest.raises(PoseError, match=r"^angles: middle_dip_flex is nan at frame index 1"):
        result = getattr(stack, method)(_nan_at(1, "middle_dip_flex"))
        list(result) if method != "evaluate" else result


def test_good_poses_deform_to_finite_points_in_every_form(rig):
    pose = {"index_mp_flex": 60.0, "thumb_ip_flex": 20}
    full = np.zeros(len(DOF_NAMES))
    full[DOF_NAMES.index("index_mp_flex")] = 60.0
    full[DOF_NAMES.index("thumb_ip_flex")] = 20.0
    a = deform(rig, pose)
    for other in (full, full[None], full.tolist(), full.astype(np.float32),
                  np.round(full).astype(np.int64)[None]):
        b = deform(rig, other)
        assert b.shape == (1, rig.n_points, 3)
        np.testing.assert_allclose(b, a, atol=1e-9 * rig.frame.length)
    assert np.all(np.isfinite(a))
    moved = np.linalg.norm(a[0] - rig.rest_points, axis=1).max()
    assert moved > 0.05 * rig.frame.length  # the index finger folded
    assert deform(rig, np.zeros((0, N))).shape == (0, rig.n_points, 3)


def test_out_of_limit_angles_still_clamp_with_a_warning(rig):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pts = deform(rig, {"index_pip_flex": 400.0})
    assert np.all(np.isfinite(pts))
    assert any("index_pip_flex = 400.00 deg at frame index 0" in str(w.message)
               for w in caught)


def test_pose_files_name_the_time_of_a_bad_sample():
    """The pose read path (hand:pose:angles) uses the same check and names the time."""
    values = np.zeros((3, 2))
    values[2, 1] = np.nan
    with pytest.raises(PoseError, match=r"^/H\.hand:pose:angles: ring_mp_abd is nan at "
                       r"time 7 "):
        angles_array(["index_mp_flex", "ring_mp_abd"], values, "/H.hand:pose:angles",
                     times=[5.0, 6.0, 7.0])


def _thumb_in_palm_plane(j, f):
    """Thumb IP and tip moved into the plane of the wrist and the finger MPs."""
    j[3] = f.origin + 0.5 * f.length * f.finger_dir + 0.2 * f.length * f.radial
    j[4] = f.origin + 0.7 * f.length * f.finger_dir + 0.3 * f.length * f.radial


@pytest.mark.parametrize("edit,message", [
    (lambda j, f: j.__setitem__(9, j[8]), r"index: two joints of the chain coincide"),
    (_thumb_in_palm_plane, r"cannot tell the palm side"),
])
def test_skeleton_errors_name_the_input(edit, message):
    from usdhand.rig.skeleton import hand_frame

    asset = usdhand.make_sample_hand(1000, "right")
    joints = asset.joint_positions.copy()
    edit(joints, hand_frame(joints, "right"))
    bad = dataclasses.replace(asset, joint_positions=joints, source="bent.glb")
    with pytest.raises(RigError, match=rf"^bent\.glb: .*{message}"):
        build_rig(bad)
