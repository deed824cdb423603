"""The farm bake: inputs cut into frame ranges, each baked by one task into its own clip
layer, then stitched into a clip set (or flattened into one plain layer).

Nothing is half-visible: a clip layer is renamed into place whole, with the content key of
what it was baked from (:func:`~usdhand.farm.chunks.source_key` and its frame range); the
stitched output is written only when every clip of its set is complete, and an earlier
output of the same name is removed before any of its clips is rebaked. A rerun keeps the
clips whose key matches and bakes the others. A task that fails (or whose worker dies) is
retried by Dask; one that fails for good fails the bake, naming the input and frame range,
and that input gets no output (the others still do).
"""
from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from usdhand.errors import is_user_error
from usdhand.farm.chunks import (
    Bake,
    Chunk,
    ChunkDone,
    bake_chunk,
    bake_kernels,
    chunk_name,
    clip_files,
    frame_ranges,
    is_ours,
    source_key,
    stored_key,
)
from usdhand.farm.cluster import FarmError, connecting, run_tasks, start_worker_server
from usdhand.farm.stitch import flatten as flatten_clips
from usdhand.farm.stitch import side_layers, stitch
from usdhand.fileio.atomic import remove_stale_temps
from usdhand.frames import MAX_FRAMES
from usdhand.usd.bake import BakeSource
from usdhand.usd.stage import check_output_path, layer_paths, open_stage

RETRIES = 2
"""Times Dask runs a failed task again before the bake fails."""


@dataclass
class FarmReport:
    """One input's farm bake."""

    output: Path
    prim: str
    frames: int
    vertices: int
    deformers: list[str]
    clips: Path | None
    """The folder of its clip layers (None: a plain layer, baked whole)."""
    chunks: int
    """Tasks of this input (clip layers, or 1 for a whole bake)."""
    kept: int = 0
    """Clip layers an earlier run had completed, kept."""
    tasks: list[ChunkDone] = field(default_factory=list)
    submitted: float = 0.0
    """When its tasks were handed to the cluster (``time.time()``)."""
    stitch_seconds: float = 0.0


@dataclass
class _Plan:
    src: BakeSource
    output: Path
    clips: Path | None
    chunks: list[Chunk]
    todo: list[Chunk]
    report: FarmReport
    failed: list[tuple[Chunk, BaseException]] = field(default_factory=list)


def bake(inputs: str | os.PathLike | Sequence[str | os.PathLike],
         output: str | os.PathLike | None = None, *, outdir: str | os.PathLike | None = None,
         chunk_frames: int | None = None, cluster: str | None = None, client: Any = None,
         clips_dir: str | os.PathLike | None = None, flatten: bool = False,
         frames: str | None = None, deformers: list[str] | None = None,
         prim_path: str | None = None, max_frames: int = MAX_FRAMES, retries: int = RETRIES,
         progress: Callable[[int, int], None] | None = None,
         connect_timeout: float | None = None) -> list[FarmReport]:
    """Bake ``inputs`` (one file, or several with ``outdir``) as one set of tasks.

    ``chunk_frames`` N: each task bakes N frames into a clip layer under ``OUT.clips/`` (or
    ``clips_dir``), stitched into a clip set at the output (``flatten``: one plain layer
    instead); without it each input is one task writing a plain bake. The tasks run on
    ``client`` (a ``dask.distributed.Client``), else on ``cluster`` (``local[:WORKERS]`` or
    ``tcp://HOST:PORT``; it has ``connect_timeout`` seconds to answer), else here one after
    the other. With ``outdir`` the outputs are
    ``DIR/<input stem>.baked.usda`` (clip sets) or ``.baked.usdc`` (plain layers).
    """
    names = [inputs] if isinstance(inputs, (str, os.PathLike)) else list(inputs)
    outputs = _outputs([str(n) for n in names], output, outdir, chunk_frames, flatten)
    _check_options(len(names), chunk_frames, clips_dir, flatten, retries)
    start_worker_server(cluster if client is None else None)
    stages = [open_stage(str(i)) for i in names]  # before any thread runs: the probe forks
    with connecting(cluster if client is None else None, connect_timeout) as connected:
        plans = [_plan(s, str(i), o, chunk_frames, clips_dir, flatten, frames, deformers,
                       prim_path, max_frames) for s, i, o in zip(stages, names, outputs)]
        _prepare_folders(plans)
        todo = [c for p in plans for c in p.todo]
        by_input = {id(c): p for p in plans for c in p.todo}
        if todo:
            runner = client if client is not None else connected()
            for plan in plans:
                plan.report.submitted = time.time()
            for chunk, result, error in _run(runner, todo, retries, progress,
                                             sum(c.hi - c.lo for c in todo)):
                plan = by_input[id(chunk)]
                if error is not None:
                    plan.failed.append((chunk, error))
                else:
                    plan.report.tasks.append(result)
    for plan in plans:
        if not plan.failed and plan.clips is not None:
            _finish(plan, flatten)
    _raise_failures(plans)
    return [p.report for p in plans]


