"""Render speed: a 36-view 512x512 turntable of the baked fist, through the CLI, start-up included.

    .venv/bin/python benchmarks/bench_render.py [--vertices 7500] [--views 36] [--size 512x512]
                                                [--rounds 3]

Prepares sample -> rig -> fist -> bake in a temporary folder (not timed), then prints, median of
``--rounds``: the wall and CPU seconds of ``usdhand render BAKED --turntable N --size WxH`` in a
fresh process (what a user waits for), the seconds a fresh process spends importing
(``usdhand.cli`` + pyrender), and the in-process milliseconds per view (render + PNG write).
The machine's load average is printed too: on a shared 2-core machine wall times double.
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import usdhand
from usdhand.render.job import parse_size, render_file

CLI = [sys.executable, "-m", "usdhand.cli"]


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def timed(cmd: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of a command in a fresh process."""
    cpu0, t0 = _child_cpu(), time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0, _child_cpu() - cpu0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=7500)
    ap.add_argument("--views", type=int, default=36)
    ap.add_argument("--size", default="512x512")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        usdhand.write_sample(usdhand.make_sample_hand(args.vertices, "right"),
                             str(tmp / "hand.usda"))
        usdhand.rig_file(str(tmp / "hand.usda"), str(tmp / "rig.usda"))
        usdhand.animate_file(str(tmp / "rig.usda"), "fist", str(tmp / "fist.usda"))
        baked = tmp / "fist.usdc"
        usdhand.bake(str(tmp / "fist.usda"), str(baked))
        render = [*CLI, "render", str(baked), "-o", str(tmp / "out"), "--turntable",
                  str(args.views), "--size", args.size]
        imports = [sys.executable, "-c", ("import usdhand.cli, usdhand.render.job\n"
                                          "from usdhand.render.gl import pyrender; pyrender()")]
        runs = [timed(render) for _ in range(args.rounds)]
        imp = [timed(imports)[0] for _ in range(args.rounds)]
        per_view = []
        for _ in range(args.rounds):
            t0 = time.perf_counter()
            render_file(str(baked), str(tmp / "inproc"), turntable=args.views,
                        size=parse_size(args.size))
            per_view.append((time.perf_counter() - t0) / args.views)
        n = len(list((tmp / "out").glob("turntable.*.png")))
    wall, cpu = np.median([r[0] for r in runs]), np.median([r[1] for r in runs])
    print(f"sample hand, {args.vertices} vertices; {n} views at {args.size}; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"  usdhand render --turntable {args.views} (fresh process): {wall:.2f} s wall, "
          f"{cpu:.2f} s CPU (median of {args.rounds}; runs: "
          f"{', '.join(f'{r[0]:.2f}' for r in runs)})")
    print(f"  of which start-up imports: {np.median(imp):.2f} s")
    print(f"  in-process: {1e3 * np.median(per_view):.1f} ms per view (render + write)")


if __name__ == "__main__":
    main()
