"""Tracked joints -> the rig's DOF angles, all frames at once.

1. The recording is put in the rig's rest hand space (:mod:`usdhand.tracking.handspace`):
   scaled to the rig's bone lengths, its palm carried onto the rig's.
2. The direction solution (:mod:`usdhand.tracking.directions`): each joint's flexion and
   abduction from its tracked bone direction in the rig's frame of the parent bone; the
   thumb metacarpal's axial rotation from its tracked frame, or from the thumb's joints
   beyond it when there are only positions.
3. The position fit (:mod:`usdhand.tracking.fit`): bounded least squares on the joint and
   fingertip positions and the thumb-to-fingertip contacts from there, held near the
   direction solution, so contacts survive other proportions and free fingers keep their
   shape.
4. Optionally the One Euro filter on the angles (:mod:`usdhand.tracking.filtering`).

The wrist DOFs stay 0 (a tracker sees no forearm). The recording's hand must be the rig's,
or be mirrored explicitly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdhand.anatomy import FINGERS
from usdhand.errors import TrackingError
from usdhand.tracking.directions import direction_angles
from usdhand.tracking.filtering import one_euro, resample
from usdhand.tracking.fit import MAX_STEPS, PositionFit
from usdhand.tracking.handspace import hand_space, mirrored
from usdhand.tracking.rigjoints import posed_joints
from usdhand.tracking.sequence import HandSequence

FIT_CHUNK = 4096
"""Frames fitted together (each frame is its own problem; this bounds the memory)."""


@dataclass
class Solution:
    """What :func:`solve` returns.

    ``times`` (F,) seconds; ``angles`` (F, 25) degrees in ``rig.dofs.names`` order, within
    the rig's limits; ``tip_error_mm`` (F, 5) each fingertip's distance (thumb first) from
    its scaled tracked place, millimetres at the rig's size; ``filled_frames``: frames in
    which the recording had untracked joints (filled); ``scale``: rig units per metre of
    the recording (the rig's bone lengths over the tracked ones).
    """

    times: np.ndarray
    angles: np.ndarray
    tip_error_mm: np.ndarray
    filled_frames: int
    scale: float

    @property
    def tip_residual_mm(self) -> np.ndarray:
        """(F,) the largest fingertip distance of each frame (mm)."""
        return self.tip_error_mm.max(axis=1)


def check_side(rig, seq: HandSequence, mirror: bool) -> HandSequence:
    """``seq`` as the rig's hand: mirrored when ``mirror``; a hand that is not the rig's
    is a :class:`TrackingError`."""
    where = seq.source or "hand sequence"
    side = rig.frame.side
    if mirror:
        seq = mirrored(seq)
    if seq.handedness != side:
        if mirror:
            raise TrackingError(f"{where}: the recording is a {side} hand, as the rig is; "
                                "mirroring it would make it a "
                                f"{seq.handedness} hand (drop the mirror)")
        raise TrackingError(f"{where}: frame 0 (time {seq.times[0]:g} s): joint wrist: the "
                            f"recording is a {seq.handedness} hand but the rig is a {side} "
                            "hand; mirror the recording explicitly (mirror=True, --mirror) or "
                            f"record the {side} hand")
    return seq


def tip_errors(rig, angles: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(F, 5) fingertip distances (mm) between the rig posed by ``angles`` and ``targets``."""
    pos, _ = posed_joints(rig, angles)
    tips = [list(rig.joint_names).index(f"{f}_tip") for f in FINGERS]
    d = np.linalg.norm(pos[:, tips] - targets[:, tips], axis=2)
    return d * float(rig.meters_per_unit) * 1000.0


def solve(rig, seq: HandSequence, *, mirror: bool = False, fit: bool = True,
          use_orientations: bool = True, smooth: tuple[float, float] | None = None,
          fps: float | None = None, max_steps: int = MAX_STEPS) -> Solution:
    """The rig's angles that pose it as the recording ``seq`` (see the module doc).

    ``mirror``: mirror the recording (the other hand) first; ``fit``: run the position fit
    after the direction solution; ``use_orientations``: take the palm's motion from the
    wrist's tracked orientation and the thumb metacarpal's axial rotation from its tracked
    frame when the recording has orientations (else both from positions alone);
    ``smooth``: (min_cutoff Hz, beta) of a One Euro filter on the angles, None for none;
    ``fps``: resample the recording to this frame rate first.
    """
    seq = check_side(rig, seq, mirror)
    if fps is not None:
        seq = resample(seq, fps)
    space = hand_space(rig, seq, use_orientations)
    angles = direction_angles(rig, space.targets, space.bones)
    if fit:  # in chunks of frames: the fit's arrays grow with frames x DOFs^2
        for s in range(0, len(angles), FIT_CHUNK):
            part = slice(s, s + FIT_CHUNK)
            angles[part] = PositionFit(rig, space.targets[part], space.observed).solve(
                angles[part], max_steps)
    if smooth is not None:
        angles = one_euro(seq.times, angles, *smooth)
    return Solution(seq.times, angles, tip_errors(rig, angles, space.targets),
                    seq.filled_frames, space.scale)
