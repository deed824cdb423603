"""One tracked frame as the rig's 25 rest joints (``usdhand rig MESH --joints FILE``): the
skeleton of a hand mesh that has none.

WebXR and OpenXR joints are the rig's joints (OpenXR's ``palm`` is dropped). MediaPipe has no
finger metacarpal bases; each is placed on the line from the wrist to its knuckle at
:data:`CMC_FRACTION` of the way, where a hand's carpometacarpal joints sit.
"""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import FINGERS, JOINT_NAMES
from usdhand.errors import TrackingError
from usdhand.tracking.jointnames import RIG_NAMES
from usdhand.tracking.sequence import HandSequence

CMC_FRACTION = 0.3
"""Where a finger's CMC joint sits on the way from the wrist to its MP joint (MediaPipe
landmarks have none): about a third of the way on the sample hand and on a real WebXR hand."""


def rest_joints(seq: HandSequence) -> np.ndarray:
    """(25, 3) positions of :data:`~usdhand.anatomy.JOINT_NAMES` (metres, the recording's
    space) from the one frame of ``seq``; every joint must be tracked in it."""
    where = seq.source or "hand sequence"
    if seq.n_frames != 1:
        raise TrackingError(f"{where}: holds {seq.n_frames} frames; the rest joints of a mesh "
                            "are one frame (the mesh's rest pose)")
    untracked = [n for n, ok in zip(seq.joints, seq.tracked[0]) if not ok]
    if untracked:
        raise TrackingError(f"{where}: frame 0 (time {seq.times[0]:g} s): joint {untracked[0]}: "
                            "not tracked; the rest joints must all be given")
    out = np.full((len(JOINT_NAMES), 3), np.nan)
    for k, name in enumerate(RIG_NAMES[seq.family]):
        if name is not None:
            out[JOINT_NAMES.index(name)] = seq.positions[0, k]
    wrist = out[JOINT_NAMES.index("wrist")]
    for f in FINGERS[1:]:
        cmc = JOINT_NAMES.index(f"{f}_cmc")
        if np.isnan(out[cmc]).any():
            out[cmc] = wrist + CMC_FRACTION * (out[JOINT_NAMES.index(f"{f}_mp")] - wrist)
    return out