def _run(client: Any, todo: list[Chunk], retries: int,
         progress: Callable[[int, int], None] | None, total: int):
    done = 0
    for chunk, result, error in run_tasks(client, bake_chunk, todo, retries):
        done += chunk.hi - chunk.lo
        if progress:
            progress(done, total)
        yield chunk, result, error


def _check_options(inputs: int, chunk_frames: int | None, clips_dir, flatten: bool,
                   retries: int) -> None:
    if chunk_frames is not None and (isinstance(chunk_frames, bool)
                                     or not isinstance(chunk_frames, int) or chunk_frames < 1):
        raise FarmError(f"--chunk-frames {chunk_frames}: must be a whole number >= 1")
    if chunk_frames is None and (flatten or clips_dir is not None):
        raise FarmError("--flatten and --clips need --chunk-frames N")
    if clips_dir is not None and inputs > 1:
        raise FarmError("--clips names the clip folder of one input; several inputs get "
                        "one each in --outdir")
    if retries < 0:
        raise FarmError(f"retries {retries}: must be >= 0")


def _outputs(inputs: list[str], output, outdir, chunk_frames: int | None,
             flatten: bool) -> list[Path]:
    """The output of each input: ``output``, or one per input in ``outdir``."""
    if not inputs:
        raise FarmError("no input to bake")
    if (output is None) == (outdir is None):
        raise FarmError("name the output: -o OUT for one input, or --outdir DIR")
    if output is not None:
        if len(inputs) > 1:
            raise FarmError(f"{len(inputs)} inputs: -o names one output; use --outdir DIR")
        return [Path(output)]
    folder = Path(outdir)
    if not folder.is_dir():
        raise FarmError(f"--outdir {folder}: not a folder")
    ext = ".usda" if chunk_frames is not None and not flatten else ".usdc"
    outs = [folder / f"{Path(i).stem}.baked{ext}" for i in inputs]
    seen: dict[Path, str] = {}
    for i, o in zip(inputs, outs):
        if o in seen:
            raise FarmError(f"{i} and {seen[o]} would both be baked to {o}; rename one")
        seen[o] = i
    return outs


