"""Reading a UsdSkel SkelAnimation as the pose: where the time goes, and what it costs a bake.

    .venv/bin/python benchmarks/bench_skelanim.py [--frames 1200] [--vertices 7500]
                                                  [--rounds 7] [--bake 3] [--keep DIR]

The sample hand as a UsdSkel asset (bench_bake's ``write_usdskel_input``: a SkelAnimation of
the rig's posed joints, 25 joints, a noisy fist), rigged with ``usdhand.rig_file``; and the
same rig posed by ``hand:pose:angles`` written from the same angles. It prints ms per frame
(min and median over ``--rounds``) of the parts of ``usdhand.usd.poseio.skel_animation_angles``:

* ``setup``: the skeleton, the joint maps, the DOF frames (once per read);
* ``usd: rotations``: one ``rotations`` read per time (an attribute query);
* ``usd: translations+scales``: the reads of the rigidity check (one warning if not rigid);
* ``math: compose``: the skeleton posed from its joint quaternions (frames x joints);
* ``math: decompose``: the closed-form flexion/abduction (``geometry.rotations.euler_xy``)
  over frames x DOFs;
* the whole ``read_pose`` of each input;

then, with ``--bake N``, N rounds of ``usdhand.bake`` of both inputs in this process,
alternated (A B, B A, ...), and the per-round ratio SkelAnimation / hand:pose:angles
(median and range).
Threads pinned to 1 unless set. No assertions: run it on demand.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "PXR_WORK_THREAD_LIMIT"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from pxr import Sdf, Usd, UsdSkel  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bake import write_usdskel_input  # noqa: E402

import usdhand  # noqa: E402
from usdhand.geometry.rotations import euler_xy  # noqa: E402
from usdhand.rig.pose import clamp_angles  # noqa: E402
from usdhand.rig.presets import preset_angles  # noqa: E402
from usdhand.usd import poseio as P  # noqa: E402


def build(folder: Path, vertices: int, frames: int) -> tuple[Path, Path]:
    """skel_rig.usdc (SkelAnimation) and angles_rig.usdc (hand:pose:angles over it)."""
    skel_rig, angles_rig = folder / "skel_rig.usdc", folder / "angles_rig.usdc"
    if angles_rig.exists():
        return skel_rig, angles_rig
    asset = usdhand.make_sample_hand(vertices)
    usdhand.write_sample(asset, str(folder / "hand.usdc"))
    rig = usdhand.rig_file(str(folder / "hand.usdc"), str(folder / "hand_rig.usdc")).rig
    times = np.arange(1, frames + 1, dtype=np.float64)
    base = preset_angles("fist", frames)
    noise = np.random.default_rng(0).uniform(-5, 5, base.shape) * (base != 0)
    angles = np.clip(base + noise, rig.dofs.lower, rig.dofs.upper)
    write_usdskel_input(asset, rig, clamp_angles(rig.dofs, angles), times,
                        folder / "skel.usdc")
    usdhand.rig_file(str(folder / "skel.usdc"), str(skel_rig))
    layer = Sdf.Layer.CreateNew(str(angles_rig))
    layer.subLayerPaths.append(str(skel_rig))
    stage = Usd.Stage.Open(layer)
    P.write_pose(stage.GetPrimAtPath("/Hand/SampleHand"), angles, times)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(frames)
    layer.Save()
    return skel_rig, angles_rig


def sections(path: Path, rounds: int) -> dict[str, list[float]]:
    stage = Usd.Stage.Open(str(path))
    prim = stage.GetPrimAtPath("/Hand/SampleHand")
    rig = usdhand.read_rig(prim)
    times = P.pose_times(prim)
    spent: dict[str, list[float]] = {}

    def clock(name, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        spent.setdefault(name, []).append((time.perf_counter() - t0) * 1e3 / len(times))
        return out

    for _ in range(rounds):
        skel, anim = P._bound_skeleton(prim), P._skel_animation(prim)
        setup = clock("setup", P._skeleton_setup, prim, skel, rig)
        anim_joints, skel_index = P._animated_joints(anim, skel, setup.joints)
        quats = clock("usd: rotations", P._read_rotations, anim, anim_joints, times)
        clock("usd: translations+scales", P._warn_non_rigid, anim, anim_joints, skel_index,
              setup, times)
        q = clock("math: compose", P._dof_rotations, rig, setup, skel_index, quats,
                  P._geom_bind_rotation(prim))
        clock("math: decompose", euler_xy, q)
    joints = len(UsdSkel.Skeleton(stage.GetPrimAtPath("/Hand/Skeleton")).GetJointsAttr().Get())
    print(f"{len(times)} frames, {joints} joints, {len(rig.dofs.names)} DOFs")
    return spent


def read_pose_ms(path: Path, rounds: int) -> list[float]:
    stage = Usd.Stage.Open(str(path))
    prim = stage.GetPrimAtPath("/Hand/SampleHand")
    rig = usdhand.read_rig(prim)
    times = P.pose_times(prim)
    out = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        P.read_pose(prim, times, rig)
        out.append((time.perf_counter() - t0) * 1e3 / len(times))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1200)
    ap.add_argument("--vertices", type=int, default=7500)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--bake", type=int, default=0, help="rounds of the two bakes (0: none)")
    ap.add_argument("--keep", help="folder for the inputs (kept and reused)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        skel_rig, angles_rig = build(folder, args.vertices, args.frames)
        print(f"{'ms per frame':28s} {'min':>8s} {'median':>8s}")
        for name, ms in sections(skel_rig, args.rounds).items():
            print(f"{name:28s} {min(ms):8.4f} {np.median(ms):8.4f}")
        for name, path in (("read_pose SkelAnimation", skel_rig),
                           ("read_pose hand:pose:angles", angles_rig)):
            ms = read_pose_ms(path, args.rounds)
            print(f"{name:28s} {min(ms):8.4f} {np.median(ms):8.4f}")
        if args.bake:
            usdhand.bake(str(angles_rig), str(folder / "warm.usdc"))
            ratios, spent = [], {"skel": [], "angles": []}
            for r in range(args.bake):
                pair = (("skel", skel_rig), ("angles", angles_rig))
                for name, path in (pair if r % 2 == 0 else pair[::-1]):  # ABBA: no order bias
                    t0 = time.perf_counter()
                    usdhand.bake(str(path), str(folder / f"baked_{name}.usdc"))
                    spent[name].append(time.perf_counter() - t0)
                ratios.append(spent["skel"][-1] / spent["angles"][-1])
                print(f"bake round {r + 1}: SkelAnimation {spent['skel'][-1]:.2f} s, "
                      f"hand:pose:angles {spent['angles'][-1]:.2f} s, ratio {ratios[-1]:.3f}")
            print(f"bake ratio SkelAnimation / hand:pose:angles: median {np.median(ratios):.3f}"
                  f" (range {min(ratios):.3f} .. {max(ratios):.3f}, {args.bake} rounds, "
                  f"{args.frames} frames x {args.vertices} vertices)")


if __name__ == "__main__":
    main()
