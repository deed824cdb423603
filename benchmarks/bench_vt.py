"""One frame of points into a ``Vt.Vec3fArray``: ``FromNumpy`` against the bake's memmove.

    .venv/bin/python benchmarks/bench_vt.py [--sizes 7500,30000,120000] [--repeat 2000]

For (N, 3) float32 frames, C-contiguous and one frame of an (N, 3, F) array (strided), it
prints the median of 5 runs of ``repeat`` conversions, in ms per frame, of
``Vt.Vec3fArray.FromNumpy`` and of :func:`usdhand.usd.vtarray.vec3f_array` (which copies a
frame into a new array with one memmove, after a contiguous float32 copy when needed).
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from pxr import Vt

from usdhand.usd.vtarray import vec3f_array


def per_call(convert, frames: list[np.ndarray], repeat: int) -> float:
    """Median ms of one conversion, over 5 runs of ``repeat`` calls cycling through frames."""
    runs = []
    for _ in range(5):
        t0 = time.perf_counter()
        for i in range(repeat):
            convert(frames[i % len(frames)])
        runs.append((time.perf_counter() - t0) / repeat)
    return 1e3 * float(np.median(runs))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="7500,30000,120000")
    ap.add_argument("--repeat", type=int, default=2000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'points':>8} {'layout':>10} {'FromNumpy':>10} {'memmove':>10}  (ms per frame)")
    for n in (int(s) for s in args.sizes.split(",")):
        block = rng.normal(size=(16, n, 3)).astype(np.float32)  # 16 frames, one per row
        strided = np.ascontiguousarray(block.transpose(1, 2, 0))  # (N, 3, F)
        repeat = max(args.repeat * 7500 // n, 50)
        for layout, frames in (("contiguous", list(block)),
                               ("strided", [strided[..., f] for f in range(16)])):
            slow = per_call(Vt.Vec3fArray.FromNumpy, frames, repeat)
            fast = per_call(vec3f_array, frames, repeat)
            print(f"{n:>8,} {layout:>10} {slow:>10.4f} {fast:>10.4f}")


if __name__ == "__main__":
    main()
