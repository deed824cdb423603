"""Sweep keys: where they sit at rest and which bone each one rides (paper section 2.2).

Keys are taken at every joint of a digit's chain and just before and after it. Spacing is per
joint in absolute terms: delta_j = min(ratio x shorter adjacent bone, cap x hand length), so
two keys on one bone never meet. The key before a joint rides the proximal
bone, the key after it the distal bone, and the joint key takes half the joint's rotation
(slerp of the two bone frames at 0.5). The first key lies on the forearm side
of the wrist and does not move; one key past the tip rides the distal bone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdhand.anatomy import chain
from usdhand.errors import UsdhandError
from usdhand.geometry.bspline import chord_length_params
from usdhand.geometry.rotations import frame_from_axes, slerp_matrices
from usdhand.rig.skeleton import JOINT_INDEX, JointAxes

KEY_RATIO = 0.45
"""Key offset as a fraction of the shorter bone at a joint (0.45 folds least)."""
KEY_CAP = 0.10
"""Upper bound of a key offset as a fraction of the hand length (wrist to middle tip)."""


@dataclass
class SweepKeys:
    """The rest keys of one sweep.

    ``joints[i]`` is the joint whose transform moves key i (-1: fixed forearm), ``blend[i]`` how
    much of that joint's own rotation the key's frame takes (0.5 at a joint, else 1).
    """

    name: str
    positions: np.ndarray
    frames: np.ndarray
    joints: np.ndarray
    blend: np.ndarray
    params: np.ndarray
    joint_params: np.ndarray
    """t of each joint of the chain (wrist first) on this sweep's position curve."""


def sweep_keys(finger: str, joints: np.ndarray, axes: JointAxes, hand_length: float,
               ratio: float = KEY_RATIO, cap: float = KEY_CAP) -> SweepKeys:
    """Rest keys of the sweep from the wrist through ``finger`` to its tip."""
    names = ("wrist",) + chain(finger)
    ids = [JOINT_INDEX[n] for n in names]
    p = joints[ids]
    bones = np.diff(p, axis=0)
    lengths = np.linalg.norm(bones, axis=1)
    if np.any(lengths <= 1e-9 * hand_length):
        raise UsdhandError(f"{finger}: two joints of the chain coincide")
    hints = axes.palm_side[ids[:-1]]
    # the wrist's palm side is the palm normal; a digit's first bone uses the digit's own hint
    hints[0] = axes.palm_side[ids[1]]
    frames = frame_from_axes(bones, hints)
    pos, frm, rides, blend, is_joint = [], [], [], [], []
    for k in range(len(names) - 1):
        l_in = lengths[k - 1] if k > 0 else lengths[k]
        delta = min(ratio * min(l_in, lengths[k]), cap * hand_length)
        b_in = bones[k - 1] / lengths[k - 1] if k > 0 else bones[k] / lengths[k]
        f_in = frames[k - 1] if k > 0 else frames[k]
        parent = ids[k - 1] if k > 0 else -1
        pos += [p[k] - delta * b_in, p[k], p[k] + delta * bones[k] / lengths[k]]
        frm += [f_in, slerp_matrices(f_in, frames[k], 0.5), frames[k]]
        rides += [parent, ids[k], ids[k]]
        blend += [1.0, 0.5, 1.0]
        is_joint += [False, True, False]
    # the tip, and one key past it so the distal end of the curve is carried rigidly
    tail = min(ratio * lengths[-1], cap * hand_length)
    pos += [p[-1], p[-1] + tail * bones[-1] / lengths[-1]]
    frm += [frames[-1], frames[-1]]
    rides += [ids[-2], ids[-2]]
    blend += [1.0, 1.0]
    is_joint += [True, False]
    positions = np.array(pos)
    params = chord_length_params(positions)
    return SweepKeys(finger, positions, np.array(frm), np.array(rides, dtype=np.int64),
                     np.array(blend), params, params[np.array(is_joint)])
