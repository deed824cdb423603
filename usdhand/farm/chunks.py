"""A farm bake's frame ranges and their clip layers: how the frames are cut, what each task
is given, the content key a clip layer stores, and the task that bakes one range.

A task runs in a Dask worker (or in this process): it gets file paths and frame indices
only (pxr's layers and paths do not pickle), reads the input itself, and writes one clip
layer atomically: the time samples of its frames (points, normals, extent of the mesh and
of the guides, as :func:`usdhand.usd.bake.bake` writes them) with the layer's
``startTimeCode``/``endTimeCode`` (a clip without them is never active) and the content key
in its ``customLayerData``. Its batches are the whole bake's (of :data:`BATCH` frames from
the bake's first frame; a range's partial first and last batches are deformed whole and
cut), so every frame's points are the same float32 bits as the single-process bake's.
"""
from __future__ import annotations

import hashlib
import os
import re
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

from pxr import Sdf

import usdhand
from usdhand.deformers.stack import BATCH
from usdhand.farm.cluster import FarmError
from usdhand.geometry.kernels import backend as kernels
from usdhand.usd.bake import BakeOutput, BakeSource, bake, stream_to_crate
from usdhand.usd.stage import layer_paths, open_stage

KEY_FIELD = "usdhandFarm"
"""The ``customLayerData`` entry of a clip layer: {"key": content key, "frames": "A:B"}."""

CHUNK_NAME = re.compile(r"^frames\.[-+0-9.e]+_[-+0-9.e]+\.usdc$")
"""Clip layer file names: ``frames.<first>_<last>.usdc`` (time codes)."""


@dataclass(frozen=True)
class Bake:
    """One input's bake, as every task of it needs it (plain values: it travels to workers)."""

    input_path: str
    frames: str | None
    deformers: tuple[str, ...] | None
    prim_path: str | None
    max_frames: int
    source_key: str
    """Hash of the input's layer files, the prim, the stack, the frames and the kernels."""
    kernels: str = "numpy"
    """The kernels the whole bake deforms with (:func:`bake_kernels`); a worker must too."""
    version: str = usdhand.__version__
    """usdhand's version where the bake was planned; a worker must run the same."""


@dataclass(frozen=True)
class Chunk:
    """Frames ``lo:hi`` (indices into the bake's frames) of ``bake``, into the clip layer
    ``path`` (or, ``whole``, the plain bake of every frame into ``path``)."""

    bake: Bake
    lo: int
    hi: int
    first: float
    last: float
    path: str
    whole: bool = False

    @property
    def key(self) -> str:
        """The content key stored in the clip layer: the input's, and this frame range."""
        return hashlib.sha256(f"{self.bake.source_key} {self.lo}:{self.hi}".encode()).hexdigest()

    @property
    def label(self) -> str:
        """``frames A-B`` (time codes), for messages."""
        return f"frames {self.first:g}-{self.last:g}"


@dataclass
class ChunkDone:
    """What a task reports: where it wrote, and where its time went (seconds)."""

    path: str
    started: float
    """When the task started (``time.time()``, for the wait since it was submitted)."""
    read: float
    """Opening the input and reading the rig (0 when the worker had them)."""
    stages: float
    """Building the deformer stages (0 when the worker had them)."""
    work: float
    """Deforming and writing the frames."""
    pid: int


def chunk_name(first: float, last: float) -> str:
    """The clip layer file name of frames ``first``..``last``."""
    return f"frames.{first:g}_{last:g}.usdc"


def frame_ranges(frames: int, size: int) -> list[tuple[int, int]]:
    """``lo:hi`` index ranges of ``size`` frames (the last one shorter) over ``frames``."""
    return [(lo, min(lo + size, frames)) for lo in range(0, frames, size)]


def grid_window(lo: int, hi: int, frames: int) -> tuple[int, int]:
    """The frames ``lo:hi`` widened to whole batches of the bake (:data:`BATCH` frames from
    its first frame; the bake's last batch may be shorter)."""
    return lo // BATCH * BATCH, min(-(-hi // BATCH) * BATCH, frames)


def bake_kernels(src: BakeSource) -> str:
    """``"numba"`` or ``"numpy"``: the kernels a bake of all of ``src``'s frames runs."""
    with kernels.preferred(src.long_bake):
        return kernels.backend()


def source_key(src: BakeSource) -> str:
    """A content key of everything a frame's baked bits depend on: the bytes of every layer
    file the input stage uses (the rig and the pose are in them), the mesh, the stack, the
    frames (the batch grid starts at the first), the kernels, usdhand's version."""
    h = hashlib.sha256(f"usdhand {usdhand.__version__} batch {BATCH}".encode())
    for path in sorted(layer_paths(src.stage)):
        h.update(path.encode() + b"\0")
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    h.update(repr((str(src.prim.GetPath()), src.stack.names, src.times, bake_kernels(src)))
             .encode())
    return h.hexdigest()


