"""Driving the rig from hand tracking: random poses within the limits survive
joints_from_rig -> write -> read -> solve (1 degree with orientations, 3 degrees from positions
only, fingertips within 2 mm) in any reference space; noisy joints stay within the limits and
the One Euro filter cuts their fingertip jitter >= 3x with <= 2 frames of lag; a pinch survives
other hand proportions; the hand must be the rig's or be mirrored explicitly."""
from __future__ import annotations

import copy
import sys
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from tracking_hands import (
    pinch_pose,
    proportions,
    random_angles,
    small_rig,
    smooth_angles,
    tip_gap,
)

from usdhand.anatomy import FINGERS, chain
from usdhand.errors import TrackingError
from usdhand.tracking import (
    is_regular,
    joints_from_rig,
    one_euro,
    read,
    resample,
    resample_angles,
    solve,
    write,
)
from usdhand.tracking.handspace import mirrored
from usdhand.tracking.rigjoints import bone_directions, posed_joints

FRAMES = 240
WRIST = slice(-2, None)  # wrist_flex, wrist_dev: no tracker sees the forearm


@pytest.fixture(scope="module")
def rig():
    return small_rig()


@pytest.fixture(scope="module")
def truth(rig):
    return random_angles(rig, FRAMES, seed=7)


def _reference_space(seq, seed: int = 0):
    """``seq`` moved into another reference space (a random rotation and a translation)."""
    rng = np.random.default_rng(seed)
    turn = Rotation.random(random_state=seed)
    seq.positions = turn.apply(seq.positions.reshape(-1, 3)).reshape(seq.positions.shape) \
        + rng.uniform(-2.0, 2.0, 3)
    if seq.orientations is not None:
        q = (turn * Rotation.from_quat(seq.orientations.reshape(-1, 4))).as_quat()
        seq.orientations = q.reshape(seq.orientations.shape)
    return seq


def _tip_ids(rig) -> list[int]:
    return [list(rig.joint_names).index(f"{f}_tip") for f in FINGERS]


def _errors(rig, solution, truth):
    """Largest angle error per DOF (degrees, wrist excluded) and largest fingertip distance
    (mm) from the true pose in the hand's own frame (the wrist is not solved)."""
    hand = truth.copy()
    hand[:, WRIST] = 0.0
    err = np.abs(solution.angles - hand)
    tips = _tip_ids(rig)
    got, want = posed_joints(rig, solution.angles)[0], posed_joints(rig, hand)[0]
    tip = np.linalg.norm(got[:, tips] - want[:, tips], axis=2) * rig.meters_per_unit * 1e3
    return err.max(axis=0), float(tip.max())


@pytest.mark.parametrize("family,fmt", [("webxr", "webxr-hand"), ("openxr", "openxr-hand"),
                                        ("webxr", "csv")])
def test_round_trip_with_orientations(tmp_path, rig, truth, family, fmt):
    seq = _reference_space(joints_from_rig(rig, truth, family))
    path = tmp_path / ("hand.csv" if fmt == "csv" else "hand.json")
    write(path, seq, fmt)
    got = solve(rig, read(path))
    angle_err, tip_err = _errors(rig, got, truth)
    assert angle_err.max() < 1.0, dict(zip(rig.dofs.names, angle_err.round(3)))
    assert tip_err < 2.0 and got.tip_residual_mm.max() < 2.0
    assert np.all(got.angles[:, WRIST] == 0.0)
    assert got.filled_frames == 0 and got.scale == pytest.approx(1 / rig.meters_per_unit)


def test_wrist_frame_convention_does_not_bias_the_angles(rig, truth):
    """A runtime whose wrist frame sits 10 degrees from the rig's (a real WebXR hand's does)
    and whose positions carry 2 mm of noise: the palm takes the frame-to-frame motion from
    the wrist orientation and the constant offset from the positions."""
    seq = _reference_space(joints_from_rig(rig, truth, "webxr"))
    w = seq.joint("wrist")
    tilt = Rotation.from_rotvec(np.radians(10.0) * np.array([0.6, 0.0, 0.8]))
    seq.orientations[:, w] = (Rotation.from_quat(seq.orientations[:, w]) * tilt).as_quat()
    got = solve(rig, seq)
    angle_err, _ = _errors(rig, got, truth)
    assert angle_err.max() < 1.0
    noisy = copy.deepcopy(seq)
    noisy.positions = noisy.positions + np.random.default_rng(3).normal(
        0.0, 0.002, seq.positions.shape)
    palm_dofs = [rig.dofs.index(f"{f}_mp_abd") for f in FINGERS[1:]]
    with_orientation = np.abs(solve(rig, noisy, fit=False).angles - truth)[:, palm_dofs]
    positions_only = np.abs(solve(rig, noisy, fit=False, use_orientations=False).angles
                            - truth)[:, palm_dofs]
    assert with_orientation.mean() < positions_only.mean()


