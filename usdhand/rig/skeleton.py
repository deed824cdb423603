"""The hand's frame, palm side, joint axes, DOFs and limits, derived from rest geometry.

Paper section 2.1 uses a simplified skeleton (CMC, MP, IP/PIP/DIP). Nothing here depends on
the input's joint orientations: axes come from the joint positions alone, so a left hand is
simply the mirror image of a right one and positive flex closes the hand on either side.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from usdhand.anatomy import FINGERS, JOINT_NAMES, chain, joint_parents
from usdhand.errors import UsdhandError

JOINT_INDEX = {n: i for i, n in enumerate(JOINT_NAMES)}

DOF_NAMES: tuple[str, ...] = (
    "thumb_cmc_flex", "thumb_cmc_abd", "thumb_cmc_rot", "thumb_mp_flex", "thumb_ip_flex",
    *(f"{f}_{d}" for f in FINGERS[1:] for d in ("mp_flex", "mp_abd", "pip_flex", "dip_flex")),
    "ring_cmc_flex", "little_cmc_flex", "wrist_flex", "wrist_dev",
)
"""The fixed pose interface (`hand:pose:dofs`, docs/usd-schema.md). Each name is a joint and a
kind: ``flex`` (flexion), ``abd`` (abduction; wrist: deviation) or ``rot`` (the axial rotation
of the joint's bone about its own long axis: only the thumb's CMC, opposition)."""

# Anatomical ranges in degrees from a straight hand (flexion positive), after the usual
# clinical tables (AAOS); the rig's limits are these minus the rest pose's own flexion. The
# thumb metacarpal's axial rotation: -10 (supination) to 45 (pronation, opposition) degrees.
ANATOMICAL_LIMITS: dict[str, tuple[float, float]] = {
    "thumb_cmc_flex": (-20.0, 50.0), "thumb_cmc_abd": (-20.0, 60.0),
    "thumb_cmc_rot": (-10.0, 45.0),
    "thumb_mp_flex": (-10.0, 65.0), "thumb_ip_flex": (-15.0, 85.0),
    "mp_flex": (-30.0, 100.0), "mp_abd": (-20.0, 20.0),
    "pip_flex": (-5.0, 115.0), "dip_flex": (-10.0, 90.0),
    "ring_cmc_flex": (0.0, 15.0), "little_cmc_flex": (0.0, 25.0),
    "wrist_flex": (-70.0, 80.0), "wrist_dev": (-20.0, 35.0),
}


DOF_KINDS: tuple[str, ...] = ("flex", "abd", "rot")
"""The kinds of DOF, in the order a joint's local rotation applies them right to left
(:func:`usdhand.geometry.kinematics.local_rotations`)."""


def dof_joint(dof: str) -> tuple[str, str]:
    """Split a DOF name into its joint and kind: ``index_mp_abd`` -> (``index_mp``, ``abd``);
    ``wrist_dev`` is the wrist's ``abd``."""
    joint, kind = dof.rsplit("_", 1)
    return joint, (kind if kind in ("flex", "rot") else "abd")


