"""Driving the rig from recorded hand tracking (pure numpy/scipy: no pxr).

::

    from usdhand import tracking
    seq = tracking.read("hand.json")              # WebXR/OpenXR poses, MediaPipe, CSV
    result = tracking.solve(rig, seq)             # result.angles: (F, 25) degrees
    tracking.write("out.json", tracking.joints_from_rig(rig, result.angles), "webxr-hand")
"""
from __future__ import annotations

from usdhand.tracking.filtering import is_regular, one_euro, resample, resample_angles
from usdhand.tracking.read import FORMATS, read
from usdhand.tracking.rigjoints import joints_from_rig
from usdhand.tracking.sequence import HandSequence
from usdhand.tracking.solve import Solution, solve
from usdhand.tracking.writers import write

__all__ = ["FORMATS", "HandSequence", "Solution", "is_regular", "joints_from_rig",
           "one_euro", "read", "resample", "resample_angles", "solve", "write"]
