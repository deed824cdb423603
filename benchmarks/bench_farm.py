"""The farm bake against the single-process bake: wall time, per-chunk overhead, file sizes.

    .venv/bin/python benchmarks/bench_farm.py [--vertices 7500] [--frames 2400]
                                              [--chunks 100,300,600] [--workers 1,2]
                                              [--rounds 1] [--keep DIR]

On the sample hand (rigged, the wave preset over ``--frames`` frames) it runs, each in a fresh
process (so every figure includes Python's start, the imports, the input's reading and, for
the farm, the LocalCluster's start), round by round:

* ``plain 1p``: ``usdhand bake`` in one process (``USDHAND_BAKE_PROCESSES=1``),
* ``plain``: ``usdhand bake`` as it runs by default (a writer and forked deforming children),
* ``local:W / N``: the farm bake on a LocalCluster of W worker processes (one thread each),
  ``--chunk-frames N``, into a clip set.

It prints the median wall seconds, the speed-up over ``plain 1p`` and over ``local:1`` of
the same chunk size, and for the farm runs where the time goes: from the call to the tasks'
submission (``ready``: reading and checking the input here while the LocalCluster starts,
whichever is longer), from submission to the first task's start (``start``), a worker's idle time
between two tasks (``gap``), reading the input and rig (``read``) and building the stages
(``stages``), summed over the workers (each does it once), deforming and writing one
chunk's frames (``chunk``, mean), and the stitch; then the
file sizes of the plain layer and the clip set (clips, topology, manifest, stitched layer).
Threads are pinned to one per process (BLAS, USD). No assertions: run it on demand, on an
idle machine.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "PXR_WORK_THREAD_LIMIT"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def build_input(folder: Path, vertices: int, frames: int) -> Path:
    """hand.usdc <- rig.usdc <- wave.usdc, ``frames`` frames of the wave preset."""
    import usdhand  # lazy: the parent builds the input, the children only bake

    anim = folder / f"wave_{vertices}_{frames}.usdc"
    if not anim.exists():
        usdhand.write_sample(usdhand.make_sample_hand(vertices), str(folder / "hand.usdc"))
        usdhand.rig_file(str(folder / "hand.usdc"), str(folder / "rig.usdc"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            usdhand.animate_file(str(folder / "rig.usdc"), "wave", str(anim),
                                 frames=f"1:{frames}")
    return anim


def child(argv: list[str]) -> None:
    """One run, in this fresh process: print its figures as JSON."""
    kind, anim, out = argv[:3]
    t0 = time.perf_counter()
    warnings.simplefilter("ignore")
    if kind == "plain":
        import usdhand

        usdhand.bake(anim, out)
        print(json.dumps({"bake": time.perf_counter() - t0}))
        return
    workers, chunk = int(argv[3]), int(argv[4])
    from usdhand.farm.cluster import start_worker_server

    start_worker_server(f"local:{workers}")  # as `usdhand bake` does, before the imports
    from usdhand.farm import bake

    t_import = time.perf_counter()
    (report,) = bake(anim, out, chunk_frames=chunk, cluster=f"local:{workers}")
    t_bake = time.perf_counter()
    tasks = report.tasks
    print(json.dumps({
        "import": t_import - t0, "bake": t_bake - t_import,
        "ready": report.submitted - (time.time() - (t_bake - t_import)), "chunks": len(tasks),
        "start": min(t.started for t in tasks) - report.submitted, "gap": _gap(tasks),
        "read": sum(t.read for t in tasks), "stages": sum(t.stages for t in tasks),
        "work": statistics.mean(t.work for t in tasks), "stitch": report.stitch_seconds,
    }))


def _gap(tasks) -> float:
    """Mean seconds a worker idles between the end of one task and the start of its next
    (the scheduler's round trip, the result's return)."""
    gaps = []
    for pid in {t.pid for t in tasks}:
        mine = sorted((t for t in tasks if t.pid == pid), key=lambda t: t.started)
        gaps += [b.started - (a.started + a.read + a.stages + a.work)
                 for a, b in zip(mine, mine[1:])]
    return statistics.mean(gaps) if gaps else 0.0


def run(args: list[str], env: dict[str, str]) -> tuple[float, dict]:
    """Wall seconds of one child run, and what it printed."""
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, __file__, "--child", *args], env=env,
                          capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if done.returncode:
        raise SystemExit(f"bench_farm: {' '.join(args)} failed:\n{done.stderr}")
    return wall, json.loads(done.stdout.strip().splitlines()[-1])


def sizes(out: Path) -> int:
    """Bytes of an output and everything it names beside it (clips, topology, manifest)."""
    total = out.stat().st_size
    for extra in (out.with_suffix(".clips"),):
        if extra.is_dir():
            total += sum(p.stat().st_size for p in extra.iterdir())
    for side in (out.with_name(out.stem + ".topology.usda"),
                 out.with_name(out.stem + ".manifest.usda")):
        if side.is_file():
            total += side.stat().st_size
    return total


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2:])
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vertices", type=int, default=7500)
    ap.add_argument("--frames", type=int, default=2400)
    ap.add_argument("--chunks", default="100,300,600")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--keep", help="folder for the input and outputs (default: a temporary)")
    a = ap.parse_args()
    folder = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="bench_farm."))
    folder.mkdir(parents=True, exist_ok=True)
    anim = str(build_input(folder, a.vertices, a.frames))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    runs: list[tuple[str, list[str], dict[str, str], Path]] = [
        ("plain 1p", ["plain", anim, str(folder / "plain1p.usdc")],
         dict(env, USDHAND_BAKE_PROCESSES="1"), folder / "plain1p.usdc"),
        ("plain", ["plain", anim, str(folder / "plain.usdc")], env, folder / "plain.usdc"),
    ]
    for w in (int(x) for x in a.workers.split(",")):
        for n in (int(x) for x in a.chunks.split(",")):
            out = folder / f"farm_w{w}_c{n}.usda"
            runs.append((f"local:{w} / {n}", ["farm", anim, str(out), str(w), str(n)], env,
                         out))
    walls: dict[str, list[float]] = {name: [] for name, *_ in runs}
    details: dict[str, list[dict]] = {name: [] for name, *_ in runs}
    for _ in range(a.rounds):
        for name, args, e, out in runs:
            shutil.rmtree(out.with_suffix(".clips"), ignore_errors=True)  # no resuming
            wall, info = run(args, e)
            walls[name].append(wall)
            details[name].append(info)
    med = {name: statistics.median(v) for name, v in walls.items()}
    print(f"{a.vertices:,} vertices, {a.frames:,} frames, {os.cpu_count()} CPUs, "
          f"{a.rounds} round(s); seconds (medians)")
    print(f"{'run':>16} {'wall':>7} {'x 1p':>6} {'x l:1':>6} {'ready':>6} {'start':>6} {'gap':>6} "
          f"{'read':>6} {'stages':>7} {'chunk':>6} {'stitch':>7} {'MiB':>7}")
    for name, _args, _e, out in runs:
        d = {k: statistics.median(x[k] for x in details[name]) for k in details[name][0]}
        same = name.replace("local:2", "local:1") if name.startswith("local:2") else None
        vs1 = f"{med[same] / med[name]:6.2f}" if same in med else f"{'':>6}"
        farm = (f"{d['ready']:6.2f} {d['start']:6.2f} {d['gap']:6.3f} {d['read']:6.2f} "
                f"{d['stages']:7.2f} {d['work']:6.2f} {d['stitch']:7.2f}" if "ready" in d
                else f"{'':>6} {'':>6} {'':>6} {'':>6} {'':>7} {'':>6} {'':>7}")
        print(f"{name:>16} {med[name]:7.2f} {med['plain 1p'] / med[name]:6.2f} {vs1} {farm} "
              f"{sizes(out) / 2**20:7.1f}")
    if not a.keep:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
