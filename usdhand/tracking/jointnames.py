"""The joints of the three tracking families, in each family's own order, and the OpenXR
spellings of the WebXR names.

WebXR's ``XRHand`` has 25 joints; OpenXR's ``XR_EXT_hand_tracking`` the same 25 preceded by
``palm`` (its enum order). Both are named here with the WebXR spelling (``palm`` for the
26th); :func:`canonical_name` maps ``XR_HAND_JOINT_INDEX_PROXIMAL_EXT``, ``index_proximal``
and ``little`` for ``pinky`` onto it. MediaPipe's 21 hand landmarks are named by their index
``"0"``-``"20"``.
"""
from __future__ import annotations

from usdhand.anatomy import FINGERS, JOINT_NAMES, chain

FAMILIES: tuple[str, ...] = ("webxr", "openxr", "mediapipe")

_PARTS = ("metacarpal", "phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip")
WEBXR_JOINTS: tuple[str, ...] = (
    "wrist", "thumb-metacarpal", "thumb-phalanx-proximal", "thumb-phalanx-distal", "thumb-tip",
    *(f"{f}-finger-{p}" if f != "pinky" else f"pinky-finger-{p}"
      for f in ("index", "middle", "ring", "pinky") for p in _PARTS),
)
"""WebXR's 25 joints in ``XRHand`` order."""
OPENXR_JOINTS: tuple[str, ...] = ("palm", *WEBXR_JOINTS)
"""OpenXR's 26 joints in ``XrHandJointEXT`` order, with the WebXR spelling."""
MEDIAPIPE_JOINTS: tuple[str, ...] = tuple(str(i) for i in range(21))
"""MediaPipe's 21 hand landmarks by index: 0 wrist, 1-4 thumb CMC/MCP/IP/tip, then MCP, PIP,
DIP, tip of index (5-8), middle (9-12), ring (13-16) and pinky (17-20)."""

FAMILY_JOINTS: dict[str, tuple[str, ...]] = {
    "webxr": WEBXR_JOINTS, "openxr": OPENXR_JOINTS, "mediapipe": MEDIAPIPE_JOINTS}

_FINGER = {"thumb": "thumb", "index": "index-finger", "middle": "middle-finger",
           "ring": "ring-finger", "pinky": "pinky-finger", "little": "pinky-finger"}
_PART = {"metacarpal": "metacarpal", "proximal": "phalanx-proximal",
         "intermediate": "phalanx-intermediate", "distal": "phalanx-distal", "tip": "tip"}
_THUMB_PART = {"metacarpal": "metacarpal", "proximal": "phalanx-proximal",
               "distal": "phalanx-distal", "tip": "tip"}


def canonical_name(name: str) -> str | None:
    """The WebXR spelling (or ``palm``) of a WebXR/OpenXR joint name, None when it names no
    joint: ``XR_HAND_JOINT_LITTLE_TIP_EXT``, ``little_tip``, ``pinky-finger-tip`` all give
    ``pinky-finger-tip``."""
    if not isinstance(name, str) or len(name) > 64:
        return None
    s = name.strip().lower().replace("-", "_")
    if s.startswith("xr_hand_joint_"):
        s = s[len("xr_hand_joint_"):]
        if s.endswith("_ext"):
            s = s[:-len("_ext")]
    if s in ("wrist", "palm"):
        return s
    words = [w for w in s.split("_") if w not in ("finger", "phalanx")]
    if len(words) != 2 or words[0] not in _FINGER:
        return None
    parts = _THUMB_PART if words[0] == "thumb" else _PART
    if words[1] not in parts:
        return None
    return f"{_FINGER[words[0]]}-{parts[words[1]]}"


def is_openxr_spelling(name: str) -> bool:
    """True for a name spelled the OpenXR way (``XR_HAND_JOINT_..._EXT``, ``index_proximal``,
    ``little``) or ``palm``: what tells an OpenXR CSV from a WebXR one."""
    canon = canonical_name(name)
    return canon is not None and (canon == "palm" or "_" in name)


def _rig_names() -> dict[str, tuple[str | None, ...]]:
    webxr = JOINT_NAMES  # XRHand's order is the rig's: wrist, then each digit base to tip
    mediapipe = ("wrist", *chain("thumb"), *(j for f in FINGERS[1:] for j in chain(f)[1:]))
    return {"webxr": webxr, "openxr": (None, *webxr), "mediapipe": mediapipe}


RIG_NAMES: dict[str, tuple[str | None, ...]] = _rig_names()
"""For each family, the rig joint (:data:`usdhand.anatomy.JOINT_NAMES`) each of its joints
is, in the family's order; None for OpenXR's ``palm``, which is no rig joint. MediaPipe has
no finger metacarpal bases (the rig's ``index_cmc`` ...)."""
