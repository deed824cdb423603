"""Render speed: a 36-view 512x512 turntable of the fist, through the CLI, start-up included.

    .venv/bin/python benchmarks/bench_render.py [--vertices 7500] [--views 36] [--size 512x512]
                                                [--rounds 3] [--samples 0,4]

Prepares sample -> rig -> fist -> bake in a temporary folder (not timed), then prints, for the
posed layer (the rig deforms the last frame) and the baked one, and for each ``--samples``
(0: one sample per pixel + FXAA, the default; 4: pyrender's 4x multisampling): the wall and
CPU seconds of ``usdhand render INPUT --turntable N --size WxH --samples S`` in a fresh
process (what a user waits for; best of ``--rounds``, and the range), then the seconds a fresh
process spends importing what the render verb needs, and the in-process milliseconds per view
(render + anti-aliasing + PNG write). The machine's load average is printed too: on a shared
2-core machine, wall times double when others run.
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


def _runs(label: str, runs: list[tuple[float, float]]) -> str:
    walls = sorted(r[0] for r in runs)
    best = min(runs)
    return (f"  {label}: {best[0]:.2f} s wall (best of {len(runs)}; range {walls[0]:.2f} to "
            f"{walls[-1]:.2f}), {best[1]:.2f} s CPU")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vertices", type=int, default=7500)
    ap.add_argument("--views", type=int, default=36)
    ap.add_argument("--size", default="512x512")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--samples", default="0,4", help="comma-separated sample counts")
    args = ap.parse_args()
    samples = [int(s) for s in args.samples.split(",")]
    load0 = os.getloadavg()[0]
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        usdhand.write_sample(usdhand.make_sample_hand(args.vertices, "right"),
                             str(tmp / "hand.usda"))
        usdhand.rig_file(str(tmp / "hand.usda"), str(tmp / "rig.usda"))
        usdhand.animate_file(str(tmp / "rig.usda"), "fist", str(tmp / "fist.usda"))
        baked = tmp / "fist.usdc"
        usdhand.bake(str(tmp / "fist.usda"), str(baked))
        for name, path in (("posed fist.usda", tmp / "fist.usda"), ("baked fist.usdc", baked)):
            for s in samples:
                render = [*CLI, "render", str(path), "-o", str(tmp / "out"), "--turntable",
                          str(args.views), "--size", args.size, "--samples", str(s)]
                runs = [timed(render) for _ in range(args.rounds)]
                lines.append(_runs(f"{name}, --samples {s}", runs))
        imports = [sys.executable, "-c",
                   "import usdhand.cli, usdhand.render.job, usdhand.render.offscreen"]
        imp = min(timed(imports)[0] for _ in range(args.rounds))
        per_view = {}
        for s in samples:
            best = np.inf
            for _ in range(args.rounds):
                t0 = time.perf_counter()
                render_file(str(baked), str(tmp / "inproc"), turntable=args.views,
                            size=parse_size(args.size), samples=s)
                best = min(best, (time.perf_counter() - t0) / args.views)
            per_view[s] = best
        n = len(list((tmp / "out").glob("turntable.*.png")))
    print(f"sample hand, {args.vertices} vertices; {n} views at {args.size}; load average "
          f"{load0:.2f} -> {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"usdhand render INPUT -o OUT --turntable {args.views} --size {args.size} "
          "--samples S (fresh process):")
    print("\n".join(lines))
    print(f"  of which start-up imports: {imp:.2f} s (best of {args.rounds})")
    print("  in-process, per view (render + anti-aliasing + PNG), best of "
          f"{args.rounds}: " + ", ".join(f"--samples {s}: {1e3 * v:.1f} ms"
                                          for s, v in per_view.items()))


if __name__ == "__main__":
    main()
