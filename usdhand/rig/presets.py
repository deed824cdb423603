"""Pose presets for ``usdhand animate``: joint-angle curves over a frame range.

Each preset starts at the rest pose on the first frame and reaches its target on the last
(``count`` and ``wave`` cycle). Angles are degrees from the rest pose; the rig clamps them to
its limits. The fist is a full fist (every finger MP >= 85, PIP >= 95, DIP >= 60 degrees, the
thumb folded over the fingers).
"""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import FINGERS
from usdhand.errors import UsdhandError
from usdhand.rig.skeleton import DOF_NAMES

FOUR = FINGERS[1:]


def _curl(mp: float, pip: float, dip: float, fingers=FOUR) -> dict[str, float]:
    out = {}
    for f in fingers:
        out.update({f"{f}_mp_flex": mp, f"{f}_pip_flex": pip, f"{f}_dip_flex": dip})
    return out


FIST = {**_curl(90.0, 100.0, 70.0), "ring_cmc_flex": 8.0, "little_cmc_flex": 15.0,
        "thumb_cmc_flex": 15.0, "thumb_cmc_abd": 25.0, "thumb_mp_flex": 40.0,
        "thumb_ip_flex": 60.0}
OPEN = {**_curl(-10.0, 0.0, 0.0), "index_mp_abd": 12.0, "middle_mp_abd": 0.0,
        "ring_mp_abd": 10.0, "little_mp_abd": 18.0, "thumb_cmc_abd": -10.0,
        "thumb_cmc_flex": -10.0}
GRASP = {**_curl(45.0, 55.0, 30.0), "thumb_cmc_flex": 10.0, "thumb_cmc_abd": 35.0,
         "thumb_mp_flex": 20.0, "thumb_ip_flex": 25.0}
POINT = {**_curl(90.0, 100.0, 70.0, FOUR[1:]), "index_mp_flex": 0.0, "index_pip_flex": 0.0,
         "index_dip_flex": 0.0, "thumb_cmc_flex": 20.0, "thumb_cmc_abd": 20.0,
         "thumb_mp_flex": 35.0, "thumb_ip_flex": 45.0}

PRESETS = ("open", "fist", "grasp", "point", "count", "wave")


def _vector(pose: dict[str, float]) -> np.ndarray:
    v = np.zeros(len(DOF_NAMES))
    for k, a in pose.items():
        v[DOF_NAMES.index(k)] = a
    return v


def _ease(s: np.ndarray) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(s, 0.0, 1.0))


def preset_angles(name: str, frames: int) -> np.ndarray:
    """(frames, 25) angles of preset ``name`` sampled on ``frames`` evenly spaced frames."""
    if name not in PRESETS:
        raise UsdhandError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    if frames < 2:
        raise UsdhandError("a preset needs at least 2 frames")
    s = np.linspace(0.0, 1.0, frames)
    if name in ("open", "fist", "grasp", "point"):
        target = _vector({"open": OPEN, "fist": FIST, "grasp": GRASP, "point": POINT}[name])
        return _ease(s)[:, None] * target[None]
    if name == "count":
        # fingers close one after another from the little finger, thumb last, then open
        out = np.zeros((frames, len(DOF_NAMES)))
        order = ("little", "ring", "middle", "index", "thumb")
        for i, f in enumerate(order):
            phase = np.sin(np.pi * np.clip(s * len(order) * 0.5 - i * 0.5, 0.0, 1.0)) ** 2
            if f == "thumb":
                pose = {"thumb_cmc_flex": 30.0, "thumb_cmc_abd": 20.0, "thumb_mp_flex": 45.0,
                        "thumb_ip_flex": 60.0}
            else:
                pose = _curl(90.0, 100.0, 70.0, (f,))
            out += phase[:, None] * _vector(pose)[None]
        return out
    # wave: open hand, wrist deviating back and forth twice, fingers rippling
    out = _ease(np.clip(s * 4.0, 0.0, 1.0))[:, None] * _vector(OPEN)[None]
    cyc = np.sin(2.0 * np.pi * 2.0 * s) * np.clip(s * 4.0, 0.0, 1.0)
    out[:, DOF_NAMES.index("wrist_dev")] += 25.0 * cyc
    for i, f in enumerate(FOUR):
        out[:, DOF_NAMES.index(f"{f}_mp_flex")] += 20.0 * (0.5 + 0.5 * np.sin(
            2.0 * np.pi * 2.0 * s - 0.6 * i)) * np.clip(s * 4.0, 0.0, 1.0)
    return out
