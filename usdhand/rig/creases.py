"""Palm creases (paper section 4): curves in the palm's (u, v) domain and their binding.

A crease is a polyline in the (u, v) square of the palm surface (u: radial -> ulnar, v: wrist
-> finger bases) with a half-width ``width`` (in (u, v) units) and a maximum depth. A palm
vertex at distance delta from the polyline gets the profile p = smoothstep(1 - delta / width)
(1 on the curve, 0 at and beyond the width, smooth in between), and its crease depth bound at
rig time is max over creases of depth * p, times the palm blend (creases fade with the palm at
its border). A painted mask gives the same profile from the distance to the stroke's edge.

Per frame, eq. (4):

    WrkDepth(V_i) = MAX_WRK_DEPTH_i * sum_k (Ang(k_MP) / MAX_ANG_k_MP) * Wgt(V_i, S_k)

with k over the thumb and the four fingers, Ang the MP flexion (clamped to [0, max]) and Wgt
the vertex's sweep weight; the crease stage pushes the vertex that far into the palm along
the surface normal.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from usdhand.anatomy import FINGERS
from usdhand.errors import UsdhandError
from usdhand.geometry.falloff import smoothstep

MP_DOFS: tuple[str, ...] = tuple(f"{f}_mp_flex" for f in FINGERS)
"""The MP flexion DOFs of eq. (4), in sweep order (thumb, index, middle, ring, little)."""
PAINT_THRESHOLD = 0.5
"""Mask pixels count as paint where min(R, G, B) exceeds this: white strokes are paint; the
template's own drawings are coloured or dark and are ignored."""
DEFAULT_MASK_DEPTH_MM = 1.5
"""Maximum depth of a crease read from a mask (a mask carries no depth of its own)."""


class CreaseError(UsdhandError):
    """A crease file or mask that cannot be used."""


@dataclass
class Crease:
    """One crease curve: ``points`` (k, 2) in (u, v), half-width in (u, v), depth in scene
    units."""

    name: str
    points: np.ndarray
    width: float
    depth: float


@dataclass
class CreaseRig:
    """Creases bound to the palm vertices: the curves (for guides and templates), each palm
    vertex's maximum working depth ``vertex_depth`` (n_palm,), and the MP maxima of eq. (4)
    ``mp_max`` (5,) in degrees, in sweep order."""

    curves: list[Crease]
    vertex_depth: np.ndarray
    mp_max: np.ndarray
    source: str = ""


def polyline_distance(uv: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance (n,) from each (u, v) to a polyline (k, 2)."""
    if len(points) == 1:
        return np.linalg.norm(uv - points[0], axis=1)
    a, b = points[:-1], points[1:]
    ab = b - a
    s = np.einsum("nsc,sc->ns", uv[:, None] - a[None], ab) / np.einsum("sc,sc->s", ab, ab)
    closest = a[None] + np.clip(s, 0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(uv[:, None] - closest, axis=2).min(axis=1)


def crease_profile(uv: np.ndarray, crease: Crease) -> np.ndarray:
    """p = smoothstep(1 - delta / width) of every (u, v) for one crease (n,)."""
    return smoothstep(1.0 - polyline_distance(uv, crease.points) / crease.width)


def load_creases(path: str | Path, meters_per_unit: float) -> list[Crease]:
    """Read a crease file: ``{"creases": [{"name", "points": [[u, v], ...], "width",
    "depth_mm"}]}``; depths in millimetres become scene units."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as e:
        raise CreaseError(f"{p}: cannot read crease file ({e.strerror or e})") from None
    except json.JSONDecodeError as e:
        raise CreaseError(f"{p}: not valid JSON (line {e.lineno}: {e.msg})") from None
    items = data.get("creases") if isinstance(data, dict) else None
    if not isinstance(items, list) or not items:
        raise CreaseError(f"{p}: expected an object with a non-empty \"creases\" list")
    out = []
    for i, c in enumerate(items):
        where = f"{p}: creases[{i}]"
        try:
            pts = np.array(c["points"], dtype=np.float64)
            width, depth = float(c["width"]), float(c["depth_mm"])
            name = str(c.get("name", f"crease{i}"))
        except (KeyError, TypeError, ValueError) as e:
            raise CreaseError(f"{where}: needs \"points\" [[u, v], ...], \"width\" and "
                              f"\"depth_mm\" ({e})") from None
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 1:
            raise CreaseError(f"{where}: \"points\" must be a list of [u, v] pairs")
        if not np.all(np.isfinite(pts)) or pts.min() < 0 or pts.max() > 1:
            raise CreaseError(f"{where}: (u, v) points must be finite and inside [0, 1]")
        if not (np.isfinite(width) and 0 < width <= 0.5):
            raise CreaseError(f"{where}: \"width\" must be in (0, 0.5] (a (u, v) distance)")
        if not (np.isfinite(depth) and 0 <= depth <= 20):
            raise CreaseError(f"{where}: \"depth_mm\" must be in [0, 20] millimetres")
        out.append(Crease(name, pts, width, depth * 1e-3 / meters_per_unit))
    return out


def mask_profile(mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Profile (n,) of a painted mask (H, W) in [0, 1] (row 0 at v = 1) at each (u, v).

    Each painted stroke gets p = paint * smoothstep(e / e_max), e the distance of a pixel to
    the stroke's edge and e_max its largest value in that stroke (the half-width), so a stroke
    painted around a polyline gives the polyline's profile; sampled bilinearly.
    """
    from scipy import ndimage  # lazy: start-up time (loading a rig needs no ndimage)

    paint = np.clip((mask - PAINT_THRESHOLD) / (1.0 - PAINT_THRESHOLD), 0.0, 1.0)
    inside = paint > 0
    edge = ndimage.distance_transform_edt(inside)
    labels, n = ndimage.label(inside)
    if n == 0:
        return np.zeros(len(uv))
    e_max = np.asarray(ndimage.maximum(edge, labels, index=np.arange(1, n + 1)))
    scale = np.concatenate([[1.0], e_max])[labels]
    field = np.where(inside, paint * smoothstep(edge / scale), 0.0)
    h, w = mask.shape
    rows = (1.0 - uv[:, 1]) * h - 0.5
    cols = uv[:, 0] * w - 0.5
    return ndimage.map_coordinates(field, [rows, cols], order=1, mode="nearest")


def bind_creases(curves: list[Crease], uv: np.ndarray, blend: np.ndarray,
                 mp_max: np.ndarray, source: str = "",
                 mask: np.ndarray | None = None, mask_depth: float = 0.0) -> CreaseRig:
    """Each palm vertex's maximum working depth: max over creases of depth * profile, times
    the palm blend; ``mask`` (with ``mask_depth`` in scene units) adds a painted crease."""
    depth = np.zeros(len(uv))
    for c in curves:
        depth = np.maximum(depth, c.depth * crease_profile(uv, c))
    if mask is not None:
        depth = np.maximum(depth, mask_depth * mask_profile(mask, uv))
    return CreaseRig(curves, depth * blend, np.asarray(mp_max, dtype=np.float64), source)


def working_depth(vertex_depth: np.ndarray, weights: np.ndarray, mp_angles: np.ndarray,
                  mp_max: np.ndarray) -> np.ndarray:
    """Eq. (4) for a batch: (F, n) depths from MP angles (F, 5), sweep weights (n, 5)."""
    ratio = np.clip(mp_angles / np.where(mp_max > 0, mp_max, 1.0), 0.0, 1.0)
    ratio = np.where(mp_max > 0, ratio, 0.0)
    return vertex_depth[None, :] * (ratio @ weights.T)
