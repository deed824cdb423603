"""usdhand's deformer and bake against UsdSkel.BakeSkinning (C++ linear blend skinning).

    .venv/bin/python benchmarks/bench_bake.py [--quick] [--json PATH] [--sizes 1500,7500,...]
                                              [--frames 120] [--rounds 5]

For the sample hand at each size and the fist animation it times, in ONE process and
interleaved round by round: (a) the deformer alone, per stage (every stage of the default
stack, plus the posing of the skeleton, on one thread) and for the whole stack (on
``deform_threads()`` threads and on one); (b) ``usdhand.bake`` to a .usdc layer (points +
normals + extent, written), as it runs by default (deforming in a forked child process while
the main one computes normals and writes, usdhand.ahead) and with
``USDHAND_BAKE_PROCESSES=1`` (everything in one process, one thread); (c)
``UsdSkel.BakeSkinning`` of the same mesh, skeleton and animation (a SkelAnimation of the
rig's posed joints, LBS weights = the rig's sweep weights given to the joint of the key
nearest each bound t) into a .usdc layer, saved. Both read .usdc inputs, and both bakes
include opening the input and writing a new file; (d) the write floor: the points, normals
and extent of usdhand's bake (the attributes UsdSkel writes), already computed, written to a
new .usdc layer through the same pxr calls the bake makes (Vt conversion, SetTimeSample in a
change block, a save per batch; also split into the three), which no deformer can undercut.
It prints ms per frame (median of rounds), ns per vertex per frame, the peak memory a
usdhand bake allocates in numpy (tracemalloc, in an untimed warm-up bake) and the ratio
usdhand / UsdSkel (the median of the per-round ratios: absolute times on shared machines
move by up to 40% between runs).
``--quick``: 7,500 and 30,000 vertices, 3 rounds. ``--memory N:F`` bakes N vertices x F
frames in a fresh child process and prints that process's peak RSS instead. Threads are
pinned to 1 (printed) unless set beforehand; the kernels are numpy unless
``USDHAND_NUMBA=1`` is set (printed).
"""
from __future__ import annotations

import os

THREAD_VARS = ("PXR_WORK_THREAD_LIMIT", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
               "MKL_NUM_THREADS")
for _var in THREAD_VARS:
    os.environ.setdefault(_var, "1")
# one kernel path for every size (a bake picks numba by itself from 4 million vertex-frames
# when the variable is unset): numpy unless USDHAND_NUMBA=1 is given
os.environ.setdefault("USDHAND_NUMBA", "0")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from pxr import Sdf, Usd  # noqa: E402
from usdskel_baseline import usdskel_bake, write_usdskel_input  # noqa: E402

import usdhand  # noqa: E402
from usdhand import ahead  # noqa: E402
from usdhand.deformers.stack import BATCH, DeformerStack, deform_threads  # noqa: E402
from usdhand.geometry.kernels import backend as kernels  # noqa: E402
from usdhand.rig.pose import clamp_angles, pose_skeleton  # noqa: E402
from usdhand.rig.presets import preset_angles  # noqa: E402
from usdhand.stages.base import FrameBatch  # noqa: E402
from usdhand.usd.vtarray import vec3f_array  # noqa: E402


def stage_times(stack: DeformerStack, angles: np.ndarray) -> dict[str, float]:
    """Seconds spent posing the skeleton and in each stage over all frames (batched)."""
    spent = dict.fromkeys(["pose", *stack.names], 0.0)
    rest = stack.rig.rest_points
    for start in range(0, len(angles), BATCH):
        a = angles[start:start + BATCH]
        t0 = time.perf_counter()
        rot, trans = pose_skeleton(stack.rig, a)
        spent["pose"] += time.perf_counter() - t0
        fb = FrameBatch(a, rot, trans, np.broadcast_to(rest, (len(a),) + rest.shape))
        for name, stage in zip(stack.names, stack.stages):
            t0 = time.perf_counter()
            fb.points = stage.deform(fb)
            spent[name] += time.perf_counter() - t0
    return spent