def stored_key(path: str | os.PathLike) -> str | None:
    """The content key a complete clip layer stores, or None (no file, not readable, or
    not ours)."""
    if not os.path.isfile(path):
        return None
    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(path), True)  # metadata only
    except Exception:  # noqa: BLE001 - an unreadable layer is simply redone
        return None
    data = layer.customLayerData.get(KEY_FIELD) if layer is not None else None
    return data.get("key") if isinstance(data, dict) else None


_SOURCES: dict[str, tuple[BakeSource, BakeOutput]] = {}
"""The last inputs this worker process read, by source key: the next range of the same
bake skips reading the rig and building the stages."""


def _source(bake_: Bake) -> tuple[BakeSource, BakeOutput, float, float]:
    """The input read and its output template, and the seconds reading them and building
    the stages took (0, 0 when this worker had them)."""
    got = _SOURCES.get(bake_.source_key)
    if got is not None:
        return *got, 0.0, 0.0
    t0 = time.perf_counter()
    stage = open_stage(bake_.input_path)
    deformers = list(bake_.deformers) if bake_.deformers is not None else None
    src = BakeSource.read(stage, bake_.input_path, bake_.frames, deformers, bake_.prim_path,
                          bake_.max_frames)
    out = BakeOutput(src)
    t1 = time.perf_counter()
    _ = src.stack.stages  # built now, once per worker
    if len(_SOURCES) >= 2:
        _SOURCES.pop(next(iter(_SOURCES)))
    _SOURCES[bake_.source_key] = (src, out)
    return src, out, t1 - t0, time.perf_counter() - t1


def bake_chunk(chunk: Chunk) -> ChunkDone:
    """The task: bake ``chunk`` into its file, in this process (the farm's workers are the
    parallelism). Warnings (clamped angles) were shown by the bake that planned it."""
    started, t0 = time.time(), time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if chunk.whole:
            deformers = list(chunk.bake.deformers) if chunk.bake.deformers is not None else None
            bake(chunk.bake.input_path, chunk.path, chunk.bake.frames, deformers,
                 chunk.bake.prim_path, max_frames=chunk.bake.max_frames, one_process=True)
            return ChunkDone(chunk.path, started, 0.0, 0.0, time.perf_counter() - t0,
                             os.getpid())
        src, out, read, stages = _source(chunk.bake)
        _check_worker(chunk, src)
        t1 = time.perf_counter()
        lo, hi = grid_window(chunk.lo, chunk.hi, len(src.times))
        with kernels.preferred(src.long_bake):
            angles = src.read_angles(lo, hi)
            layer = Sdf.Layer.CreateAnonymous(".usdc")
            layer.TransferContent(out.layer)
            layer.subLayerPaths[:] = []  # a clip's arcs are ignored: the stitched layer has them
            layer.startTimeCode, layer.endTimeCode = chunk.first, chunk.last
            layer.customLayerData = {KEY_FIELD: {"key": chunk.key,
                                                 "frames": f"{chunk.first:g}:{chunk.last:g}"}}

            def write_frames(target: Sdf.Layer, flush) -> None:
                out.write(target, src.batches(angles, lo), flush,
                          frames=range(chunk.lo, chunk.hi))

            stream_to_crate(layer, chunk.path, write_frames)
    return ChunkDone(chunk.path, started, read, stages, time.perf_counter() - t1, os.getpid())


def _check_worker(chunk: Chunk, src: BakeSource) -> None:
    """Refuse to bake where the bits would differ from the rest of the bake's: another
    usdhand version, or other kernels (numba missing, or ``USDHAND_NUMBA`` set otherwise)."""
    here = bake_kernels(src)
    if usdhand.__version__ != chunk.bake.version or here != chunk.bake.kernels:
        raise FarmError(f"{chunk.path}: this worker runs usdhand {usdhand.__version__} with "
                        f"the {here} kernels, the bake usdhand {chunk.bake.version} with the "
                        f"{chunk.bake.kernels} kernels; install the same on every worker")


def is_ours(name: str) -> bool:
    """Whether a file name in a clips folder is one a farm bake writes: a clip layer, or the
    hidden temporary of one (:mod:`usdhand.fileio.atomic`)."""
    if CHUNK_NAME.match(name):
        return True
    return name.startswith(".frames.") and ".tmp" in name and CHUNK_NAME.match(
        name[1:].split(".usdc.", 1)[0] + ".usdc") is not None


def clip_files(folder: Path) -> list[Path]:
    """The clip layers in ``folder`` (none when it does not exist)."""
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if CHUNK_NAME.match(p.name))
