"""Crease sources on disk: JSON crease files, painted masks, and the template to paint on.

The template and the masks are images of the palm surface's (u, v) square: u = 0 at the
left edge (radial, thumb side), u = 1 at the right (ulnar, little-finger side), v = 1 at the
top (finger bases), v = 0 at the bottom (wrist). Paint creases in white; everything the
template draws is coloured or dark, and only near-white pixels count as paint
(:data:`usdhand.rig.creases.PAINT_THRESHOLD`), so a user can paint straight onto it.
Images are read and written with OpenImageIO.
"""
from __future__ import annotations

import itertools
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from usdhand.errors import UsdhandError
from usdhand.fileio.outputs import file_kind
from usdhand.rig.creases import DEFAULT_MASK_DEPTH_MM, Crease, CreaseError, load_creases

JSON_SUFFIXES = (".json",)
TEMPLATE_SIZE = 1024
MAX_CREASE_FILE = 64 << 20
"""Largest crease file or mask read (64 MiB; a 4096 x 4096 16-bit RGBA PNG is ~30 MB)."""


def _regular(p: Path) -> Path:
    """``p`` once it is a regular file of at most :data:`MAX_CREASE_FILE` bytes (a FIFO or a
    device would block or never end; a file named on the command line, not confined)."""
    try:
        info = os.stat(p)
    except FileNotFoundError:
        raise CreaseError(f"{p}: no such file (crease file or mask)") from None
    except OSError as exc:
        raise CreaseError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(info.st_mode):
        raise CreaseError(f"{p} is {file_kind(info.st_mode)}, not a regular file")
    if info.st_size > MAX_CREASE_FILE:
        raise CreaseError(f"{p}: {info.st_size} bytes, more than the {MAX_CREASE_FILE} a "
                          "crease file or mask may have")
    return p


@dataclass
class CreaseSource:
    """What ``usdhand rig --creases`` read: curves (JSON) or a mask (image)."""

    curves: list[Crease]
    mask: np.ndarray | None
    mask_depth: float
    source: str


def read_mask(path: str | Path) -> np.ndarray:
    """A painted mask as (H, W) floats in [0, 1]: min(R, G, B) (or the single channel)."""
    import OpenImageIO as oiio  # lazy: start-up time

    p = _regular(Path(path))
    buf = oiio.ImageBuf(str(p))
    if buf.has_error:
        raise CreaseError(f"{p}: cannot read as an image ({buf.geterror().strip()})")
    px = np.asarray(buf.get_pixels(oiio.FLOAT))
    if px.ndim != 3 or px.shape[0] < 8 or px.shape[1] < 8:
        raise CreaseError(f"{p}: a crease mask must be an image of at least 8 x 8 pixels")
    channels = px[..., :3] if px.shape[2] >= 3 else px[..., :1]
    mask = channels.min(axis=2)
    if not np.all(np.isfinite(mask)):
        raise CreaseError(f"{p}: the mask holds NaN or infinite pixels")
    return np.clip(mask, 0.0, 1.0)


def load_crease_source(path: str | Path, meters_per_unit: float,
                       mask_depth_mm: float = DEFAULT_MASK_DEPTH_MM) -> CreaseSource:
    """A JSON crease file (by suffix) or a painted mask image of the (u, v) square."""
    p = _regular(Path(path))
    if p.suffix.lower() in JSON_SUFFIXES:
        try:
            return CreaseSource(load_creases(p, meters_per_unit), None, 0.0, str(p))
        except RecursionError:
            raise CreaseError(f"{p}: not valid JSON (nested too deeply)") from None
    if not (np.isfinite(mask_depth_mm) and 0 < mask_depth_mm <= 20):
        raise CreaseError(f"--crease-depth {mask_depth_mm}: must be in (0, 20] millimetres")
    return CreaseSource([], read_mask(p), mask_depth_mm * 1e-3 / meters_per_unit, str(p))


def _pixel(uv: np.ndarray, size: int) -> np.ndarray:
    return np.stack([uv[..., 0] * size, (1.0 - uv[..., 1]) * size], axis=-1)


def template_image(rig, size: int = TEMPLATE_SIZE) -> np.ndarray:
    """(size, size, 3) float image: palm vertices (blue, brighter where the palm result is
    fully used), the interpolation points (fixed green, changeable red), the finger bases,
    the existing creases (orange) and labels."""
    import OpenImageIO as oiio  # lazy: start-up time

    palm = rig.palm
    if palm is None:
        raise UsdhandError("this rig has no palm surface; re-rig it with this usdhand")
    buf = oiio.ImageBuf(oiio.ImageSpec(size, size, 3, oiio.FLOAT))
    algo = oiio.ImageBufAlgo
    for (x, y), b in zip(_pixel(palm.uv, size), palm.blend):
        algo.render_box(buf, int(x) - 1, int(y) - 1, int(x) + 1, int(y) + 1,
                        [0.05, 0.1, 0.2 + 0.5 * float(b)], True)
    if rig.creases is not None:
        for c in rig.creases.curves:
            pts = _pixel(c.points, size)
            for a, b in itertools.pairwise(pts):
                algo.render_line(buf, int(a[0]), int(a[1]), int(b[0]), int(b[1]), [1, .5, 0])
    rows, cols = palm.grid_shape
    changeable = {int(i) for i in palm.changeable}
    s = palm.surface
    for r in range(rows):
        for c in range(cols):
            x, y = _pixel(np.array([s.u_params[c], s.v_params[r]]), size)
            colour = [0.9, 0.1, 0.1] if r * cols + c in changeable else [0.1, 0.8, 0.1]
            algo.render_box(buf, int(x) - 6, int(y) - 6, int(x) + 6, int(y) + 6, colour, True)
    font = max(12, size // 40)
    for c, name in zip(range(1, cols - 1), ("index", "middle", "ring", "little")):
        x = int(s.u_params[c] * size)
        algo.render_text(buf, max(2, x - 2 * font), font + 4, name, font, "", [1, 1, 0])
    algo.render_text(buf, 8, size // 2, "radial (thumb)", font, "", [1, 1, 0])
    algo.render_text(buf, size - 9 * font, size // 2, "ulnar", font, "", [1, 1, 0])
    algo.render_text(buf, size // 2 - 2 * font, size - 8, "wrist", font, "", [1, 1, 0])
    return np.asarray(buf.get_pixels(oiio.FLOAT)).reshape(size, size, 3)
