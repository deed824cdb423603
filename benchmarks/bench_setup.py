"""The fixed costs of one ``usdhand bake``: everything done once before the first frame.

    .venv/bin/python benchmarks/bench_setup.py [--rounds 15] [--sizes 7500,30000] [--keep DIR]
                                               [--bake]

For the sample hand at each size, rigged and animated with the fist (120 frames) in a chain
of .usdc layers (hand -> rig -> fist, each sublayering the previous), it times, interleaved
round by round, and prints the median ms of:

* ``open_stage`` of the fist layer (the crate probe included: the layers are released
  between rounds, so every round probes and opens them anew),
* ``check_rig_prim`` (validation and reading of the rig) and ``read_pose`` (120 frames),
* the construction of each default stage (``registry.get(name)(rig)``) and their sum, which
  is what ``DeformerStack(rig).stages`` costs;
* with ``--bake``, the whole ``usdhand.bake`` of the 120 frames to a .usdc, and where its
  time goes in the writing process: up to the fork of the deforming child (opening,
  validation, ...), from there to the first batch asked for (the output layer, the
  normals' set-up), waiting for the first batch (the child building the stages and
  deforming it), waiting for later batches, and writing (normals, Vt arrays, samples,
  saves: whatever the loop does between batches).

Single-threaded (BLAS and USD thread limits set to 1). No assertions: run it on demand.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "PXR_WORK_THREAD_LIMIT"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import gc  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from pxr import Sdf  # noqa: E402

import usdhand  # noqa: E402
import usdhand.usd.bake as bake_module  # noqa: E402
from usdhand.ahead import Ahead  # noqa: E402
from usdhand.stages import registry  # noqa: E402
from usdhand.usd.poseio import parse_frames, read_pose  # noqa: E402
from usdhand.usd.rig_check import check_rig_prim  # noqa: E402
from usdhand.usd.rigio import find_rigged_mesh  # noqa: E402
from usdhand.usd.stage import open_stage  # noqa: E402

FRAMES = 120


def build_files(folder: Path, vertices: int) -> list[Path]:
    """hand.usdc <- rig.usdc <- fist.usdc (each sublayers the one before); the fist first."""
    hand, rig, fist = (folder / f"h{vertices}{s}.usdc" for s in ("", "_rig", "_fist"))
    if not fist.exists():
        usdhand.write_sample(usdhand.make_sample_hand(vertices), str(hand))
        usdhand.rig_file(str(hand), str(rig))
        usdhand.animate_file(str(rig), "fist", str(fist), frames=f"1:{FRAMES}")
    return [fist, rig, hand]


class TimedAhead(Ahead):
    """The bake's :class:`Ahead`, recording when it forks, when the writer first asks for a
    batch, how long it waits for each and how long it spends between them."""

    log: dict[str, float] = {}

    def __init__(self, *args, **kwargs) -> None:
        self.log["fork"] = time.perf_counter()
        super().__init__(*args, **kwargs)

    def __iter__(self):
        log = self.log
        log.update(asked=time.perf_counter(), first=0.0, waits=0.0, writing=0.0)
        items = super().__iter__()
        while True:
            t0 = time.perf_counter()
            try:
                item = next(items)
            except StopIteration:
                return
            t1 = time.perf_counter()
            log["waits" if log["first"] else "first"] += t1 - t0
            yield item
            log["writing"] += time.perf_counter() - t1


def timed_bake(source: Path, out: Path) -> dict[str, float]:
    """Seconds of one whole bake and of its parts in the writing process."""
    bake_module.Ahead = TimedAhead
    try:
        t0 = time.perf_counter()
        usdhand.bake(str(source), str(out))
        whole = time.perf_counter() - t0
    finally:
        bake_module.Ahead = Ahead
    log = TimedAhead.log
    return {"bake: to the fork": log["fork"] - t0,
            "bake: fork to first ask": log["asked"] - log["fork"],
            "bake: first batch wait": log["first"], "bake: later waits": log["waits"],
            "bake: writing": log["writing"], "bake (whole)": whole}


def one_round(files: list[Path], bake_to: Path | None = None) -> dict[str, float]:
    """Seconds of each fixed cost, once (and of a whole bake into ``bake_to``)."""
    for f in files:
        if Sdf.Layer.Find(str(f)) is not None:
            raise RuntimeError(f"{f} is still open: the probe would be skipped")
    spent = {}
    t0 = time.perf_counter()
    stage = open_stage(files[0])
    spent["open_stage"] = time.perf_counter() - t0
    prim = find_rigged_mesh(stage, None)
    t0 = time.perf_counter()
    rig = check_rig_prim(prim, needs_pose=True)
    spent["check_rig_prim"] = time.perf_counter() - t0
    times = parse_frames(None, stage, prim)
    t0 = time.perf_counter()
    read_pose(prim, times, rig)
    spent["read_pose"] = time.perf_counter() - t0
    for name in rig.deformers:
        cls = registry.get(name)
        t0 = time.perf_counter()
        cls(rig)
        spent[f"stage {name}"] = time.perf_counter() - t0
    spent["stages (all)"] = sum(v for k, v in spent.items() if k.startswith("stage "))
    del prim, stage
    gc.collect()
    if bake_to is not None:
        spent.update(timed_bake(files[0], bake_to))
        gc.collect()
    return spent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--sizes", default="7500,30000")
    ap.add_argument("--keep", help="folder for the sample files (reused when present)")
    ap.add_argument("--bake", action="store_true", help="also time the whole bake")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        files = {n: build_files(folder, n) for n in sizes}
        out = {n: (Path(tmp) / f"baked{n}.usdc" if args.bake else None) for n in sizes}
        for n in sizes:  # warm-up: imports, USD's registries, numpy/scipy caches
            one_round(files[n], out[n])
        rounds: dict[int, list[dict[str, float]]] = {n: [] for n in sizes}
        for _ in range(args.rounds):
            for n in sizes:
                rounds[n].append(one_round(files[n], out[n]))
    keys = list(rounds[sizes[0]][0])
    print(f"fixed costs of one bake, median ms of {args.rounds} rounds (interleaved), "
          f"{FRAMES} frames, single-threaded")
    print(f"{'':<26}" + "".join(f"{n:>12,}" for n in sizes))
    for k in keys:
        print(f"{k:<26}" + "".join(f"{1e3 * np.median([r[k] for r in rounds[n]]):>12.1f}"
                                   for n in sizes))


if __name__ == "__main__":
    main()
