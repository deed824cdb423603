"""Whole processes: ``usdhand bake`` against a UsdSkel baking process, start-up included.

    .venv/bin/python benchmarks/bench_pipeline.py [--sizes 7500,30000,gltf:30000] [--frames 1200]
                                                  [--pairs 3] [--sources skel,angles]
                                                  [--gltf PATH] [--json PATH] [--keep DIR]

For each size it makes, in a temporary folder, a UsdSkel hand asset with a non-repeating
SkelAnimation of F frames (every DOF wanders inside its limits on incommensurate sines). A
plain size N is the sample hand at about N vertices, exported as a UsdSkel-bound mesh with LBS
weights from a rig of it; ``gltf:N`` is the skinned glTF hand of ``--gltf`` (default:
``webxr-generic-hand-right.glb`` in the test data folder, ``$USDHAND_TEST_DATA`` or
``shared/data`` beside the checkout; the size is skipped when there is none) split flat to
about N vertices (``subdivide.py``), its own skin weights blended onto the new points. The
benchmark rigs that file once (``usdhand.rig_file``: the rig is an over in a new layer that
sublayers the asset, so its skeleton binding and SkelAnimation stay bound), writes the same
poses as ``hand:pose:angles`` in a layer over the rig, and then times as separate processes,
in rounds of A B A' B (so A B A B ...):

* (A) ``usdhand bake RIG -o OUT.usdc``: the poses read from the SkelAnimation;
* (A') ``usdhand bake ANGLES -o OUT.usdc``: the same poses from ``hand:pose:angles``;
* (B) ``benchmarks/usdskel_baseline.py ASSET OUT.usdc``: a process that imports pxr, opens the
  UsdSkel asset, runs ``UsdSkel.BakeSkinning`` (points, normals, extent) over its time range
  and saves a new .usdc.

It prints per command the medians (and ranges) of wall-clock and CPU seconds (user + system,
the process and the children it waited for) and the largest peak RSS (the largest of the
process and its children), and the medians of the per-pair ratios A / B and A' / B (each A
against the B run right after it). ``--json PATH`` writes one object per size with keys
``vertices``, ``frames``, ``usdhand_wall_s``, ``usdhand_angles_wall_s``, ``usdskel_wall_s``,
``ratio_wall``, ``ratio_cpu`` (medians; ``ratio_*`` holds ``skel`` and ``angles``), ``kernels``
and the rest of the figures.

Threads are pinned as in ``bench_bake.py`` unless set beforehand: ``PXR_WORK_THREAD_LIMIT``,
``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS`` = 1 for every process; the
kernels are numpy (``USDHAND_NUMBA=0``, the default install) unless ``USDHAND_NUMBA`` is set.
usdhand's modules are compiled to bytecode first (as installing the wheel does), so the timed
processes do not pay compiling them when the checkout runs with ``PYTHONDONTWRITEBYTECODE``.
No assertions: run it on demand.
"""
from __future__ import annotations

import os

THREAD_VARS = ("PXR_WORK_THREAD_LIMIT", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
               "MKL_NUM_THREADS")
for _var in THREAD_VARS:
    os.environ.setdefault(_var, "1")
os.environ.setdefault("USDHAND_NUMBA", "0")  # the default install: no numba

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from pxr import Sdf, Usd  # noqa: E402
from subdivide import split_for, subdivide  # noqa: E402
from usdskel_baseline import write_usdskel_input  # noqa: E402

import usdhand  # noqa: E402
from usdhand.rig.pose import clamp_angles  # noqa: E402
from usdhand.usd.poseio import write_pose  # noqa: E402
from usdhand.usd.rigio import find_rigged_mesh  # noqa: E402

BASELINE = Path(__file__).with_name("usdskel_baseline.py")
SOURCES = ("skel", "angles")
INPUT = {"skel": "rig", "angles": "angles"}
"""The file each pose source bakes: the rig (its bound SkelAnimation) or the angles layer."""