def prepare(n: int, frames: int, tmp: Path) -> dict:
    asset = usdhand.make_sample_hand(n)
    base = tmp / f"hand{n}"
    usdhand.write_sample(asset, f"{base}.usdc")
    rigged = usdhand.rig_file(f"{base}.usdc", f"{base}_rig.usdc")
    usdhand.animate_file(f"{base}_rig.usdc", "fist", f"{base}_fist.usdc", frames=f"1:{frames}")
    rig = rigged.rig
    times = np.arange(1, frames + 1, dtype=np.float64)
    angles = clamp_angles(rig.dofs, preset_angles("fist", frames))
    write_usdskel_input(asset, rig, angles, times, Path(f"{base}_skel.usdc"))
    # warm-up (numba's cache), and the numpy memory of a bake (tracemalloc slows the code it
    # traces, so this run is not timed)
    os.environ["USDHAND_BAKE_PROCESSES"] = "1"  # all of the bake's numpy in this process
    tracemalloc.start()
    usdhand.bake(f"{base}_fist.usdc", f"{base}_baked.usdc")
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    os.environ.pop("USDHAND_BAKE_PROCESSES")
    written = read_back(Path(f"{base}_baked.usdc"), rigged.prim)
    stack = DeformerStack(rig)
    _ = stack.stages  # built now, not in the first timed round
    return {"rig": rig, "angles": angles, "times": times, "base": base,
            "stack": stack, "bake_peak_mib": peak, "written": written}


def read_back(path: Path, prim_path: str) -> dict[str, tuple]:
    """The baked mesh's points, normals and extent: {name: (type name, (F, n, 3) float32)}."""
    stage = Usd.Stage.Open(str(path))
    prim = stage.GetPrimAtPath(prim_path)
    out = {}
    for name in ("points", "normals", "extent"):
        attr = prim.GetAttribute(name)
        if attr and attr.GetNumTimeSamples():
            frames = [np.asarray(attr.Get(t)) for t in attr.GetTimeSamples()]
            out[name] = (attr.GetTypeName(), np.ascontiguousarray(frames, dtype=np.float32))
    return out


def write_floor(written: dict[str, tuple], times: np.ndarray, out: Path) -> dict[str, float]:
    """Write precomputed samples as the bake does: one Vt array per array and frame
    (:func:`~usdhand.usd.vtarray.vec3f_array`), SetTimeSample in a change block, a save per
    batch of frames. Returns the seconds spent in each of the three."""
    layer = Sdf.Layer.CreateNew(str(out), args={"format": "usdc"})
    prim = Sdf.CreatePrimInLayer(layer, "/Hand/Mesh")
    paths = {name: Sdf.AttributeSpec(prim, name, type_name).path
             for name, (type_name, _) in written.items()}
    spent = dict.fromkeys(("vt", "set", "save"), 0.0)
    for start in range(0, len(times), BATCH):
        frames = range(start, min(start + BATCH, len(times)))
        t0 = time.perf_counter()
        arrays = [[(paths[name], vec3f_array(values[f])) for name, (_, values)
                   in written.items()] for f in frames]
        t1 = time.perf_counter()
        with Sdf.ChangeBlock():
            for f, row in zip(frames, arrays):
                for path, array in row:
                    layer.SetTimeSample(path, float(times[f]), array)
        t2 = time.perf_counter()
        layer.Save()
        t3 = time.perf_counter()
        for key, dt in (("vt", t1 - t0), ("set", t2 - t1), ("save", t3 - t2)):
            spent[key] += dt
    return spent


def measure_round(case: dict) -> dict:
    base, frames = case["base"], len(case["times"])
    stack, angles = case["stack"], case["angles"]
    out = {}
    for key, threads in (("deform", None), ("deform1", 1)):  # default threads / one
        t0 = time.perf_counter()
        for _ in stack.batches(angles, threads=threads):
            pass
        out[key] = time.perf_counter() - t0
    out.update({f"stage:{k}": v for k, v in stage_times(stack, angles).items()})
    for old in (Path(f"{base}_baked.usdc"), Path(f"{base}_skelbaked.usdc")):
        old.unlink(missing_ok=True)  # both bakes write a new file
    for key, procs in (("bake", "2"), ("bake1", "1")):  # deforming in a child / in-process
        Path(f"{base}_baked.usdc").unlink(missing_ok=True)
        os.environ["USDHAND_BAKE_PROCESSES"] = procs
        t0 = time.perf_counter()
        usdhand.bake(f"{base}_fist.usdc", f"{base}_baked.usdc")
        out[key] = time.perf_counter() - t0
    os.environ.pop("USDHAND_BAKE_PROCESSES")

    t0 = time.perf_counter()
    usdskel_bake(Path(f"{base}_skel.usdc"), Path(f"{base}_skelbaked.usdc"), case["times"])
    out["usdskel"] = time.perf_counter() - t0
    floor = Path(f"{base}_floor.usdc")
    floor.unlink(missing_ok=True)
    t0 = time.perf_counter()
    parts = write_floor(case["written"], case["times"], floor)
    out["floor"] = time.perf_counter() - t0
    out.update({f"floor:{k}": v for k, v in parts.items()})
    out["frames"] = frames
    return out


