"""Reader of MediaPipe world landmarks JSON (``"format": "mediapipe-hand"``).

Each frame holds ``time``, ``hand_world_landmarks`` (21 objects with ``x``, ``y``, ``z`` in
metres, MediaPipe's landmark order) and an optional ``score``. A frame with fewer than 21
landmarks, or a score below the threshold the caller chooses, has no tracking. The file's
``handedness`` is MediaPipe's label; ``"mirrored": true`` says the label is that of a mirrored
image, i.e. the other hand.
"""
from __future__ import annotations

import numpy as np

from usdhand.errors import TrackingError
from usdhand.tracking.bounds import located, shown
from usdhand.tracking.fields import frame_list, frame_time, handedness, is_number
from usdhand.tracking.fill import assemble
from usdhand.tracking.jointnames import MEDIAPIPE_JOINTS
from usdhand.tracking.sequence import HandSequence

FORMAT = "mediapipe-hand"
SCORE_THRESHOLD = 0.5
"""Default score below which a frame counts as not tracked."""


def read_mediapipe(path: str, doc: dict, score_threshold: float = SCORE_THRESHOLD,
                   warn: bool = True) -> HandSequence:
    """The sequence in a parsed ``mediapipe-hand`` document read from ``path``."""
    mirrored = doc.get("mirrored", False)
    if type(mirrored) is not bool:
        raise TrackingError(f"{path}: 'mirrored' must be true or false, got {shown(mirrored)}")
    side = handedness(path, doc.get("handedness"), mirrored)
    frames = frame_list(path, doc)
    nf, nj = len(frames), len(MEDIAPIPE_JOINTS)
    times = np.empty(nf)
    pos = np.zeros((nf, nj, 3))
    tracked = np.zeros((nf, nj), dtype=bool)
    previous = None
    for f, frame in enumerate(frames):
        t = times[f] = previous = frame_time(path, f, frame, previous)
        marks = frame.get("hand_world_landmarks", [])
        if type(marks) is not list:
            raise TrackingError(f"{located(path, f, t)}: 'hand_world_landmarks' must be a "
                                f"list of landmarks, got {shown(marks)}")
        if len(marks) > nj:
            raise TrackingError(f"{located(path, f, t)}: {len(marks)} landmarks, more than "
                                f"MediaPipe's {nj}")
        score = frame.get("score", 1.0)
        if not is_number(score) or not np.isfinite(score):
            raise TrackingError(f"{located(path, f, t)}: 'score' must be a finite number, got "
                                f"{shown(score)}")
        for j, mark in enumerate(marks):
            if type(mark) is not dict or not all(is_number(mark.get(k)) for k in "xyz"):
                raise TrackingError(f"{located(path, f, t, str(j))}: a landmark must be an "
                                    f"object with numbers x, y, z, got {shown(mark)}")
            pos[f, j] = (mark["x"], mark["y"], mark["z"])
            if not np.isfinite(pos[f, j]).all():
                raise TrackingError(f"{located(path, f, t, str(j))}: position holds NaN or "
                                    f"infinity ({pos[f, j].tolist()})")
        if len(marks) == nj and score >= score_threshold:
            tracked[f] = True
    return assemble(path, "mediapipe", MEDIAPIPE_JOINTS, side, times, tracked, pos,
                    warn=warn)
