"""Colour modes of ``usdhand render --color``: each maps a rig to per-vertex colours.

A mode is one function ``(rig) -> (N, 3) colours in 0..1`` (``skin``, the plain material,
needs none): ``weights`` (the sweep weights, paper Fig. 7) and ``palm`` (the palm region and
the creases' depth); adding a view is one entry in :data:`COLOR_MODES`.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from usdhand.errors import UsdhandError
from usdhand.rig.model import HandRig
from usdhand.usd.guides import weight_colors

PALM_COLOR = np.array([0.25, 0.50, 0.95])
CREASE_COLOR = np.array([0.90, 0.15, 0.10])
BASE_COLOR = np.array([0.80, 0.78, 0.76])


def palm_colors(rig: HandRig) -> np.ndarray:
    """Per-vertex colours (N, 3): grey off the palm, blue by the palm blend (how much the palm
    surface drives a vertex), red by the crease's maximum depth (eq. 4's MAX_WRK_DEPTH)."""
    out = np.tile(BASE_COLOR, (rig.n_points, 1))
    if rig.palm is None:
        return out
    b = rig.palm.blend[:, None]
    out[rig.palm.vertices] = (1 - b) * BASE_COLOR + b * PALM_COLOR
    if rig.creases is not None and rig.creases.vertex_depth.max(initial=0) > 0:
        k = (rig.creases.vertex_depth / rig.creases.vertex_depth.max())[:, None]
        out[rig.palm.vertices] = (1 - k) * out[rig.palm.vertices] + k * CREASE_COLOR
    return out


COLOR_MODES: dict[str, Callable[[HandRig], np.ndarray] | None] = {
    "skin": None,
    "weights": lambda rig: weight_colors(rig.weights),
    "palm": palm_colors,
}
"""Known modes by name (None: the skin material, no rig data needed)."""


def vertex_colors(mode: str, rig_loader: Callable[[], HandRig]) -> np.ndarray | None:
    """Colours of ``mode`` (the rig is loaded only when the mode needs it)."""
    if mode not in COLOR_MODES:
        raise UsdhandError(f"--color {mode!r}: unknown; choose from {', '.join(COLOR_MODES)}")
    colors = COLOR_MODES[mode]
    return None if colors is None else colors(rig_loader())
