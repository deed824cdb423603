"""``usdhand compare``: idiff-like image comparison on OpenImageIO's ``ImageBufAlgo.compare``.

A comparison FAILS when more than ``failpercent`` percent of the pixels differ by more than
``fail`` in some channel, or any pixel by more than ``hardfail``, or the images do not match
in size or channels; it WARNS (and passes) when some pixel differs by more than ``warn``.
These are idiff's rules; the defaults are OpenImageIO's own test-suite thresholds
(0.004 / 0.02 %). Two folders are compared image by image, by file name.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from usdhand.errors import UsdhandError
from usdhand.fileio.atomic import write_atomically
from usdhand.fileio.outputs import check_output_file
from usdhand.io.images import IMAGE_EXTENSIONS, read_image

CHANNELS = "RGBA"


@dataclass(frozen=True)
class Thresholds:
    fail: float = 0.004
    failpercent: float = 0.02
    hardfail: float = math.inf
    warn: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("fail", "failpercent", "hardfail", "warn"):
            v = getattr(self, name)
            if not v >= 0:  # also rejects NaN
                raise UsdhandError(f"--{name} {v}: must be a number >= 0")


@dataclass
class Comparison:
    """The figures idiff prints for one pair, and the verdict."""

    a: Path
    b: Path
    status: str = "PASS"
    reason: str = ""
    meanerror: float = 0.0
    rms_error: float = 0.0
    psnr: float = math.inf
    maxerror: float = 0.0
    maxpixel: tuple[int, int, int] = (0, 0, 0)
    npixels: int = 0
    nfail: int = 0
    nwarn: int = 0
    thresholds: Thresholds = field(default_factory=Thresholds)

    @property
    def passed(self) -> bool:
        return self.status != "FAIL"

    def report(self) -> str:
        """The idiff-style lines for this pair."""
        lines = [f'Comparing "{self.a}" and "{self.b}"']
        if self.reason and not self.npixels:
            return "\n".join(lines + [f"  {self.reason}", self.status])
        x, y, c = self.maxpixel
        pct = (lambda n: 100.0 * n / self.npixels) if self.npixels else (lambda n: 0.0)
        th = self.thresholds
        lines += [f"  Mean error = {self.meanerror:.6g}",
                  f"  RMS error = {self.rms_error:.6g}",
                  f"  Peak SNR = {self.psnr:.6g}",
                  f"  Max error  = {self.maxerror:.6g} @ ({x}, {y}, {CHANNELS[c] if c < 4 else c})",
                  f"  {self.nfail} pixels ({pct(self.nfail):.4g}%) over {th.fail:g}",
                  f"  {self.nwarn} pixels ({pct(self.nwarn):.4g}%) over {th.warn:g}"]
        if self.reason:
            lines.append(f"  {self.reason}")
        return "\n".join(lines + [self.status])


def compare_buffers(A: oiio.ImageBuf, B: oiio.ImageBuf, thresholds: Thresholds = Thresholds(),
                    a: Path = Path("<a>"), b: Path = Path("<b>")) -> Comparison:
    """Compare two loaded images by idiff's rules (see the module docstring)."""
    result = Comparison(a, b, thresholds=thresholds)
    sa, sb = A.spec(), B.spec()
    if (sa.width, sa.height, sa.nchannels) != (sb.width, sb.height, sb.nchannels):
        result.status = "FAIL"
        result.reason = (f"images differ in size: {sa.width}x{sa.height}x{sa.nchannels} vs "
                         f"{sb.width}x{sb.height}x{sb.nchannels}")
        return result
    r = oiio.ImageBufAlgo.compare(A, B, thresholds.fail, thresholds.warn)
    result.meanerror, result.rms_error, result.psnr = r.meanerror, r.rms_error, r.PSNR
    result.maxerror, result.maxpixel = r.maxerror, (r.maxx, r.maxy, r.maxc)
    result.npixels, result.nfail, result.nwarn = sa.width * sa.height, r.nfail, r.nwarn
    if 100.0 * r.nfail / result.npixels > thresholds.failpercent:
        result.status = "FAIL"
    elif r.maxerror > thresholds.hardfail:
        result.status = "FAIL"
        result.reason = f"a pixel differs by more than hardfail {thresholds.hardfail:g}"
    elif r.nwarn:
        result.status = "WARNING"
    return result