def wandering_angles(table, frames: int, seed: int = 14) -> np.ndarray:
    """(frames, 25) angles that never repeat over ``frames``: each DOF is the middle of its
    limits plus three sines of incommensurate periods (40-400 frames), kept inside 5-95% of
    its range."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames, dtype=np.float64)[:, None]
    periods = rng.uniform(40.0, 400.0, (3, len(table.names))) * np.sqrt([[2.0], [3.0], [5.0]])
    phases = rng.uniform(0.0, 2 * np.pi, (3, len(table.names)))
    wave = sum(np.sin(2 * np.pi * t / periods[k] + phases[k]) for k in range(3)) / 3.0
    mid, half = (table.upper + table.lower) / 2, 0.45 * (table.upper - table.lower)
    return mid + half * wave


def default_gltf() -> Path:
    """The test data's skinned glTF hand: in ``$USDHAND_TEST_DATA`` when set, else in the
    ``shared/data`` folder beside the checkout (the tests' convention)."""
    env = os.environ.get("USDHAND_TEST_DATA")
    folder = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"
    return folder / "webxr-generic-hand-right.glb"


def prepare(size: str, frames: int, folder: Path, gltf: Path) -> dict:
    """The UsdSkel asset, its rig and the angles layer for ``size`` (``N`` or ``gltf:N``;
    files in ``folder``); returns their paths and the rig's vertex count."""
    kind, _, n = size.rpartition(":")
    base = folder / f"hand{kind}{n}"
    if kind == "gltf":
        source = usdhand.load_hand(str(gltf))
        asset = subdivide(source, split_for(source, int(n)))
    else:
        asset = usdhand.make_sample_hand(int(n))
    rig0 = usdhand.build_rig(asset)  # for the sample hand's LBS weights and the animation
    times = np.arange(1, frames + 1, dtype=np.float64)
    angles = clamp_angles(rig0.dofs, wandering_angles(rig0.dofs, frames))
    skel = Path(f"{base}_skel.usdc")
    write_usdskel_input(asset, rig0, angles, times, skel, own_skin=kind == "gltf")
    rig = Path(f"{base}_rig.usdc")
    report = usdhand.rig_file(str(skel), str(rig))
    posed = Path(f"{base}_angles.usdc")
    stage = Usd.Stage.Open(str(rig))
    prim = find_rigged_mesh(stage)
    layer = Sdf.Layer.CreateNew(str(posed))
    layer.subLayerPaths.append(rig.name)
    layer.startTimeCode, layer.endTimeCode = float(times[0]), float(times[-1])
    out = Usd.Stage.Open(layer)
    write_pose(out.OverridePrim(prim.GetPath()), angles, times)
    layer.Save()
    return {"hand": kind or "sample", "vertices": report.rig.n_points, "skel": skel,
            "rig": rig, "angles": posed, "out": Path(f"{base}_out.usdc")}


def usdhand_command() -> list[str]:
    """The ``usdhand`` console script beside this Python, else the CLI through ``-c``."""
    script = Path(sys.executable).with_name("usdhand")
    if script.exists():
        return [str(script)]
    found = shutil.which("usdhand")
    if found:
        return [found]
    return [sys.executable, "-c", "import sys; from usdhand.cli import main; sys.exit(main())"]


def compile_bytecode() -> str:
    """Compile usdhand's modules to bytecode, as ``pip install`` of the wheel does, so a
    checkout run with ``PYTHONDONTWRITEBYTECODE`` (or from a read-only tree) does not pay the
    compilation of every module in every timed process; returns what it did."""
    import compileall
    import importlib.util

    folders = []
    for name in ("usdhand", "usdhand.schemas", "usdhand.samples"):
        spec = importlib.util.find_spec(name)
        folders.extend(spec.submodule_search_locations or [])
    ok = all(compileall.compile_dir(f, quiet=1) for f in folders)
    return f"bytecode compiled in {', '.join(folders)}" if ok else "bytecode: compile failed"


def run(cmd: list[str], out: Path) -> dict:
    """Run ``cmd`` as a fresh process (``out`` removed first): wall and CPU seconds (its own
    and its waited-for children's) and peak RSS in MiB (the largest of them)."""
    out.unlink(missing_ok=True)
    with tempfile.TemporaryFile() as so, tempfile.TemporaryFile() as se:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=so, stderr=se)
        _, status, usage = os.wait4(proc.pid, 0)  # reaps it, with its resource usage
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        so.seek(0)
        se.seek(0)
        stdout, stderr = so.read(), se.read()
    if proc.returncode != 0 or not out.exists():
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{stderr.decode()[-2000:]}")
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime,
            "rss": usage.ru_maxrss / 1024, "stdout": stdout.decode().strip()}


