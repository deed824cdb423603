"""Deformer speed and bake size on the sample hand (and the real glTF hand when present).

    .venv/bin/python benchmarks/bench_deform.py [--frames 120] [--rounds 3]
                                                [--sizes 1500,7500,30000]

Prints, per mesh: vertices, rig build time, the deformer's ms per frame (median of rounds,
batched over all frames, single-threaded BLAS), and the size of a baked .usdc of the frames;
then each stage's own ms per frame and the palm + crease stages' cost as a share of the
sweep stage's.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
os.environ.setdefault("PXR_WORK_THREAD_LIMIT", "1")

import numpy as np  # noqa: E402

import usdhand  # noqa: E402
from usdhand.deformers.stack import BATCH, DeformerStack  # noqa: E402
from usdhand.rig.pose import pose_skeleton  # noqa: E402
from usdhand.rig.presets import preset_angles  # noqa: E402
from usdhand.stages.base import FrameBatch  # noqa: E402

GLB = Path(__file__).resolve().parents[2] / "shared" / "data" / "webxr-generic-hand-right.glb"


def stage_times(stack: DeformerStack, angles: np.ndarray, rounds: int) -> dict[str, float]:
    """Median over rounds of each stage's own seconds for all frames (the stack's loop)."""
    rest = stack.rig.rest_points
    per_round = []
    for _ in range(rounds):
        spent = dict.fromkeys(stack.names, 0.0)
        for start in range(0, len(angles), BATCH):
            a = angles[start:start + BATCH]
            rot, trans = pose_skeleton(stack.rig, a)
            fb = FrameBatch(a, rot, trans, np.broadcast_to(rest, (len(a),) + rest.shape))
            for name, stage in zip(stack.names, stack.stages):
                t0 = time.perf_counter()
                fb.points = stage.deform(fb)
                spent[name] += time.perf_counter() - t0
        per_round.append(spent)
    return {n: float(np.median([r[n] for r in per_round])) for n in stack.names}


def measure(name: str, asset, frames: int, rounds: int, tmp: Path) -> None:
    t0 = time.perf_counter()
    rig = usdhand.build_rig(asset)
    build = time.perf_counter() - t0
    angles = np.clip(preset_angles("fist", frames), rig.dofs.lower, rig.dofs.upper)
    stack = DeformerStack(rig)
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        stack.evaluate(angles)
        times.append(time.perf_counter() - t0)
    ms = 1e3 * float(np.median(times)) / frames
    src = tmp / f"{name}.usda"
    if asset.source == "sample":
        usdhand.write_sample(asset, str(src))
    else:
        src = Path(asset.source)
    rigged, anim, baked = (tmp / f"{name}_{s}" for s in ("rig.usda", "anim.usda", "bake.usdc"))
    usdhand.rig_file(str(src), str(rigged))
    usdhand.animate_file(str(rigged), "fist", str(anim), frames=f"1:{frames}")
    t0 = time.perf_counter()
    usdhand.bake(str(anim), str(baked))
    bake_s = time.perf_counter() - t0
    size = baked.stat().st_size / 2**20
    print(f"{name:>12} {rig.n_points:>8,} {build:>8.2f} {ms:>10.3f} {1e6 * ms / rig.n_points:>9.1f}"
          f" {1e3 * bake_s / frames:>10.2f} {size:>9.2f}")
    per = stage_times(stack, angles, rounds)
    parts = ", ".join(f"{n} {1e3 * t / frames:.3f}" for n, t in per.items())
    extra = sum(t for n, t in per.items() if n in ("palm", "crease"))
    share = f"; palm + crease = {100 * extra / per['sweep']:.0f}% of sweep" if "sweep" in per \
        else ""
    print(f"{'':>12} stages, ms/frame: {parts}{share}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--sizes", default="1500,7500,30000")
    args = ap.parse_args()
    print(f"{'mesh':>12} {'vertices':>8} {'rig s':>8} {'ms/frame':>10} {'ns/v/f':>9}"
          f" {'bake ms/f':>10} {'usdc MiB':>9}   ({args.frames} frames, fist, 1 thread)")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if GLB.exists():
            from usdhand.io.gltf import read_gltf

            measure("glb", read_gltf(GLB), args.frames, args.rounds, tmp)
        for n in (int(s) for s in args.sizes.split(",")):
            measure(f"sample{n}", usdhand.make_sample_hand(n), args.frames, args.rounds, tmp)


if __name__ == "__main__":
    main()
