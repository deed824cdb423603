"""Colour modes of ``usdhand render --color``: each maps a rig to per-vertex colours.

A mode is one function ``(rig) -> (N, 3) colours in 0..1`` (``skin``, the plain material,
needs none): ``weights`` (the sweep weights, paper Fig. 7) and ``palm`` (the palm region and
the creases' depth); adding a view is one entry in :data:`COLOR_MODES`. A mode whose colours
follow the posed points returns a function ``(points (N, 3)) -> (N, 3) colours`` instead:
``volume`` (:class:`VolumeColors`, every bone's volume change against rest).
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from usdhand.errors import UsdhandError
from usdhand.geometry.measure import PartVolumes, welded_mesh
from usdhand.geometry.mesh import neighbour_average
from usdhand.rig.bones import BONES, sweep_vertex_bones, triangle_bones
from usdhand.rig.model import HandRig
from usdhand.usd.guides import weight_colors

PALM_COLOR = np.array([0.25, 0.50, 0.95])
CREASE_COLOR = np.array([0.90, 0.15, 0.10])
BASE_COLOR = np.array([0.80, 0.78, 0.76])
LOSS_COLOR = np.array([0.15, 0.35, 0.95])
GAIN_COLOR = np.array([0.95, 0.20, 0.10])
VOLUME_RANGE = 10.0
"""The volume change (%) at which ``--color volume`` saturates (blue loss, red gain)."""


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


def change_colors(change: np.ndarray) -> np.ndarray:
    """(N, 3) colours of volume changes in % (N,): grey at 0, towards blue for a loss and
    red for a gain, saturated at :data:`VOLUME_RANGE`."""
    k = np.clip(np.asarray(change, dtype=np.float64) / VOLUME_RANGE, -1.0, 1.0)[:, None]
    return np.where(k < 0, (1 + k) * BASE_COLOR - k * LOSS_COLOR,
                    (1 - k) * BASE_COLOR + k * GAIN_COLOR)


class VolumeColors:
    """``--color volume``: every vertex painted by its bone's volume change against rest (the
    quality report's per-bone figure: the bone's skin closed by caps over its borders,
    :class:`~usdhand.geometry.measure.PartVolumes`, the bones of
    :func:`~usdhand.rig.bones.sweep_vertex_bones`), blended over the bones' borders by a few
    neighbour averages so that a bone's colour does not end in a step."""

    BLEND = 2

    def __init__(self, rig: HandRig) -> None:
        import scipy.sparse as sp  # lazy: start-up time

        mesh = welded_mesh(rig.rest_points, rig.triangles)
        self.mesh = mesh
        bones = sweep_vertex_bones(rig)[mesh.representative]
        self.parts = PartVolumes(mesh.triangles, triangle_bones(bones, mesh.triangles),
                                 len(BONES))
        self.rest = self.parts(mesh.points(rig.rest_points))
        m = mesh.n_points
        average = neighbour_average(mesh.triangles, m)
        blend = sp.csr_matrix((np.ones(m), (np.arange(m), bones)), shape=(m, len(BONES)))
        for _ in range(self.BLEND):
            blend = average @ blend
        self.blend = sp.csr_matrix(blend)

    def change(self, points: np.ndarray) -> np.ndarray:
        """(N,) each input vertex's volume change in % at posed ``points`` (N, 3)."""
        volume = self.parts(self.mesh.points(np.asarray(points, dtype=np.float64)))
        bone = 100.0 * (volume / np.where(self.rest != 0, self.rest, 1.0) - 1.0)
        return (self.blend @ bone)[self.mesh.index]

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return change_colors(self.change(points))


COLOR_MODES: dict[str, Callable[[HandRig], object] | None] = {
    "skin": None,
    "weights": lambda rig: weight_colors(rig.weights),
    "palm": palm_colors,
    "volume": VolumeColors,
}
"""Known modes by name (None: the skin material, no rig data needed)."""


def vertex_colors(mode: str, rig_loader: Callable[[], HandRig]):
    """Colours of ``mode``: (N, 3), a function of the posed points (N, 3) giving them, or
    None for the skin (the rig is loaded only when the mode needs it)."""
    if mode not in COLOR_MODES:
        raise UsdhandError(f"--color {mode!r}: unknown; choose from {', '.join(COLOR_MODES)}")
    colors = COLOR_MODES[mode]
    return None if colors is None else colors(rig_loader())
