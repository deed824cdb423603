"""``usdhand render``: a posed or baked stage to images (frames or a turntable), plus an
optional contact sheet. One scene and one renderer for the whole job."""
from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from usdhand.errors import UsdhandError
from usdhand.fileio.outputs import check_output_file, check_output_folder
from usdhand.frames import MAX_FRAMES
from usdhand.io.images import FORMATS, contact_sheet, sheet_cell, write_image
from usdhand.render.colors import vertex_colors
from usdhand.render.gl import DEFAULT_SAMPLES
from usdhand.render.scene import AZIMUTH, BACKGROUND, Framing, HandRenderer
from usdhand.render.source import REST, RenderSource

MAX_SIZE = 8192
MAX_SAMPLES = 32


@dataclass
class RenderReport:
    """What was written: the images in order, their labels, how much of each image the hand
    covers (0..1), and the contact sheet (or None)."""

    images: list[Path] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    coverage: list[float] = field(default_factory=list)
    sheet: Path | None = None


def parse_size(spec: str) -> tuple[int, int]:
    """``WxH`` -> (W, H)."""
    try:
        w, h = (int(v) for v in spec.lower().split("x"))
    except ValueError:
        raise UsdhandError(f"--size {spec!r}: expected WxH, e.g. 512x512") from None
    if not (8 <= w <= MAX_SIZE and 8 <= h <= MAX_SIZE):
        raise UsdhandError(f"--size {spec!r}: width and height must be 8 to {MAX_SIZE}")
    return w, h


def _frame_name(t: float | None) -> tuple[str, str]:
    if t is REST:
        return "rest", "rest"
    if float(t).is_integer():
        return f"frame.{int(t):04d}", f"frame {int(t)}"
    return f"frame.{t:08.3f}", f"frame {t:g}"


def render_file(input_path: str, output_dir: str, frames: str | None = None,
                turntable: int | None = None, size: tuple[int, int] = (512, 512),
                fmt: str = "png", sheet: bool = False, color: str = "skin",
                guides: bool = False, prim_path: str | None = None,
                progress: Callable[[int, int], None] | None = None,
                samples: int = DEFAULT_SAMPLES, max_frames: int = MAX_FRAMES) -> RenderReport:
    """Render ``input_path`` into ``output_dir``: ``frame.NNNN.<fmt>`` per time code, or
    ``turntable.NNN.<fmt>`` for ``turntable`` views around the up axis at one frame (the
    last of ``frames``, default the stage's last); ``sheet`` adds ``sheet.<fmt>``.
    ``samples``: multisamples per pixel (0: one, with FXAA on the edges; see
    :class:`~usdhand.render.scene.HandRenderer`); at most ``max_frames`` frames. Every
    image path is checked (a regular file or nothing) before anything is drawn."""
    if fmt not in FORMATS:
        raise UsdhandError(f"--format {fmt!r}: choose from {', '.join(FORMATS)}")
    if turntable is not None and not 1 <= turntable <= 3600:
        raise UsdhandError(f"--turntable {turntable}: need 1 to 3600 views")
    if not 0 <= samples <= MAX_SAMPLES:
        raise UsdhandError(f"--samples {samples}: need 0 (FXAA) to {MAX_SAMPLES}")
    out = check_output_folder(output_dir)
    src = RenderSource.open(input_path, prim_path)
    src.rig  # noqa: B018 -- validates the rig (and the poses or baked points) before any output
    colors = vertex_colors(color, lambda: src.rig)
    times = src.times(frames, max_frames)
    if turntable is not None:
        if frames is not None and len(times) > 1:
            raise UsdhandError(f"--frames {frames}: a turntable renders one frame; give one "
                            "time code, e.g. --frames 48")
        times = times[-1:]
    if turntable is not None:
        views = [(0, AZIMUTH + 360.0 * i / turntable) for i in range(turntable)]
        names = [(f"turntable.{i:03d}", f"{360.0 * i / turntable:g} deg")
                 for i in range(turntable)]
    else:
        views = [(f, AZIMUTH) for f in range(len(times))]
        names = [_frame_name(t) for t in times]
    for stem, _ in names + ([("sheet", "")] if sheet else []):
        check_output_file(out / f"{stem}.{fmt}")
    points = src.points(times)
    guide_geo = src.guides(times) if guides else None
    framing = Framing.of(points, src.up_axis)
    report = RenderReport()
    pending = []

    def finish(rgb: np.ndarray, path: Path) -> np.ndarray | None:
        rgb = renderer.finish(rgb)
        write_image(path, rgb, fmt)
        return sheet_cell(rgb) if sheet else None

    # views are anti-aliased and written on a second thread while the next view draws
    with HandRenderer(src.triangles, size, src.seam, samples) as renderer, \
            ThreadPoolExecutor(max_workers=1) as writer:
        out.mkdir(parents=True, exist_ok=True)
        shown = None
        for i, ((f, azimuth), (stem, label)) in enumerate(zip(views, names)):
            if f != shown:
                renderer.set_hand(points[f], colors(points[f]) if callable(colors) else colors)
                renderer.set_guides(guide_geo[f] if guide_geo else None)
                shown = f
            rgb, mask = renderer.render(framing, azimuth, finish=False)
            path = out / f"{stem}.{fmt}"
            pending.append(writer.submit(finish, rgb, path))
            report.images.append(path)
            report.labels.append(label)
            report.coverage.append(np.count_nonzero(mask) / mask.size)
            if progress:
                progress(i + 1, len(views))
        cells = [p.result() for p in pending]
    if sheet:
        report.sheet = write_image(out / f"sheet.{fmt}", contact_sheet(cells, report.labels),
                                   fmt)
    return report


def coverage_of(rgb: np.ndarray) -> float:
    """Fraction of an image's pixels that are not the background (the hand and guides)."""
    bg = np.round(BACKGROUND * 255)
    return float((np.abs(rgb[..., :3].astype(np.float64) - bg).max(axis=-1) > 3).mean())
