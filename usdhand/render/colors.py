"""Colour modes of ``usdhand render --color``: each maps a rig to per-vertex colours.

A mode is one function ``(rig) -> (N, 3) colours in 0..1`` (``skin``, the plain material,
needs none); adding a view (e.g. ``palm``: palm region and crease depth) is one entry in
:data:`COLOR_MODES`.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from usdhand.rig.model import HandRig
from usdhand.usd.guides import weight_colors

COLOR_MODES: dict[str, Callable[[HandRig], np.ndarray] | None] = {
    "skin": None,
    "weights": lambda rig: weight_colors(rig.weights),
}
"""Known modes by name (None: the skin material, no rig data needed)."""


def vertex_colors(mode: str, rig_loader: Callable[[], HandRig]) -> np.ndarray | None:
    """Colours of ``mode`` (the rig is loaded only when the mode needs it)."""
    if mode not in COLOR_MODES:
        raise ValueError(f"--color {mode!r}: unknown; choose from {', '.join(COLOR_MODES)}")
    colors = COLOR_MODES[mode]
    return None if colors is None else colors(rig_loader())