def measure(case: dict, pairs: int, sources: tuple[str, ...]) -> dict:
    """``pairs`` rounds of (A B) per source: {"skel"|"angles"|"usdskel": [runs]} and the
    per-pair ratios."""
    bake = usdhand_command() + ["bake"]
    runs: dict[str, list[dict]] = {k: [] for k in (*sources, "usdskel")}
    ratios: dict[str, dict[str, list[float]]] = {s: {"wall": [], "cpu": []} for s in sources}
    for _ in range(pairs):
        for source in sources:
            a = run(bake + [str(case[INPUT[source]]), "-o", str(case["out"])], case["out"])
            b = run([sys.executable, str(BASELINE), str(case["skel"]), str(case["out"])],
                    case["out"])
            runs[source].append(a)
            runs["usdskel"].append(b)
            for key in ("wall", "cpu"):
                ratios[source][key].append(a[key] / b[key])
    return {"runs": runs, "ratios": ratios}


def summarize(case: dict, frames: int, measured: dict) -> dict:
    runs, ratios = measured["runs"], measured["ratios"]

    def med(name: str, key: str) -> float | None:
        return float(np.median([r[key] for r in runs[name]])) if runs.get(name) else None

    def spread(name: str, key: str) -> list[float] | None:
        vals = [r[key] for r in runs.get(name, [])]
        return [min(vals), max(vals)] if vals else None

    sample = next(r["stdout"] for s in SOURCES for r in runs.get(s, []))
    row = {"hand": case.get("hand", "sample"), "vertices": case["vertices"], "frames": frames,
           "pairs": len(runs["usdskel"]),
           "usdhand_wall_s": med("skel", "wall"), "usdhand_angles_wall_s": med("angles", "wall"),
           "usdskel_wall_s": med("usdskel", "wall"),
           "ratio_wall": {s: float(np.median(r["wall"])) for s, r in ratios.items()},
           "ratio_cpu": {s: float(np.median(r["cpu"])) for s, r in ratios.items()},
           "kernels": "numba" if "numba kernels" in sample else "numpy",
           "usdhand_cpu_s": med("skel", "cpu"), "usdhand_angles_cpu_s": med("angles", "cpu"),
           "usdskel_cpu_s": med("usdskel", "cpu"),
           "peak_rss_mib": {k: max(r["rss"] for r in v) for k, v in runs.items() if v},
           "ranges": {k: {"wall": spread(k, "wall"), "cpu": spread(k, "cpu")}
                      for k, v in runs.items() if v},
           "ratio_wall_ranges": {s: [min(r["wall"]), max(r["wall"])]
                                 for s, r in ratios.items()}}
    return row