def summarize(n_vertices: int, rounds: list[dict], peak_mib: float) -> dict:
    frames = rounds[0]["frames"]

    def ms(key: str) -> float:
        return 1e3 * float(np.median([r[key] for r in rounds])) / frames

    row = {"vertices": n_vertices, "frames": frames, "rounds": len(rounds),
           "deform_ms_per_frame": ms("deform"),
           "deform_threads": deform_threads(n_vertices * min(BATCH, frames)),
           "deform_one_thread_ms_per_frame": ms("deform1"), "bake_ms_per_frame": ms("bake"),
           "usdskel_bake_ms_per_frame": ms("usdskel"),
           "ratio_bake_vs_usdskel": float(np.median([r["bake"] / r["usdskel"]
                                                     for r in rounds])),
           "bake_one_process_ms_per_frame": ms("bake1"),
           "ratio_bake_one_process_vs_usdskel": float(np.median([r["bake1"] / r["usdskel"]
                                                                 for r in rounds])),

           "write_floor_ms_per_frame": ms("floor"),
           "ratio_write_floor_vs_usdskel": float(np.median([r["floor"] / r["usdskel"]
                                                            for r in rounds])),
           "write_floor_parts_ms_per_frame": {k[6:]: ms(k) for k in rounds[0]
                                              if k.startswith("floor:")},
           "bake_peak_numpy_mib": peak_mib,
           "stages_ms_per_frame": {k[6:]: ms(k) for k in rounds[0] if k.startswith("stage:")},
           "ratio_stage_vs_usdskel": {k[6:]: float(np.median([r[k] / r["usdskel"]
                                                               for r in rounds]))
                                      for k in rounds[0] if k.startswith("stage:")}}
    row["deform_fps"] = 1e3 / row["deform_ms_per_frame"]
    row["deform_one_thread_fps"] = 1e3 / row["deform_one_thread_ms_per_frame"]
    row["ns_per_vertex_frame"] = {
        k: 1e6 * row[f"{k}_ms_per_frame"] / n_vertices for k in ("deform", "bake", "usdskel_bake")}
    return row


def print_table(rows: list[dict]) -> None:
    stages = list(rows[0]["stages_ms_per_frame"])
    head = (f"{'vertices':>8} {'deform':>8} {'fps':>7} {'fps 1t':>7} "
            + " ".join(f"{s:>8}" for s in stages)
            + f" {'bake':>8} {'usdskel':>8} {'ratio':>6} {'bake 1p':>8} {'ratio 1p':>8}"
            f" {'sweep/sk':>8} {'write':>7} {'write/sk':>8}"
            f" {'ns/v/f':>7} {'sk ns/v':>7} {'np MiB':>7}")
    print(head)
    threads = "/".join(str(r["deform_threads"]) for r in rows)
    print(f"  (deform = the whole stack on {threads} threads, fps 1t = on one; "
          "ms per frame, median of rounds; ratio = usdhand bake / UsdSkel bake and "
          "1p = usdhand bake deforming in-process (USDHAND_BAKE_PROCESSES=1); "
          "sweep/sk = sweep stage / UsdSkel bake, write/sk = write floor / UsdSkel bake, "
          "medians of per-round ratios; write = the bake's points, normals and extent, "
          "precomputed, written through pxr; "
          "ns/v/f = usdhand bake per vertex per frame; np MiB = numpy peak in the bake)")
    for r in rows:
        st = " ".join(f"{r['stages_ms_per_frame'][s]:>8.3f}" for s in stages)
        sweep = r["ratio_stage_vs_usdskel"].get("sweep", float("nan"))
        print(f"{r['vertices']:>8,} {r['deform_ms_per_frame']:>8.3f} {r['deform_fps']:>7.0f} "
              f"{r['deform_one_thread_fps']:>7.0f} "
              f"{st} {r['bake_ms_per_frame']:>8.3f} {r['usdskel_bake_ms_per_frame']:>8.3f} "
              f"{r['ratio_bake_vs_usdskel']:>6.2f} {r['bake_one_process_ms_per_frame']:>8.3f} "
              f"{r['ratio_bake_one_process_vs_usdskel']:>8.2f} {sweep:>8.2f} "
              f"{r['write_floor_ms_per_frame']:>7.3f} {r['ratio_write_floor_vs_usdskel']:>8.2f} "
              f"{r['ns_per_vertex_frame']['bake']:>7.1f} "
              f"{r['ns_per_vertex_frame']['usdskel_bake']:>7.1f} "
              f"{r['bake_peak_numpy_mib']:>7.1f}")


