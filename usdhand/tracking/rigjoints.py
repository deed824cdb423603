"""The rig's joints as tracking joints: their rest frames in the tracking convention, and the
posed rig as a tracking sequence (:func:`joints_from_rig`, for export and for tests).

A tracking joint frame (WebXR and OpenXR alike) has -Z along the bone toward the tip and -Y
out of the palm side; X completes a right-handed frame. The rig's rest frame of joint j takes
the bone from j to its child (the fingertip keeps its parent's bone, the wrist the hand's
finger direction) and the rig's own palm side of that bone (:class:`~usdhand.rig.skeleton.
JointAxes` ``palm_side``; the palm normal for the wrist), so a posed joint's frame is its
bone's rotation times its rest frame.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from usdhand.anatomy import FINGERS, chain
from usdhand.rig.pose import clamp_angles, pose_angles, pose_skeleton
from usdhand.tracking.jointnames import FAMILY_JOINTS, RIG_NAMES
from usdhand.tracking.sequence import HandSequence


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def bone_directions(rig) -> np.ndarray:
    """(J, 3) rest direction of each rig joint's bone: toward its child; a fingertip keeps
    its parent's, the wrist the hand's finger direction."""
    names = list(rig.joint_names)
    p = np.asarray(rig.joint_positions, dtype=np.float64)
    out = np.zeros_like(p)
    out[names.index("wrist")] = rig.frame.finger_dir
    for f in FINGERS:
        c = [names.index(n) for n in chain(f)]
        for a, b in zip(c[:-1], c[1:]):
            out[a] = _unit(p[b] - p[a])
        out[c[-1]] = out[c[-2]]
    return out


def rest_frames(rig) -> np.ndarray:
    """(J, 3, 3) rest frames of the rig's joints in the tracking convention: columns X, Y, Z
    with Z = -bone, Y = -(palm side, orthogonal to the bone), X = Y x Z."""
    b = bone_directions(rig)
    side = np.array(rig.axes.palm_side, dtype=np.float64)
    side[list(rig.joint_names).index("wrist")] = rig.frame.palm_normal
    side = _unit(side - np.sum(side * b, axis=1, keepdims=True) * b)
    z, y = -b, -side
    return np.stack([np.cross(y, z), y, z], axis=-1)


def posed_joints(rig, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Posed positions (F, J, 3) in rig units and bone rotations (F, J, 3, 3) of in-limit
    angles (F, 25)."""
    rot, trans = pose_skeleton(rig, angles)
    pos = np.einsum("fjab,jb->fja", rot, np.asarray(rig.joint_positions, np.float64)) + trans
    return pos, rot


def joints_from_rig(rig, angles, family: str = "webxr", times=None,
                    fps: float = 90.0) -> HandSequence:
    """The rig posed by ``angles`` ((F, 25) degrees in ``rig.dofs.names`` order, or a dict;
    clamped to the limits) as a ``family`` tracking sequence in metres: the rig's joints in
    the rig's own space (``webxr``/``openxr``, with the joint frames as orientations; OpenXR's
    ``palm`` halfway along the middle metacarpal with its frame) or ``mediapipe`` landmarks
    about their centre (positions only). ``times`` default to ``fps`` frames per second."""
    a = clamp_angles(rig.dofs, pose_angles(angles, "joints_from_rig"))
    pos, rot = posed_joints(rig, a)
    names = list(rig.joint_names)
    m = float(rig.meters_per_unit)
    nf = len(a)
    t = np.arange(nf) / fps if times is None else np.asarray(times, dtype=np.float64)
    rig_names = RIG_NAMES[family]
    idx = [names.index(n) if n is not None else -1 for n in rig_names]
    out_pos = pos[:, idx] * m
    quat = None
    if family != "mediapipe":
        frames = rot @ rest_frames(rig)[None]
        mats = frames[:, idx]
        if family == "openxr":
            mc, mm = names.index("middle_cmc"), names.index("middle_mp")
            out_pos[:, 0] = 0.5 * (pos[:, mc] + pos[:, mm]) * m
            mats[:, 0] = frames[:, mc]
        quat = Rotation.from_matrix(mats.reshape(-1, 3, 3)).as_quat().reshape(nf, -1, 4)
    else:
        out_pos = out_pos - out_pos.mean(axis=1, keepdims=True)
    joints = FAMILY_JOINTS[family]
    return HandSequence(family, joints, t, out_pos, np.ones((nf, len(joints)), dtype=bool),
                        rig.frame.side, quat, None, "rig")