@dataclass
class HandFrame:
    """The hand's rest frame: wrist origin, finger direction, radial (thumb-ward) direction,
    palm normal (pointing out of the palm), handedness, and two size measures."""

    origin: np.ndarray
    finger_dir: np.ndarray
    radial: np.ndarray
    palm_normal: np.ndarray
    side: str
    length: float
    palm_width: float

    @property
    def matrix(self) -> np.ndarray:
        """Columns: radial, finger direction, palm normal (a rotation for right hands only)."""
        return np.stack([self.radial, self.finger_dir, self.palm_normal], axis=1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def hand_frame(joints: np.ndarray, declared_side: str | None = None) -> HandFrame:
    """Derive the hand frame and palm side from rest joint positions.

    The palm side is where the thumb sits: the thumb's IP and tip lie in front of the plane of
    the wrist and the finger MPs. Handedness follows from the palm normal's orientation
    relative to (radial, finger direction): n = radial x finger for a right hand.
    """
    j = {n: joints[i] for i, n in enumerate(JOINT_NAMES)}
    wrist = j["wrist"]
    mps = np.array([j[f"{f}_mp"] for f in FINGERS[1:]])
    finger_dir = _unit(mps.mean(axis=0) - wrist)
    radial = mps[0] - mps[-1]
    radial = _unit(radial - radial.dot(finger_dir) * finger_dir)
    n_right = np.cross(radial, finger_dir)
    thumb = 0.5 * (j["thumb_ip"] + j["thumb_tip"]) - wrist
    length = float(np.linalg.norm(j["middle_tip"] - wrist))
    cue = float(thumb.dot(n_right))
    if abs(cue) < 0.01 * length:
        raise UsdhandError("cannot tell the palm side: the thumb lies in the plane of the palm")
    side = "right" if cue > 0 else "left"
    if declared_side and declared_side != side:
        warnings.warn(f"input says {declared_side} hand but its geometry is a {side} hand; "
                      f"using the geometry", stacklevel=2)
    palm_width = float(np.linalg.norm(mps[0] - mps[-1]))
    return HandFrame(wrist.copy(), finger_dir, radial, n_right if side == "right" else -n_right,
                     side, length, palm_width)


def _child(name: str) -> str | None:
    for f in FINGERS:
        c = chain(f)
        if name in c:
            i = c.index(name)
            return c[i + 1] if i + 1 < len(c) else None
    return None


@dataclass
class JointAxes:
    """Per-joint rest axes: flexion axis, abduction axis, the palm-side direction of the
    bone (where flexion moves it), the rest flexion, and the axial rotation axis
    (:func:`twist_axes`, derived, not stored). Zero rows where a joint has no such DOF."""

    flex: np.ndarray
    abd: np.ndarray
    palm_side: np.ndarray
    rest_flex_deg: np.ndarray
    twist: np.ndarray


TWIST_JOINTS: tuple[str, ...] = ("thumb_cmc",)
"""The joints with an axial rotation DOF (``rot``)."""


def twist_axes(joints: np.ndarray, palm_side: np.ndarray, palm_normal: np.ndarray
               ) -> np.ndarray:
    """(J, 3) the axial rotation axis of each joint of :data:`TWIST_JOINTS`, zero elsewhere.

    The axis is the bone's own long axis (the joint to its child, at rest), signed so that a
    positive rotation turns the pad of the digit (the palm side of its next joint) against the
    palm normal, toward the palm and the fingers (the thumb lies in front of the palm):
    opposition of the thumb, on a right and a left hand alike (the sign follows the geometry,
    not the handedness).
    """
    out = np.zeros((len(JOINT_NAMES), 3))
    for name in TWIST_JOINTS:
        i, c = JOINT_INDEX[name], JOINT_INDEX[_child(name)]
        b = _unit(joints[c] - joints[i])
        turn = np.cross(b, palm_side[c]).dot(palm_normal)  # + when +b turns the pad outward
        out[i] = -b if turn > 0 else b
    return out


def joint_axes(joints: np.ndarray, frame: HandFrame) -> JointAxes:
    """Flexion/abduction axes from geometry, signed so that positive flex closes the hand.

    For a bone b flexing toward direction d, the axis is a = b x d (rotating b by +angle about
    a moves it toward d). Fingers flex toward the palm normal; the thumb's CMC flexes across
    the palm toward the little finger and abducts out of the palm, its MP/IP flex toward a
    point in front of the palm centre (opposition). Positive finger abduction spreads away
    from the middle finger (the middle finger itself abducts radially); positive wrist
    deviation is ulnar.
    """
    nj = len(JOINT_NAMES)
    flex, abd, side_dir = np.zeros((nj, 3)), np.zeros((nj, 3)), np.zeros((nj, 3))
    rest = np.zeros(nj)
    pos = {n: joints[i] for i, n in enumerate(JOINT_NAMES)}
    n, radial, fd = frame.palm_normal, frame.radial, frame.finger_dir
    mps = [pos[f"{f}_mp"] for f in FINGERS[1:]]
    target = np.mean([pos["wrist"], *mps], axis=0) + 0.35 * frame.palm_width * n
    parents = joint_parents()

    def set_joint(name: str, d: np.ndarray) -> None:
        i = JOINT_INDEX[name]
        child = _child(name)
        b = _unit(pos[child] - pos[name])
        d = _unit(d - d.dot(b) * b)
        flex[i] = _unit(np.cross(b, d))
        side_dir[i] = d
        # rest flexion: signed angle from the incoming bone to this bone about the flex axis
        parent = JOINT_NAMES[parents[i]]
        b_in = _unit(pos[name] - pos[parent])
        b_in_p = _unit(b_in - b_in.dot(flex[i]) * flex[i])
        rest[i] = np.degrees(np.arctan2(np.cross(b_in_p, b).dot(flex[i]), b_in_p.dot(b)))

    for f in FINGERS[1:]:
        for jn in ("cmc", "mp", "pip", "dip"):
            set_joint(f"{f}_{jn}", n)
        i = JOINT_INDEX[f"{f}_mp"]
        b = _unit(pos[f"{f}_pip"] - pos[f"{f}_mp"])
        a = _unit(n - n.dot(flex[i]) * flex[i])
        away = radial if f in ("index", "middle") else -radial
        abd[i] = a if np.cross(a, b).dot(away) > 0 else -a
        rest[JOINT_INDEX[f"{f}_cmc"]] = 0.0
    # thumb: CMC flexes toward the little finger, abducts out of the palm (toward n)
    i = JOINT_INDEX["thumb_cmc"]
    set_joint("thumb_cmc", -radial)
    b = _unit(pos["thumb_mp"] - pos["thumb_cmc"])
    a = _unit(np.cross(flex[i], b))
    abd[i] = a if np.cross(a, b).dot(n) > 0 else -a
    rest[i] = 0.0
    for jn in ("thumb_mp", "thumb_ip"):
        set_joint(jn, target - pos[jn])
    for name in (f"{f}_tip" for f in FINGERS):
        side_dir[JOINT_INDEX[name]] = side_dir[parents[JOINT_INDEX[name]]]
    # wrist: flexes the whole hand toward the palm, deviates toward the little finger
    w = JOINT_INDEX["wrist"]
    flex[w] = _unit(np.cross(fd, n))
    abd[w] = n if np.cross(n, fd).dot(-radial) > 0 else -n
    side_dir[w] = n
    return JointAxes(flex, abd, side_dir, rest, twist_axes(joints, side_dir, n))


@dataclass
class DofTable:
    """The rig's degrees of freedom: names, joint index, kind (:data:`DOF_KINDS`), and limits
    in degrees."""

    names: tuple[str, ...]
    joints: np.ndarray
    kinds: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def index(self, name: str) -> int:
        return self.names.index(name)

    @property
    def is_flex(self) -> np.ndarray:
        return self.kinds == "flex"

    def of_kind(self, kind: str) -> np.ndarray:
        """(D,) bool: the DOFs of ``kind``."""
        return self.kinds == kind


def default_limits(dof: str, rest_flex_deg: np.ndarray) -> tuple[float, float]:
    """A DOF's limits: its anatomical range shifted by the rest pose's own flexion, always
    containing 0 (the rest pose is always reachable)."""
    joint, kind = dof_joint(dof)
    key = dof if dof in ANATOMICAL_LIMITS else dof.split("_", 1)[1]
    lo, hi = ANATOMICAL_LIMITS[key]
    shift = rest_flex_deg[JOINT_INDEX[joint]] if kind == "flex" else 0.0
    return min(lo - shift, 0.0), max(hi - shift, 0.0)


def dof_table(axes: JointAxes, stored: dict[str, tuple[float, float]] | None = None
              ) -> DofTable:
    """The table of :data:`DOF_NAMES`: the ``stored`` limits where given ({name: (lower,
    upper)}, a rig's own), else :func:`default_limits` (a rig stored before a DOF was added
    gets it with its anatomical range)."""
    stored = stored or {}
    joints, kinds, lower, upper = [], [], [], []
    for dof in DOF_NAMES:
        joint, kind = dof_joint(dof)
        lo, hi = stored[dof] if dof in stored else default_limits(dof, axes.rest_flex_deg)
        joints.append(JOINT_INDEX[joint])
        kinds.append(kind)
        lower.append(lo)
        upper.append(hi)
    return DofTable(DOF_NAMES, np.array(joints), np.array(kinds), np.array(lower),
                    np.array(upper))
