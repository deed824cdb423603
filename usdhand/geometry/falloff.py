"""Smooth fall-off functions shared by the rig's blends (palm border, creases, joint planes)."""
from __future__ import annotations

import numpy as np


def smoothstep(x: np.ndarray) -> np.ndarray:
    """The cubic ease 3x^2 - 2x^3 of x clamped to [0, 1]: 0 below 0, 1 above 1, C1."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)
