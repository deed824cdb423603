"""Which hand a recording's joints are, from their geometry (for files that do not say).

The thumb sits in front of the palm: with ``radial`` from the little finger's knuckle to the
index finger's and ``finger`` from the wrist to the knuckles, the thumb's distal joints lie on
the side of ``radial x finger`` for a right hand (the rig's own test,
:func:`usdhand.rig.skeleton.hand_frame`). With orientations the wrist frame decides alone: its
X axis points away from the thumb for a right hand (WebXR's joint frames: -Y out of the palm,
-Z toward the fingers).
"""
from __future__ import annotations

import numpy as np

from usdhand.tracking.jointnames import RIG_NAMES
from usdhand.tracking.poses import quaternion_matrices


def _at(family: str, name: str) -> int:
    return RIG_NAMES[family].index(name)


def geometric_side(family: str, positions: np.ndarray,
                   orientations: np.ndarray | None = None) -> str:
    """``"left"``/``"right"``: the hand the joints (F, J, 3) are, by the median over frames."""
    p = {n: positions[:, _at(family, n)] for n in
         ("wrist", "index_mp", "middle_mp", "little_mp", "thumb_ip", "thumb_tip")}
    radial = p["index_mp"] - p["little_mp"]
    thumb = 0.5 * (p["thumb_ip"] + p["thumb_tip"]) - p["wrist"]
    if orientations is not None:
        x_axis = quaternion_matrices(orientations[:, _at(family, "wrist")])[:, :, 0]
        cue = -np.einsum("fi,fi->f", x_axis, radial)
    else:
        finger = p["middle_mp"] - p["wrist"]
        cue = np.einsum("fi,fi->f", np.cross(radial, finger), thumb)
    return "right" if np.median(cue) > 0 else "left"