def print_rows(rows: list[dict]) -> None:
    print(f"{'hand':<6} {'vertices':>8} {'frames':>6} {'command':<24} {'wall s':>7} {'range':>13} "
          f"{'cpu s':>7} {'range':>13} {'RSS MiB':>8} {'wall/B':>7} {'range':>11} "
          f"{'cpu/B':>6}")
    names = {"skel": "A  usdhand (SkelAnim)", "angles": "A' usdhand (angles)",
             "usdskel": "B  UsdSkel process"}
    for r in rows:
        for key in ("skel", "angles", "usdskel"):
            rng = r["ranges"].get(key)
            if rng is None:
                continue
            w = {"skel": r["usdhand_wall_s"], "angles": r["usdhand_angles_wall_s"],
                 "usdskel": r["usdskel_wall_s"]}[key]
            c = {"skel": r["usdhand_cpu_s"], "angles": r["usdhand_angles_cpu_s"],
                 "usdskel": r["usdskel_cpu_s"]}[key]
            ratio = (f"{r['ratio_wall'][key]:>7.2f} "
                     f"{r['ratio_wall_ranges'][key][0]:>5.2f}-"
                     f"{r['ratio_wall_ranges'][key][1]:<5.2f} {r['ratio_cpu'][key]:>6.2f}"
                     if key in r["ratio_wall"] else "")
            print(f"{r['hand']:<6} {r['vertices']:>8,} {r['frames']:>6} {names[key]:<24} {w:>7.2f} "
                  f"{rng['wall'][0]:>6.2f}-{rng['wall'][1]:<6.2f} {c:>7.2f} "
                  f"{rng['cpu'][0]:>6.2f}-{rng['cpu'][1]:<6.2f} "
                  f"{r['peak_rss_mib'][key]:>8.0f} {ratio}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="7500,30000,gltf:30000",
                    help="vertex counts: N for the sample hand, gltf:N for the --gltf hand")
    ap.add_argument("--gltf", type=Path, default=default_gltf(),
                    help="the skinned glTF hand of the gltf:N sizes")
    ap.add_argument("--frames", type=int, default=1200)
    ap.add_argument("--pairs", type=int, default=3, help="A/B pairs per source (>= 3)")
    ap.add_argument("--sources", default="skel,angles",
                    help="pose sources to bake: skel (SkelAnimation), angles (hand:pose:angles)")
    ap.add_argument("--json", help="write the figures as a JSON list, one object per size")
    ap.add_argument("--keep", help="make (or reuse) the inputs in this folder and keep them")
    args = ap.parse_args()
    sources = tuple(s for s in args.sources.split(",") if s)
    if not sources or any(s not in SOURCES for s in sources):
        sys.exit(f"--sources {args.sources!r}: choose from {', '.join(SOURCES)}")
    print("threads: " + ", ".join(f"{v}={os.environ[v]}" for v in THREAD_VARS)
          + f"; USDHAND_NUMBA={os.environ['USDHAND_NUMBA']}; numpy {np.__version__}, "
          f"usd-core {'.'.join(map(str, Usd.GetVersion()))}; {os.cpu_count()} CPUs; "
          f"usdhand: {' '.join(usdhand_command())}")
    print(compile_bytecode())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep) if args.keep else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for size in (s for s in args.sizes.split(",") if s):
            if size.startswith("gltf:") and not args.gltf.is_file():
                print(f"{size}: skipped, no glTF hand at {args.gltf}")
                continue
            case_file = folder / f"hand{size.replace(':', '')}_{args.frames}.json"
            if case_file.exists():
                case = {k: Path(v) if k not in ("vertices", "hand") else v
                        for k, v in json.loads(case_file.read_text()).items()}
            else:
                t0 = time.perf_counter()
                case = prepare(size, args.frames, folder, args.gltf)
                print(f"prepared {case['vertices']:,} vertices x {args.frames} frames in "
                      f"{time.perf_counter() - t0:.0f} s", flush=True)
                case_file.write_text(json.dumps({k: str(v) if isinstance(v, Path) else v
                                                 for k, v in case.items()}))
            rows.append(summarize(case, args.frames, measure(case, args.pairs, sources)))
            print_rows(rows[-1:])
            sys.stdout.flush()
    print("(medians of whole processes; wall/B and cpu/B are medians of per-pair ratios, "
          "each A against the B run right after it; CPU = user + system of the process and "
          "its children; RSS = the largest peak of them)")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