def test_thumb_frame_convention_does_not_bias_its_opposition(rig, truth):
    """A runtime whose thumb-metacarpal frames are rolled 15 degrees about the bone from the
    rig's (a real WebXR hand's are) and whose positions carry 2 mm of noise: thumb_cmc_rot
    takes the frame-to-frame motion from the frames and their roll from the positions."""
    seq = _reference_space(joints_from_rig(rig, truth, "webxr"))
    t = seq.joint("thumb-metacarpal")
    roll = Rotation.from_rotvec(np.radians(15.0) * np.array([0.0, 0.0, 1.0]))  # about -Z
    seq.orientations[:, t] = (Rotation.from_quat(seq.orientations[:, t]) * roll).as_quat()
    rot = rig.dofs.index("thumb_cmc_rot")
    exact = solve(rig, seq)
    assert np.abs(exact.angles[:, rot] - truth[:, rot]).max() < 1.0
    noisy = copy.deepcopy(seq)
    noisy.positions = noisy.positions + np.random.default_rng(3).normal(
        0.0, 0.002, seq.positions.shape)
    with_frames = np.abs(solve(rig, noisy, fit=False).angles[:, rot] - truth[:, rot])
    positions_only = np.abs(solve(rig, noisy, fit=False, use_orientations=False).angles[:, rot]
                            - truth[:, rot])
    assert with_frames.mean() < 0.5 * positions_only.mean() and with_frames.mean() < 2.0


@pytest.mark.parametrize("how", ["mediapipe", "csv positions", "orientations ignored"])
def test_round_trip_positions_only(tmp_path, rig, truth, how):
    family = "mediapipe" if how == "mediapipe" else "webxr"
    seq = _reference_space(joints_from_rig(rig, truth, family))
    if how == "csv positions":
        seq.orientations = None
    path = tmp_path / ("hand.json" if how != "csv positions" else "hand.csv")
    write(path, seq, "csv" if how == "csv positions" else None)
    got = solve(rig, read(path), use_orientations=how != "orientations ignored")
    angle_err, tip_err = _errors(rig, got, truth)
    assert angle_err.max() < 3.0, dict(zip(rig.dofs.names, angle_err.round(3)))
    assert tip_err < 2.0


def _noisy(rig, fps: float, sigma: float, seed: int):
    truth = smooth_angles(rig, 360, fps, seed)
    seq = joints_from_rig(rig, truth, "webxr", fps=fps)
    rng = np.random.default_rng(seed)
    seq.positions = seq.positions + rng.normal(0.0, sigma, seq.positions.shape)
    return truth, seq


def test_noisy_joints_stay_within_limits(rig):
    _, seq = _noisy(rig, 90.0, 0.010, seed=2)
    for fit in (False, True):
        got = solve(rig, seq, fit=fit)
        assert np.all(got.angles >= rig.dofs.lower) and np.all(got.angles <= rig.dofs.upper)
    assert np.all(got.angles[:, WRIST] == 0.0)


def test_one_euro_cuts_fingertip_jitter(rig):
    """3 mm of noise on every joint at 90 Hz: jitter = RMS of the frame-to-frame change of
    the fingertips' error; lag = the frame shift that best matches the true fingertips."""
    fps = 90.0
    truth, seq = _noisy(rig, fps, 0.003, seed=1)
    tips = _tip_ids(rig)
    true_tips = posed_joints(rig, truth)[0][:, tips]

    def jitter(angles):
        step = np.diff(posed_joints(rig, angles)[0][:, tips] - true_tips, axis=0)
        return np.sqrt(np.mean(np.sum(step ** 2, axis=2))) * rig.meters_per_unit * 1e3

    def lag(angles):
        got = posed_joints(rig, angles)[0][:, tips]
        cost = [np.mean(np.sum((got[k + 20:] - true_tips[20:len(got) - k]) ** 2, axis=2))
                for k in range(8)]
        return int(np.argmin(cost))

    raw = solve(rig, seq)
    smooth = solve(rig, seq, smooth=(5.0, 0.01))
    np.testing.assert_array_equal(smooth.angles, one_euro(raw.times, raw.angles, 5.0, 0.01))
    ratio = jitter(raw.angles) / jitter(smooth.angles)
    assert ratio >= 3.0, (jitter(raw.angles), jitter(smooth.angles))
    assert lag(smooth.angles) <= 2 and lag(raw.angles) == 0
    assert np.all(smooth.angles >= rig.dofs.lower) and np.all(smooth.angles <= rig.dofs.upper)


