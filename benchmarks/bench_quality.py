"""Speed of the quality report (``usdhand quality``) on the sample hand and the real glTF hand.

    .venv/bin/python benchmarks/bench_quality.py [--sizes 7500,30000] [--rounds 3]

Prints, per mesh at the full fist: vertices, welded triangles, the seconds of the rest-mesh
setup (weld, bones, part caps), of the broad phase (candidate pairs) and of the whole
self-intersection test, of one row's figures in all, and of the full default report (rest,
fist, grasp for every default stack; deforming included). Medians of the rounds.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import usdhand
from usdhand.deformers.stack import deform
from usdhand.geometry.intersect import candidate_pairs, self_intersections
from usdhand.metrics import QualityMeter, quality_report
from usdhand.rig.presets import FIST

GLB = Path(__file__).resolve().parents[2] / "shared" / "data" / "webxr-generic-hand-right.glb"


def _median_seconds(fn, rounds: int) -> float:
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def measure(name: str, asset, rounds: int) -> None:
    rig = usdhand.build_rig(asset)
    setup = _median_seconds(lambda: QualityMeter(rig, asset.triangles), rounds)
    meter = QualityMeter(rig, asset.triangles)
    posed = deform(rig, FIST)[0]
    welded = meter.mesh.points(posed)
    tris = meter.mesh.triangles
    broad = _median_seconds(lambda: candidate_pairs(welded, tris), rounds)
    pairs = len(candidate_pairs(welded, tris))
    narrow = _median_seconds(lambda: self_intersections(welded, tris), rounds)
    row = _median_seconds(lambda: meter.measure(posed), rounds)
    report = _median_seconds(lambda: quality_report(rig, asset.triangles), rounds)
    print(f"{name}: {rig.n_points} vertices, {len(tris)} welded triangles; setup "
          f"{setup:.3f} s, broad phase {broad:.3f} s ({pairs} candidate pairs), "
          f"self-intersection {narrow:.3f} s, one row {row:.3f} s, default report "
          f"(rest, fist, grasp x {len(quality_report(rig, asset.triangles, ['rest']))} "
          f"stacks) {report:.2f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="7500", help="sample hand vertex counts")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    for n in (int(s) for s in args.sizes.split(",")):
        measure(f"sample {n}", usdhand.make_sample_hand(n), args.rounds)
    if GLB.exists():
        measure("glTF hand", usdhand.load_hand(GLB), args.rounds)


if __name__ == "__main__":
    main()
