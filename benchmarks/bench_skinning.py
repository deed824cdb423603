"""The lbs and dqs stages against UsdSkel's C++ skinning: agreement and speed.

    .venv/bin/python benchmarks/bench_skinning.py [--frames 48] [--rounds 5]

For the real glTF hand (when the shared data folder beside the checkout has it; its own
skin weights) and the 7,500-
vertex sample hand (weights derived from the sweeps), over the fist animation plus a random
pose within the limits: the largest distance between each stage's points and
``UsdSkel.SkinPoints`` with the same method on the same posed skeleton, as a fraction of the
hand's length; then ms per frame of the stage (batched, 16 frames a batch) and of
UsdSkel.SkinPoints (one call per frame, with its numpy <-> Vt conversions, after posing the
skeleton), median of interleaved rounds, threads pinned to 1.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "PXR_WORK_THREAD_LIMIT"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

import usdhand  # noqa: E402
from usdhand.deformers.skin_stages import rig_skin_weights  # noqa: E402
from usdhand.deformers.stack import DeformerStack  # noqa: E402
from usdhand.rig.pose import clamp_angles, pose_skeleton  # noqa: E402
from usdhand.rig.presets import preset_angles  # noqa: E402
from usdhand.usd.usdskel_skinning import usdskel_skin_points  # noqa: E402

GLB = Path(__file__).resolve().parents[2] / "shared" / "data" / "webxr-generic-hand-right.glb"


def hands() -> list[tuple[str, object]]:
    out = []
    if GLB.exists():
        out.append(("glTF hand", usdhand.load_hand(str(GLB))))
    out.append(("sample hand", usdhand.make_sample_hand(7500, "right")))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    print(f"{'hand':<12} {'vertices':>8} {'weights':>8} {'stage':>5} {'max dev':>9} "
          f"{'ms/frame':>9} {'UsdSkel':>9}")
    print("  (max dev: |stage - UsdSkel.SkinPoints| / hand length over the fist animation and "
          "a random pose; ms per frame: median of rounds)")
    rng = np.random.default_rng(0)
    for name, asset in hands():
        rig = usdhand.build_rig(asset)
        angles = clamp_angles(rig.dofs, np.concatenate([
            preset_angles("fist", args.frames),
            rng.uniform(rig.dofs.lower, rig.dofs.upper)[None]]))
        rot, trans = pose_skeleton(rig, angles)
        idx, w = rig_skin_weights(rig)
        source = "derived" if rig.skin_indices is None else "input"
        for method in ("lbs", "dqs"):
            stack = DeformerStack(rig, [method])
            ours = stack.evaluate(angles)
            theirs = usdskel_skin_points(method, rig.rest_points, rot, trans, idx, w)
            dev = np.abs(ours - theirs).max() / rig.frame.length
            t_ours, t_theirs = [], []
            for _ in range(args.rounds):
                t0 = time.perf_counter()
                stack.evaluate(angles)
                t_ours.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                r, t = pose_skeleton(rig, angles)
                usdskel_skin_points(method, rig.rest_points, r, t, idx, w)
                t_theirs.append(time.perf_counter() - t0)
            per = 1e3 / len(angles)
            print(f"{name:<12} {rig.n_points:>8,} {source:>8} {method:>5} {dev:>9.2e} "
                  f"{per * np.median(t_ours):>9.3f} {per * np.median(t_theirs):>9.3f}")


if __name__ == "__main__":
    main()