@pytest.mark.parametrize("index_pose", [(55, 0, 60, 30), (50, 0, 70, 35), (60, 0, 80, 40),
                                        (45, 0, 55, 25)])
def test_pinch_survives_otherproportions(rig, index_pose):
    """A hand with a 12% longer thumb and a shorter index and middle finger pinches (thumb
    tip on index tip); on the sample rig the fit keeps the contact, the bone directions
    alone do not."""
    other = proportions(rig, {"thumb": 1.12, "index": 0.92, "middle": 0.95})
    pose, gap = pinch_pose(other, index_pose)
    assert gap < 0.01
    seq = _reference_space(joints_from_rig(other, np.repeat(pose[None], 3, axis=0)))
    fitted = tip_gap(rig, solve(rig, seq).angles)
    directions = tip_gap(rig, solve(rig, seq, fit=False).angles)
    assert fitted.max() < 1.0 and directions.min() > 10.0, (fitted, directions)


def test_free_fingers_keep_their_shape_acrossproportions(rig):
    """Other proportions (every digit 5-12% longer or shorter), fingertips apart: the fit
    keeps the tracked bone directions (the true angles) instead of bending fingers to chase
    fingertip places they cannot reach."""
    other = proportions(rig, {"thumb": 1.12, "index": 0.92, "middle": 0.95, "ring": 1.05,
                               "little": 0.9})
    truth = random_angles(rig, 200, seed=11)
    truth[:, WRIST] = 0.0
    apart = tip_gap(other, truth) > 40.0
    got = solve(rig, joints_from_rig(other, truth))
    err = np.abs(got.angles - truth)[apart]
    assert apart.sum() > 100
    assert err.mean() < 1.0 and np.percentile(err, 95) < 3.0, (err.mean(), err.max())


def test_thumb_reaches_the_index_tip(rig):
    """The rig's two CMC DOFs, MP and IP put the thumb tip on the index tip of a curled index
    finger (the sample hand's thumb alone does not reach an open 'O' pinch's: there the fit's
    contact term moves the index too)."""
    for index_pose in [(55, 0, 60, 30), (60, 0, 80, 40)]:
        assert pinch_pose(rig, index_pose)[1] < 0.01


def test_handedness_must_match_or_be_mirrored(tmp_path, rig, truth):
    seq = joints_from_rig(rig, truth[:20])
    left = mirrored(seq)
    assert left.handedness == "left"
    write(tmp_path / "left.json", left)
    recording = read(tmp_path / "left.json")
    with pytest.raises(TrackingError) as info:
        solve(rig, recording)
    msg = str(info.value)
    assert msg.startswith(str(tmp_path / "left.json")) and "frame 0 (time 0 s)" in msg
    assert "joint wrist" in msg and "left hand but the rig is a right hand" in msg
    got = solve(rig, recording, mirror=True)
    assert np.abs(got.angles - truth[:20])[:, :22].max() < 1.0
    with pytest.raises(TrackingError, match="drop the mirror"):
        solve(rig, seq, mirror=True)


def test_left_rig(truth):
    left_rig = small_rig("left")
    right = joints_from_rig(small_rig(), truth[:30])
    got = solve(left_rig, right, mirror=True)  # the left sample hand mirrors the right one
    assert np.abs(got.angles - truth[:30])[:, :22].max() < 1.0
    own = solve(left_rig, joints_from_rig(left_rig, truth[:30], "mediapipe"))
    assert np.abs(own.angles - truth[:30])[:, :22].max() < 3.0


def test_filled_frames_are_counted(tmp_path, rig, truth):
    seq = joints_from_rig(rig, truth[:40])
    seq.tracked[[3, 4, 17], 9] = False
    seq.tracked[30, :] = False
    write(tmp_path / "gaps.json", seq)
    with pytest.warns(UserWarning, match="4 of 40 frames had untracked joints"):
        recording = read(tmp_path / "gaps.json")
    got = solve(rig, recording)
    assert got.filled_frames == 4
    ok = np.ones(40, dtype=bool)
    ok[[3, 4, 17, 30]] = False
    assert np.abs(got.angles - truth[:40])[ok, :22].max() < 1.0


