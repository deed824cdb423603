"""The hand's parts by name: the five digits and the 25 canonical joints (paper Fig. 2).

The bottom of the hand-specific layers: importers, the rig, the deformers and the USD files
all name joints and digits with these (no numpy beyond :func:`joint_parents`, no pxr).
"""
from __future__ import annotations

import numpy as np

FINGERS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")
"""The five digits, in sweep order (thumb first)."""

THUMB_JOINTS: tuple[str, ...] = ("cmc", "mp", "ip", "tip")
FINGER_JOINTS: tuple[str, ...] = ("cmc", "mp", "pip", "dip", "tip")


def chain(finger: str) -> tuple[str, ...]:
    """Canonical joint names of one digit, proximal to distal (wrist excluded)."""
    parts = THUMB_JOINTS if finger == "thumb" else FINGER_JOINTS
    return tuple(f"{finger}_{p}" for p in parts)


JOINT_NAMES: tuple[str, ...] = ("wrist",) + tuple(j for f in FINGERS for j in chain(f))
"""The 25 canonical joints (paper Fig. 2 plus the fingertip ends), parents before children."""


def joint_parents() -> np.ndarray:
    """Parent index of each canonical joint (-1 for the wrist)."""
    index = {n: i for i, n in enumerate(JOINT_NAMES)}
    parents = np.full(len(JOINT_NAMES), -1, dtype=np.int64)
    for f in FINGERS:
        prev = "wrist"
        for j in chain(f):
            parents[index[j]] = index[prev]
            prev = j
    return parents