def compare_arrays(a: np.ndarray, b: np.ndarray, thresholds: Thresholds = Thresholds()
                   ) -> Comparison:
    """Compare two in-memory (H, W, C) images (uint8 or float) by the same rules."""
    return compare_buffers(oiio.ImageBuf(np.ascontiguousarray(a)),
                           oiio.ImageBuf(np.ascontiguousarray(b)), thresholds)


def compare_images(a: str | Path, b: str | Path, thresholds: Thresholds = Thresholds(),
                   diff: str | Path | None = None, scale: float = 10.0) -> Comparison:
    """Compare two image files; ``diff`` writes |A - B| x ``scale`` (clamped to 1)."""
    a, b = Path(a), Path(b)
    A, B = read_image(a), read_image(b)
    result = compare_buffers(A, B, thresholds, a, b)
    if diff is not None and result.npixels:
        write_diff(A, B, Path(diff), scale)
    return result


def write_diff(A: oiio.ImageBuf, B: oiio.ImageBuf, out: Path, scale: float = 10.0) -> Path:
    """Write the absolute difference scaled by ``scale``, clamped to [0, 1]."""
    d = oiio.ImageBufAlgo.absdiff(A, B)
    d = oiio.ImageBufAlgo.clamp(oiio.ImageBufAlgo.mul(d, scale), 0.0, 1.0)
    fmt = oiio.HALF if out.suffix.lower() == ".exr" else oiio.UINT8

    def write(tmp: str) -> None:
        if not d.write(tmp, fmt):
            raise OSError(f"{out}: could not write the difference image ({d.geterror()})")

    write_atomically(out, write)
    return out


def _images(folder: Path) -> dict[str, Path]:
    return {p.name: p for p in sorted(folder.iterdir())
            if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS}


def compare_paths(a: str | Path, b: str | Path, thresholds: Thresholds = Thresholds(),
                  diff: str | Path | None = None, scale: float = 10.0) -> list[Comparison]:
    """Compare two image files, or two folders image by image (names must match: an image
    on one side only fails). ``diff`` is a file, or a folder for folders."""
    a, b = Path(a), Path(b)
    for p in (a, b):
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such file or folder")
    if a.is_dir() != b.is_dir():
        raise UsdhandError(f"{a} and {b}: compare two files or two folders, not one of each")
    if diff is not None and os.path.realpath(diff) in (os.path.realpath(a), os.path.realpath(b)):
        raise UsdhandError(f"--diff {diff}: is an input; refusing to overwrite it")
    if not a.is_dir():
        if diff is not None:
            check_output_file(diff)
        return [compare_images(a, b, thresholds, diff, scale)]
    left, right = _images(a), _images(b)
    if not left and not right:
        raise UsdhandError(f"{a} and {b}: no images to compare")
    if diff is not None:
        diff = Path(diff)
        if diff.exists() and not diff.is_dir():
            raise UsdhandError(f"--diff {diff}: must be a folder when comparing folders")
        for name in set(left) & set(right):
            check_output_file(diff / name)
        diff.mkdir(parents=True, exist_ok=True)
    out = []
    for name in sorted(set(left) | set(right)):
        if name not in left or name not in right:
            side = b if name not in right else a
            out.append(Comparison(left.get(name, a / name), right.get(name, b / name),
                                  status="FAIL", reason=f"no {name} in {side}",
                                  thresholds=thresholds))
            continue
        out.append(compare_images(left[name], right[name], thresholds,
                                  None if diff is None else diff / name, scale))
    return out