def test_resample_irregular_recording(rig, truth):
    rng = np.random.default_rng(4)
    times = np.cumsum(rng.uniform(0.008, 0.014, 60))
    seq = joints_from_rig(rig, truth[:60], "openxr", times=times)
    assert not is_regular(seq.times)
    fixed = resample(seq, 90.0)
    assert is_regular(fixed.times) and fixed.times[0] == times[0]
    assert fixed.times[-1] <= times[-1] < fixed.times[-1] + 1 / 90
    k = 10
    t = fixed.times[k]
    i = np.searchsorted(times, t) - 1
    s = (t - times[i]) / (times[i + 1] - times[i])
    np.testing.assert_allclose(fixed.positions[k],
                               (1 - s) * seq.positions[i] + s * seq.positions[i + 1])
    r0, r1 = Rotation.from_quat(seq.orientations[i]), Rotation.from_quat(seq.orientations[i + 1])
    want = r0 * Rotation.from_rotvec(s * (r0.inv() * r1).as_rotvec())
    assert np.max((Rotation.from_quat(fixed.orientations[k]).inv() * want).magnitude()) < 1e-9
    got = solve(rig, seq, fps=90.0)
    assert len(got.times) == len(fixed.times)
    new_t, angles = resample_angles(times, truth[:60], 90.0)
    np.testing.assert_array_equal(new_t, fixed.times)
    np.testing.assert_allclose(angles[k], (1 - s) * truth[i] + s * truth[i + 1])


def test_one_euro_filter_properties():
    t = np.arange(200) / 60.0
    const = np.full((200, 3), 7.5)
    np.testing.assert_allclose(one_euro(t, const, 1.0, 0.5), const)
    step = np.where(t[:, None] < 1.0, -20.0, 35.0) * np.ones((1, 4))
    out = one_euro(t, step, 1.0, 0.1)
    assert out.min() >= -20.0 and out.max() <= 35.0  # convex blends: within the input range
    assert out[-1, 0] == pytest.approx(35.0, abs=0.5)
    x = np.random.default_rng(0).normal(size=(200, 3))
    each = np.stack([one_euro(t, x[:, c], 2.0, 0.3) for c in range(3)], axis=1)
    np.testing.assert_allclose(one_euro(t, x, 2.0, 0.3), each)  # channels independent
    for bad in [(0.0, 0.1), (1.0, -1.0), (float("nan"), 0.0)]:
        with pytest.raises(TrackingError, match="One Euro parameters"):
            one_euro(t, x, *bad)


def test_joints_from_rig_frames_follow_the_convention(rig):
    seq = joints_from_rig(rig, np.zeros((1, len(rig.dofs.names))), "openxr")
    rot = Rotation.from_quat(seq.orientations[0]).as_matrix()
    assert np.allclose(np.linalg.det(rot), 1.0)
    bones = bone_directions(rig)
    for k, name in enumerate(rig.joint_names, start=1):  # openxr: palm first
        np.testing.assert_allclose(-rot[k][:, 2], bones[k - 1], atol=1e-12)  # -Z: the bone
    for f in FINGERS[1:]:
        for n in chain(f):
            k = list(rig.joint_names).index(n) + 1
            assert -rot[k][:, 1] @ rig.frame.palm_normal > 0.9  # -Y: out of the palm
    mc, mm = (list(rig.joint_names).index(n) + 1 for n in ("middle_cmc", "middle_mp"))
    np.testing.assert_allclose(seq.positions[0, 0], 0.5 * (seq.positions[0, mc]
                                                           + seq.positions[0, mm]))
    marks = joints_from_rig(rig, np.zeros((1, len(rig.dofs.names))), "mediapipe")
    assert marks.orientations is None and np.allclose(marks.positions[0].mean(axis=0), 0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        joints_from_rig(rig, {"index_mp_flex": 30.0})
    with pytest.warns(UserWarning, match="clamped"):
        joints_from_rig(rig, {"index_mp_flex": 300.0})


def test_any_recording_gives_angles_within_limits(rig):
    """Joints anywhere (random points, collapsed fingers) still give finite in-limit angles;
    a recording whose joints all coincide is refused, naming it."""
    rng = np.random.default_rng(0)
    for family in ("webxr", "openxr", "mediapipe"):
        seq = joints_from_rig(rig, np.zeros((6, len(rig.dofs.names))), family)
        seq.positions = rng.normal(0.0, 0.05, seq.positions.shape)
        seq.positions[3:, 3:] = seq.positions[3:, 3:4]
        got = solve(rig, seq, smooth=(1.0, 0.1))
        assert np.all(np.isfinite(got.angles))
        assert np.all(got.angles >= rig.dofs.lower) and np.all(got.angles <= rig.dofs.upper)
        seq.positions[:] = seq.positions[:, :1]
        seq.source = "collapsed.json"
        with pytest.raises(TrackingError, match="collapsed.json: the joints all coincide"):
            solve(rig, seq)


def test_fit_in_chunks_is_the_fit_at_once(rig, truth, monkeypatch):
    solve_mod = sys.modules["usdhand.tracking.solve"]  # the attribute is the function
    seq = joints_from_rig(proportions(rig, {"index": 0.9}), truth[:50])
    whole = solve(rig, seq)
    monkeypatch.setattr(solve_mod, "FIT_CHUNK", 7)
    np.testing.assert_allclose(solve(rig, seq).angles, whole.angles, atol=1e-9)
