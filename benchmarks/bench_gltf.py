"""glTF import on hostile node graphs: time of ``read_gltf`` for a parent chain of N nodes
above the sample hand's joints (a walk that was once quadratic in N), with one joint
renamed (so every chain node is a joint candidate) or none.

    .venv/bin/python benchmarks/bench_gltf.py [--nodes 1000,2000,4000,20000] [--rounds 3]

Prints the median of interleaved rounds per size, and seconds per 1,000 nodes (flat when the
work is linear). Uses the glTF writer of tests/ (tests/gltf_hostile.py).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from gltf_hostile import chain_doc, pack, sample_doc  # noqa: E402

from usdhand.io.gltf import GltfError, read_gltf  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", default="1000,2000,4000,20000")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    sizes = [int(n) for n in args.nodes.split(",")]
    doc, blob = sample_doc()
    with tempfile.TemporaryDirectory() as tmp:
        files = {(n, r): pack(Path(tmp) / f"chain{n}_{r}.glb",
                              chain_doc(doc, n, "index_tip" if r else None), blob)
                 for n in sizes for r in (False, True)}
        times: dict = {key: [] for key in files}
        for _ in range(args.rounds):
            for key, path in files.items():
                t = time.perf_counter()
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        read_gltf(path)
                except GltfError:  # the renamed joint: "misses canonical joint(s)"
                    pass
                times[key].append(time.perf_counter() - t)
    print(f"{'chain nodes':>12} {'renamed':>8} {'read_gltf s':>12} {'s per 1k nodes':>15}")
    for (n, renamed), ts in times.items():
        med = statistics.median(ts)
        print(f"{n:>12,} {'yes' if renamed else 'no':>8} {med:>12.3f} {med / n * 1000:>15.4f}")


if __name__ == "__main__":
    main()
