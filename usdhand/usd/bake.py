"""``usdhand bake``: deform a posed, rigged mesh and write point time samples to a new layer.

Conventions: the input is never modified; the new layer sublayers it and
adds ``points``, ``normals`` (when the mesh has them) and ``extent`` time samples at every
frame; rest points stay the default value; time range, up axis and units carry over; the
write is atomic.

The pieces (:class:`BakeSource`, what a bake reads before any output, and
:class:`BakeOutput`, the layer it writes) also serve the farm bake
(:mod:`usdhand.farm`), which bakes frame ranges of the same frames in separate processes.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom

from usdhand.ahead import Ahead, deforming_processes
from usdhand.deformers.stack import BATCH, DeformerStack
from usdhand.frames import MAX_FRAMES
from usdhand.geometry.kernels import backend as kernels
from usdhand.geometry.mesh import VertexNormals, triangulate, weld
from usdhand.rig.pose import clamp_angles
from usdhand.usd.guides import (
    guide_points,
    guide_targets,
    present_guide_kinds,
    write_guide_samples,
)
from usdhand.usd.poseio import parse_frames, read_pose
from usdhand.usd.rig_check import check_rig_prim
from usdhand.usd.rigio import find_rigged_mesh
from usdhand.usd.stage import (
    UsdInputError,
    check_output_path,
    export_layer,
    layer_paths,
    new_layer_over,
    open_stage,
    relative_sublayers,
    write_atomically,
)
from usdhand.usd.vtarray import vec3f_array

Batch = tuple[slice, np.ndarray, "np.ndarray | None", np.ndarray, dict[str, np.ndarray]]
"""One computed batch: (frame slice, points (F, N, 3), points (N, 3, F) for the normals or
None, extents (F, 2, 3), the guides' points)."""


@dataclass
class BakeReport:
    output: Path
    prim: str
    frames: int
    vertices: int
    deformers: list[str]
    kernels: str = "numpy"
    """Which kernels deformed it: "numba" (compiled) or "numpy"."""


@dataclass
class BakeSource:
    """What a bake reads from its input before it writes anything: the rigged mesh, its
    rig (validated), the frames, the stack, whether it has guides and normals."""

    input_path: str
    stage: Usd.Stage
    prim: Usd.Prim
    rig: object
    times: list[float]
    stack: DeformerStack
    with_guides: bool
    normals_attr: str | None
    face_varying: bool
    angles: np.ndarray | None = field(default=None, repr=False)
    """The clamped angles of every frame, once :meth:`read_angles` read them."""

    @classmethod
    def read(cls, stage: Usd.Stage, input_path: str, frames: str | None,
             deformers: list[str] | None, prim_path: str | None,
             max_frames: int = MAX_FRAMES) -> BakeSource:
        """Find the rigged mesh of ``stage`` and check everything a bake needs of it."""
        prim = find_rigged_mesh(stage, prim_path)
        rig = check_rig_prim(prim, needs_pose=True)  # every problem found before any output
        times = parse_frames(frames, stage, prim, max_frames)
        stack = DeformerStack(rig, deformers)
        with_guides = bool(present_guide_kinds(stage, prim.GetPath(), rig))
        return cls(input_path, stage, prim, rig, times, stack, with_guides,
                   *_normals_target(UsdGeom.Mesh(prim)))

    def read_angles(self, lo: int = 0, hi: int | None = None) -> np.ndarray:
        """The clamped pose angles of frames ``lo:hi`` (F, 25); clamping warns here."""
        times = self.times[lo:hi]
        return clamp_angles(self.rig.dofs, read_pose(self.prim, times, self.rig), times)

    @property
    def long_bake(self) -> bool:
        """Whether the whole bake is long enough to use the compiled kernels when installed
        (:data:`~usdhand.geometry.kernels.backend.AUTO_WORK`); a frame range of it uses the
        same kernels, so its points are the same bits."""
        return len(self.times) * self.rig.n_points >= kernels.AUTO_WORK

    def batch_bytes(self) -> int:
        """Bytes of one computed batch's arrays (the forked children's slots)."""
        point_arrays = 2 if self.normals_attr else 1
        return BATCH * 12 * (point_arrays * self.rig.n_points + 2) + 2**21  # + the guides

    def batches(self, angles: np.ndarray, start: int = 0, share: int = 0, shares: int = 1
                ) -> Iterator[Batch]:
        """Per batch of ``angles`` (the angles of frames ``start:``, ``start`` a multiple of
        :data:`BATCH`, so the batches are the whole bake's): the points (F, N, 3), one frame
        per row (each copied whole into its Vt array, :func:`~usdhand.usd.vtarray.vec3f_array`);
        when the mesh has normals, the points (N, 3, F) too, frames innermost, for them; the
        extents (F, 2, 3); all float32 C-contiguous; the guides' points; batches ``share``,
        ``share + shares``, ... only; slices count from the bake's first frame.
        Pure numpy: with 2+ CPUs it runs in forked processes (:mod:`usdhand.ahead`)
        while this one computes normals and writes."""
        keep = ("sweep",) if self.with_guides else ()
        times = self.times[start:start + len(angles)]
        where = str(self.prim.GetPath())
        for sl, fb, outputs in self.stack.steps(angles, times, keep=keep, share=(share, shares)):
            # frames innermost: free for the stages' output, a copy otherwise
            last = np.ascontiguousarray(np.asarray(fb.points).transpose(1, 2, 0),
                                        dtype=np.float32)
            ext = np.stack([last.min(axis=0), last.max(axis=0)])  # (2, 3, F)
            if not np.all(np.isfinite(ext)):  # min and max propagate NaN and keep +-inf
                raise UsdInputError(f"{where}: the deformer produced non-finite points "
                                   f"at time {times[sl.start]:g}; nothing written")
            rows = np.ascontiguousarray(last.transpose(2, 0, 1))
            ext = np.ascontiguousarray(ext.transpose(2, 0, 1))
            guide = (guide_points(self.rig, fb.angles, fb, outputs.get("sweep"))
                     if self.with_guides else {})
            yield (slice(start + sl.start, start + sl.stop), rows,
                   last if self.normals_attr else None, ext, guide)


class BakeOutput:
    """The baked layer's template (an anonymous layer over the input: the mesh's unbound
    skeleton and the attribute specs the samples go to) and how batches are written to it."""

    def __init__(self, src: BakeSource) -> None:
        self.src = src
        prim, rig = src.prim, src.rig
        mesh = UsdGeom.Mesh(prim)
        self.face_idx = (np.array(mesh.GetFaceVertexIndicesAttr().Get()) if src.face_varying
                         else None)
        self.layer = layer = new_layer_over(src.stage, src.input_path)
        layer.startTimeCode, layer.endTimeCode = src.times[0], src.times[-1]
        out_stage = Usd.Stage.Open(layer)
        out_mesh = UsdGeom.Mesh(out_stage.OverridePrim(prim.GetPath()))
        _unbind_skeleton(out_stage.GetPrimAtPath(prim.GetPath()))
        self.paths = [out_mesh.CreatePointsAttr().GetPath(),
                      out_mesh.CreateExtentAttr().GetPath()]
        self.normals = None
        if src.normals_attr:  # an attribute spec in the new layer, with the input's type
            attr = prim.GetAttribute(src.normals_attr)
            self.paths.append(out_mesh.GetPrim().CreateAttribute(
                src.normals_attr, attr.GetTypeName(), custom=attr.IsCustom()).GetPath())
            tris = triangulate(np.array(mesh.GetFaceVertexCountsAttr().Get()),
                               np.array(mesh.GetFaceVertexIndicesAttr().Get()))
            self.normals = VertexNormals(tris, rig.n_points, weld(rig.rest_points)[0],
                                         np.float32).prepared()
        self.guides = guide_targets(out_stage, prim.GetPath(), rig)
        del out_stage

    def write(self, target: Sdf.Layer, batches, flush: Callable[[], None],
              progress: Callable[[int, int], None] | None = None,
              frames: range | None = None) -> None:
        """Write the samples of ``batches`` (:meth:`BakeSource.batches`) to ``target``,
        calling ``flush()`` after each batch; only the frames in ``frames`` (default all)."""
        times, rig, guides = self.src.times, self.src.rig, self.guides
        for sl, pts, last, ext, guide in batches:
            values = [pts, ext]  # each (F, ., 3) float32, one C-contiguous frame per row
            if self.normals is not None:
                nrm = self.normals(last)
                values.append(nrm[:, self.face_idx] if self.face_idx is not None else nrm)
            lo, hi = sl.start, sl.stop
            if frames is not None:  # a frame range's first and last batches: part of them
                lo, hi = max(lo, frames.start), min(hi, frames.stop)
            rows = slice(lo - sl.start, hi - sl.start)
            with Sdf.ChangeBlock():
                for f in range(lo, hi):
                    for path, v in zip(self.paths, values):
                        target.SetTimeSample(path, times[f], vec3f_array(v[f - sl.start]))
                if guides:
                    write_guide_samples(target, guides, rig,
                                        {k: g[rows] for k, g in guide.items()}, times[lo:hi])
            flush()
            if progress:
                progress(sl.stop, len(times))


def bake(input_path: str, output_path: str, frames: str | None = None,
         deformers: list[str] | None = None, prim_path: str | None = None,
         progress: Callable[[int, int], None] | None = None,
         max_frames: int = MAX_FRAMES, one_process: bool = False) -> BakeReport:
    """Bake the rigged, posed mesh of ``input_path`` into a new layer at ``output_path``
    (at most ``max_frames`` frames).

    Frames are deformed and written in batches; a .usdc (or .usd) output is written straight
    to its file batch by batch, so memory stays bounded whatever the frame count.
    ``one_process``: deform in this process, without forked children (a farm's worker, whose
    parallelism is the farm's).
    """
    stage = open_stage(input_path)
    check_output_path(output_path, [input_path, *layer_paths(stage)])
    src = BakeSource.read(stage, input_path, frames, deformers, prim_path, max_frames)
    angles = src.read_angles()  # warns here
    times, rig = src.times, src.rig

    def computed(share: int = 0, shares: int = 1) -> Iterator[Batch]:
        return src.batches(angles, 0, share, shares)

    # the deforming children (one per CPU, each deforming every shares-th batch) start now and
    # build the stages while this process prepares the output layer and the normals
    # (ahead.parallel(); otherwise batches come as they are read); a long bake uses the
    # compiled kernels when they are installed (kernels.AUTO_WORK)
    shares = deforming_processes(-(-len(times) // BATCH))
    with kernels.preferred(src.long_bake), _batches(computed, src.batch_bytes(), shares,
                                                    one_process) as batches:
        out = BakeOutput(src)

        def write_frames(target: Sdf.Layer, flush: Callable[[], None]) -> None:
            out.write(target, batches, flush, progress)

        if Path(output_path).suffix.lower() in (".usdc", ".usd"):
            stream_to_crate(out.layer, output_path, write_frames)
        else:
            write_frames(out.layer, lambda: None)
            export_layer(out.layer, output_path)
        backend = kernels.backend()
    return BakeReport(Path(output_path), str(src.prim.GetPath()), len(times), rig.n_points,
                      src.stack.names, backend)


def _batches(computed: Callable[..., Iterator[Batch]], slot_bytes: int, shares: int,
             one_process: bool):
    """The bake's batches: from forked children (:class:`~usdhand.ahead.Ahead`), or computed
    here as they are asked for when ``one_process``."""
    if one_process:
        from contextlib import nullcontext  # lazy: start-up time

        return nullcontext(computed())
    return Ahead(computed, slot_bytes, shares, before_fork=kernels.preload)


def stream_to_crate(layer: Sdf.Layer, output_path: str,
                    write_frames: Callable[[Sdf.Layer, Callable[[], None]], None]) -> None:
    """Write the bake straight into the output's .usdc file, saving after every batch.

    A crate file saved again appends only the new samples and drops them from memory, so the
    bake's memory stays proportional to one batch of frames whatever the frame count. The
    file is the temporary of :func:`write_atomically`, renamed into place at the end.
    """

    def write(tmp: str) -> None:
        target = Sdf.Layer.CreateNew(tmp, args={"format": "usdc"})
        if target is None:
            raise OSError(f"{output_path}: could not write the layer")
        target.TransferContent(layer)
        relative_sublayers(target, output_path)

        def flush() -> None:
            if not target.Save():
                raise OSError(f"{output_path}: could not write the layer")

        write_frames(target, flush)
        flush()

    write_atomically(output_path, write)
def _unbind_skeleton(prim: Usd.Prim) -> None:
    """The baked points are final: block the mesh's UsdSkel binding so that a skinning
    renderer does not deform them a second time (e.g. by the SkelAnimation that drove them)."""
    from pxr import UsdSkel  # lazy: start-up time

    rel = prim.GetRelationship("skel:skeleton")
    if rel and rel.GetTargets():
        UsdSkel.BindingAPI(prim).CreateSkeletonRel().SetTargets([])


def _normals_target(mesh: UsdGeom.Mesh) -> tuple[str | None, bool]:
    """Which normals attribute the mesh uses (primvars:normals wins, as in UsdGeom) and
    whether it is faceVarying."""
    pv = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("normals")
    if pv and pv.HasAuthoredValue():
        if pv.IsIndexed():
            return None, False
        return pv.GetAttr().GetName(), pv.GetInterpolation() == UsdGeom.Tokens.faceVarying
    attr = mesh.GetNormalsAttr()
    if attr.HasAuthoredValue():
        return attr.GetName(), mesh.GetNormalsInterpolation() == UsdGeom.Tokens.faceVarying
    return None, False
