"""Writing rendered images with OpenImageIO, and the labelled contact sheet.

PNG holds the display-referred 8-bit pixels the renderer produced; EXR holds the same pixels
converted to scene-linear half floats (OpenImageIO's sRGB -> linear transform), as
compositing tools expect. Every file is written atomically.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from usdhand.errors import UsdhandError
from usdhand.fileio.atomic import write_atomically

FORMATS = ("png", "exr")
IMAGE_EXTENSIONS = (".png", ".exr", ".tif", ".tiff", ".jpg", ".jpeg", ".hdr", ".tga", ".bmp")
SHEET_CELL = 256
"""Largest cell width of a contact sheet (bigger frames are downsized)."""
LABEL_BAND = 22
"""Pixels under each cell for its label."""
PNG_COMPRESSION = 1
"""zlib level for PNG: level 1 writes faster than the default 6 for slightly larger files
(docs/performance.md)."""
PNG_FILTER_SUB = 0x10
"""libpng's SUB row filter, the one PNG filter tried (libpng's default tries all five per row):
faster for slightly larger files (docs/performance.md)."""


def _buffer(rgb: np.ndarray, fmt: str) -> oiio.ImageBuf:
    buf = oiio.ImageBuf(np.ascontiguousarray(rgb))
    if fmt == "exr":
        buf = oiio.ImageBufAlgo.colorconvert(buf, "sRGB", "linear")
        if buf.has_error:
            raise OSError(f"OpenImageIO: sRGB -> linear failed: {buf.geterror()}")
    return buf


def _write_png(tmp: str, rgb: np.ndarray) -> bool:
    """Write uint8 pixels straight through an ImageOutput (no ImageBuf copy)."""
    h, w = rgb.shape[:2]
    spec = oiio.ImageSpec(w, h, rgb.shape[2] if rgb.ndim == 3 else 1, oiio.UINT8)
    spec.attribute("png:compressionLevel", PNG_COMPRESSION)
    spec.attribute("png:filter", PNG_FILTER_SUB)
    out = oiio.ImageOutput.create(tmp)
    if out is None:
        return False
    try:
        return bool(out.open(tmp, spec) and out.write_image(rgb))
    finally:
        out.close()


def write_image(path: str | Path, rgb: np.ndarray, fmt: str | None = None) -> Path:
    """Write an (H, W, 3) uint8 image as PNG or EXR (by ``fmt`` or the path's extension)."""
    path = Path(path)
    fmt = (fmt or path.suffix.lstrip(".")).lower()
    if fmt not in FORMATS:
        raise UsdhandError(f"{path}: image format {fmt!r} not supported; use one of {FORMATS}")
    if fmt == "png" and rgb.dtype == np.uint8:
        pixels = np.ascontiguousarray(rgb)

        def write(tmp: str) -> None:
            if not _write_png(tmp, pixels):
                raise OSError(f"{path}: could not write the image ({oiio.geterror()})")
    else:
        buf = _buffer(rgb, fmt)
        if fmt == "png":
            buf.specmod().attribute("png:compressionLevel", PNG_COMPRESSION)

        def write(tmp: str) -> None:
            if not buf.write(tmp, oiio.HALF if fmt == "exr" else oiio.UINT8):
                raise OSError(f"{path}: could not write the image ({buf.geterror()})")

    write_atomically(path, write)
    return path


def read_image(path: str | Path) -> oiio.ImageBuf:
    """Open an image for reading; errors name the file."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    buf = oiio.ImageBuf(str(path))
    if buf.has_error or not buf.read():
        msg = " ".join(buf.geterror().split()) or "unreadable"
        raise UsdhandError(f"{path}: cannot read as an image ({msg})")
    return buf


def sheet_cell(rgb: np.ndarray, cell_width: int = SHEET_CELL) -> np.ndarray:
    """An (H, W, 3) uint8 image downsized (OpenImageIO's filtered resize) to at most
    ``cell_width`` wide, as a contact-sheet cell; smaller images come back as they are."""
    h0, w0 = rgb.shape[:2]
    if w0 <= cell_width:
        return rgb
    w, h = cell_width, max(1, round(h0 * cell_width / w0))
    cell = oiio.ImageBufAlgo.resize(oiio.ImageBuf(np.ascontiguousarray(rgb)),
                                    roi=oiio.ROI(0, w, 0, h, 0, 1, 0, 3))
    return np.asarray(cell.get_pixels(oiio.UINT8)).reshape(h, w, 3)


def contact_sheet(images: list[np.ndarray], labels: list[str], columns: int | None = None,
                  cell_width: int = SHEET_CELL) -> np.ndarray:
    """A grid of (H, W, 3) uint8 images, each downsized to at most ``cell_width`` and labelled
    underneath (OpenImageIO's text rendering): (rows x (h + band), columns x w, 3) uint8."""
    if not images:
        raise ValueError("contact sheet: no images")
    cells = [sheet_cell(img, cell_width) for img in images]
    h, w = cells[0].shape[:2]
    cols = columns or math.ceil(math.sqrt(len(cells)))
    rows = math.ceil(len(cells) / cols)
    sheet = oiio.ImageBuf(oiio.ImageSpec(cols * w, rows * (h + LABEL_BAND), 3, oiio.FLOAT))
    oiio.ImageBufAlgo.fill(sheet, [0.08, 0.08, 0.09])
    for i, (cell, label) in enumerate(zip(cells, labels)):
        x, y = (i % cols) * w, (i // cols) * (h + LABEL_BAND)
        oiio.ImageBufAlgo.paste(sheet, x, y, 0, 0, oiio.ImageBuf(np.ascontiguousarray(cell)))
        oiio.ImageBufAlgo.render_text(sheet, x + 6, y + h + LABEL_BAND - 6, label, 14, "",
                                      [0.92, 0.92, 0.92])
    out = sheet.get_pixels(oiio.UINT8)
    return np.asarray(out).reshape(rows * (h + LABEL_BAND), cols * w, 3)