def print_floor_parts(rows: list[dict]) -> None:
    """Where the write floor goes: Vt arrays, SetTimeSample, saves (ms per frame)."""
    parts = rows[0]["write_floor_parts_ms_per_frame"]
    print("write floor, ms per frame: " + "; ".join(
        f"{r['vertices']:,}: " + ", ".join(f"{k} {r['write_floor_parts_ms_per_frame'][k]:.3f}"
                                          for k in parts) for r in rows))


def memory_child(spec: str) -> None:
    """``prepare:N:F:DIR`` writes the inputs; ``bake:DIR`` bakes them and prints the peak RSS
    of this (fresh) process, so the figure is the bake's own."""
    step, *rest = spec.split(":")
    if step == "prepare":
        n, frames, folder = int(rest[0]), int(rest[1]), Path(rest[2])
        base = folder / "hand"
        usdhand.write_sample(usdhand.make_sample_hand(n), f"{base}.usdc")
        usdhand.rig_file(f"{base}.usdc", f"{base}_rig.usdc")
        usdhand.animate_file(f"{base}_rig.usdc", "fist", f"{base}_fist.usdc",
                             frames=f"1:{frames}")
        return
    base = Path(rest[0]) / "hand"
    t0 = time.perf_counter()
    rep = usdhand.bake(f"{base}_fist.usdc", f"{base}_baked.usdc")
    spent = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    size = Path(f"{base}_baked.usdc").stat().st_size / 2**20
    print(f"bake {rep.vertices:,} vertices x {rep.frames} frames: {spent:.1f} s "
          f"({1e3 * spent / rep.frames:.2f} ms/frame), output {size:,.0f} MiB, peak RSS of "
          f"the baking process {peak:,.0f} MiB, of its deforming child {child:,.0f} MiB "
          "(shared pages counted in both)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="7,500 and 30,000 vertices, 3 rounds")
    ap.add_argument("--sizes", default="1500,7500,30000,120000")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--json", help="write the figures as a JSON list, one object per size")
    ap.add_argument("--memory", metavar="N:F", help="peak RSS of one N-vertex, F-frame bake")
    ap.add_argument("--memory-child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.memory_child:
        memory_child(args.memory_child)
        return
    print("threads: " + ", ".join(f"{v}={os.environ[v]}" for v in THREAD_VARS)
          + f"; kernels: {kernels.backend()}; usdhand bake deforms in a forked child: "
          f"{ahead.parallel()}; numpy {np.__version__}, "
          f"usd-core {'.'.join(map(str, Usd.GetVersion()))}; {os.cpu_count()} CPUs")
    if args.memory:
        with tempfile.TemporaryDirectory() as d:
            for step in (f"prepare:{args.memory}:{d}", f"bake:{d}"):
                subprocess.run([sys.executable, __file__, "--memory-child", step], check=True)
        return
    sizes = [7500, 30000] if args.quick else [int(s) for s in args.sizes.split(",")]
    rounds = 3 if args.quick else args.rounds
    with tempfile.TemporaryDirectory() as d:
        cases = {n: prepare(n, args.frames, Path(d)) for n in sizes}
        results: dict[int, list[dict]] = {n: [] for n in sizes}
        for _ in range(rounds):  # interleaved: every size and method once per round
            for n in sizes:
                results[n].append(measure_round(cases[n]))
        rows = [summarize(cases[n]["rig"].n_points, results[n], cases[n]["bake_peak_mib"])
                for n in sizes]
    print(f"{args.frames} frames of the fist, sample hand, {rounds} rounds, stack "
          f"{','.join(cases[sizes[0]]['stack'].names)}")
    print_table(rows)
    print_floor_parts(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