def _plan(stage, input_path: str, output: Path, chunk_frames: int | None, clips_dir,
          flatten: bool, frames: str | None, deformers: list[str] | None,
          prim_path: str | None, max_frames: int) -> _Plan:
    """Read and check one input, its ``stage`` open (every problem before any task runs;
    clamping warns here) and list its tasks, keeping the clip layers an earlier run
    completed."""
    inputs = [input_path, *layer_paths(stage)]
    check_output_path(output, inputs)
    src = BakeSource.read(stage, input_path, frames, deformers, prim_path, max_frames)
    src.read_angles()
    spec = Bake(os.path.realpath(input_path), frames,
                tuple(deformers) if deformers is not None else None, prim_path, max_frames,
                source_key(src) if chunk_frames is not None else "", bake_kernels(src))
    report = FarmReport(output, str(src.prim.GetPath()), len(src.times), src.rig.n_points,
                        src.stack.names, None, 1)
    times = src.times
    if chunk_frames is None:
        whole = Chunk(spec, 0, len(times), times[0], times[-1], os.path.realpath(output), True)
        return _Plan(src, output, None, [whole], [whole], report)
    if not flatten:
        for side in side_layers(output):
            check_output_path(side, inputs)
    clips = Path(clips_dir) if clips_dir is not None else output.with_suffix(".clips")
    _check_clips_folder(clips)
    chunks = [Chunk(spec, lo, hi, times[lo], times[hi - 1],
                    os.path.realpath(clips / chunk_name(times[lo], times[hi - 1])))
              for lo, hi in frame_ranges(len(times), chunk_frames)]
    todo = [c for c in chunks if stored_key(c.path) != c.key]
    report.clips, report.chunks, report.kept = clips, len(chunks), len(chunks) - len(todo)
    return _Plan(src, output, clips, chunks, todo, report)


def _check_clips_folder(folder: Path) -> None:
    """A clip folder is new, or holds only what farm bakes write there."""
    if not folder.exists():
        if not folder.parent.is_dir():
            raise FarmError(f"{folder}: folder {folder.parent} does not exist")
        return
    if not folder.is_dir():
        raise FarmError(f"{folder}: not a folder (the clip layers go there)")
    foreign = sorted(n for n in os.listdir(folder) if not is_ours(n))
    if foreign:
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        raise FarmError(f"{folder}: holds files a farm bake did not write ({foreign[0]}"
                        f"{more}); name an empty or new folder with --clips")


def _prepare_folders(plans: list[_Plan]) -> None:
    """Create the clip folders; remove a stitched output whose clips are about to change
    (it would show the new clips mixed with the old)."""
    for plan in plans:
        if plan.clips is None:
            continue
        plan.clips.mkdir(exist_ok=True)
        if plan.todo:
            for path in (plan.output, *side_layers(plan.output)):
                if path.is_file():
                    path.unlink()


def _finish(plan: _Plan, flatten: bool) -> None:
    """Stitch (or flatten) a complete set of clips; drop clip layers of earlier runs that
    are not part of it (other chunk sizes or frames)."""
    t0 = time.perf_counter()
    clips = [Path(c.path) for c in plan.chunks]
    if flatten:
        flatten_clips(plan.src, plan.output, clips)
    else:
        stitch(plan.src, plan.output, clips, [c.first for c in plan.chunks])
    plan.report.stitch_seconds = time.perf_counter() - t0
    keep = set() if flatten else {p.name for p in clips}
    for path in clip_files(plan.clips):
        remove_stale_temps(path)
        if path.name not in keep:
            path.unlink()
    if flatten:
        for c in plan.chunks:
            remove_stale_temps(c.path)
        try:
            plan.clips.rmdir()
        except OSError:
            pass  # temporaries of a task still running elsewhere


def _raise_failures(plans: list[_Plan]) -> None:
    """One line for the first task that failed for good (and how many more did)."""
    failed = [(p, c, e) for p in plans for c, e in p.failed]
    if not failed:
        return
    plan, chunk, exc = failed[0]
    reason = " ".join(str(exc).split()) or type(exc).__name__
    more = f" ({len(failed) - 1} more tasks failed)" if len(failed) > 1 else ""
    what = "the bake" if chunk.whole else chunk.label
    msg = (f"{plan.src.input_path}: {what} failed: {reason}{more}; no {plan.output} "
           "written (run the same command again to bake what is missing)")
    if is_user_error(exc) or type(exc).__module__.startswith("distributed"):
        raise FarmError(msg) from exc
    raise RuntimeError(msg) from exc
