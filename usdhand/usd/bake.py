"""``usdhand bake``: deform a posed, rigged mesh and write point time samples to a new layer.

Conventions: the input is never modified; the new layer sublayers it and
adds ``points``, ``normals`` (when the mesh has them) and ``extent`` time samples at every
frame; rest points stay the default value; time range, up axis and units carry over; the
write is atomic.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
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


@dataclass
class BakeReport:
    output: Path
    prim: str
    frames: int
    vertices: int
    deformers: list[str]
    kernels: str = "numpy"
    """Which kernels deformed it: "numba" (compiled) or "numpy"."""


def bake(input_path: str, output_path: str, frames: str | None = None,
         deformers: list[str] | None = None, prim_path: str | None = None,
         progress: Callable[[int, int], None] | None = None,
         max_frames: int = MAX_FRAMES) -> BakeReport:
    """Bake the rigged, posed mesh of ``input_path`` into a new layer at ``output_path``
    (at most ``max_frames`` frames).

    Frames are deformed and written in batches; a .usdc (or .usd) output is written straight
    to its file batch by batch, so memory stays bounded whatever the frame count.
    """
    stage = open_stage(input_path)
    check_output_path(output_path, [input_path, *layer_paths(stage)])
    prim = find_rigged_mesh(stage, prim_path)
    rig = check_rig_prim(prim, needs_pose=True)  # every problem found before any output
    times = parse_frames(frames, stage, prim, max_frames)
    angles = clamp_angles(rig.dofs, read_pose(prim, times, rig), times)  # warns here
    stack = DeformerStack(rig, deformers)
    with_guides = bool(present_guide_kinds(stage, prim.GetPath(), rig))
    where = str(prim.GetPath())
    mesh = UsdGeom.Mesh(prim)
    normals_attr, face_varying = _normals_target(mesh)

    def computed(share: int = 0, shares: int = 1
                 ) -> Iterator[tuple[slice, np.ndarray, np.ndarray | None, np.ndarray,
                                 dict[str, np.ndarray]]]:
        """Per batch: the points (F, N, 3), one frame per row (each copied whole into its
        Vt array, :func:`~usdhand.usd.vtarray.vec3f_array`); when the mesh has normals, the
        points (N, 3, F) too, frames innermost, for them; the extents (F, 2, 3); all float32
        C-contiguous; the guides' points; batches ``share``, ``share + shares``, ... only.
        Pure numpy: with 2+ CPUs it runs in forked processes (:mod:`usdhand.ahead`)
        while this one computes normals and writes."""
        keep = ("sweep",) if with_guides else ()
        for sl, fb, outputs in stack.steps(angles, times, keep=keep, share=(share, shares)):
            # frames innermost: free for the stages' output, a copy otherwise
            last = np.ascontiguousarray(np.asarray(fb.points).transpose(1, 2, 0),
                                        dtype=np.float32)
            ext = np.stack([last.min(axis=0), last.max(axis=0)])  # (2, 3, F)
            if not np.all(np.isfinite(ext)):  # min and max propagate NaN and keep +-inf
                raise UsdInputError(f"{where}: the deformer produced non-finite points "
                                   f"at time {times[sl.start]:g}; nothing written")
            rows = np.ascontiguousarray(last.transpose(2, 0, 1))
            ext = np.ascontiguousarray(ext.transpose(2, 0, 1))
            guide = guide_points(rig, fb.angles, fb, outputs.get("sweep")) if with_guides else {}
            yield sl, rows, last if normals_attr else None, ext, guide

    point_arrays = 2 if normals_attr else 1
    batch_bytes = BATCH * 12 * (point_arrays * rig.n_points + 2) + 2**21  # + the guides
    # the deforming children (one per CPU, each deforming every shares-th batch) start now and
    # build the stages while this process prepares the output layer and the normals
    # (ahead.parallel(); otherwise batches come as they are read); a long bake uses the
    # compiled kernels when they are installed (kernels.AUTO_WORK)
    long_bake = len(times) * rig.n_points >= kernels.AUTO_WORK
    shares = deforming_processes(-(-len(times) // BATCH))
    with kernels.preferred(long_bake), Ahead(computed, batch_bytes, shares,
                                             before_fork=kernels.preload) as batches:
        face_idx = np.array(mesh.GetFaceVertexIndicesAttr().Get()) if face_varying else None
        layer = new_layer_over(stage, input_path)
        layer.startTimeCode, layer.endTimeCode = times[0], times[-1]
        out_stage = Usd.Stage.Open(layer)
        out_mesh = UsdGeom.Mesh(out_stage.OverridePrim(prim.GetPath()))
        _unbind_skeleton(out_stage.GetPrimAtPath(prim.GetPath()))
        paths = [out_mesh.CreatePointsAttr().GetPath(), out_mesh.CreateExtentAttr().GetPath()]
        normals = None
        if normals_attr:  # an attribute spec in the new layer, with the input's type
            src = prim.GetAttribute(normals_attr)
            paths.append(out_mesh.GetPrim().CreateAttribute(
                normals_attr, src.GetTypeName(), custom=src.IsCustom()).GetPath())
            tris = triangulate(np.array(mesh.GetFaceVertexCountsAttr().Get()),
                               np.array(mesh.GetFaceVertexIndicesAttr().Get()))
            normals = VertexNormals(tris, rig.n_points, weld(rig.rest_points)[0],
                                    np.float32).prepared()
        guides = guide_targets(out_stage, prim.GetPath(), rig)
        del out_stage

        def write_frames(target: Sdf.Layer, flush: Callable[[], None]) -> None:
            for sl, pts, last, ext, guide in batches:
                values = [pts, ext]  # each (F, ., 3) float32, one C-contiguous frame per row
                if normals is not None:
                    nrm = normals(last)
                    values.append(nrm[:, face_idx] if face_varying else nrm)
                with Sdf.ChangeBlock():
                    for i, f in enumerate(range(sl.start, sl.stop)):
                        for path, v in zip(paths, values):
                            target.SetTimeSample(path, times[f], vec3f_array(v[i]))
                    if guides:
                        write_guide_samples(target, guides, rig, guide, times[sl])
                flush()
                if progress:
                    progress(sl.stop, len(times))

        if Path(output_path).suffix.lower() in (".usdc", ".usd"):
            _stream_to_crate(layer, output_path, write_frames)
        else:
            write_frames(layer, lambda: None)
            export_layer(layer, output_path)
        backend = kernels.backend()
    return BakeReport(Path(output_path), str(prim.GetPath()), len(times), rig.n_points,
                      stack.names, backend)


def _stream_to_crate(layer: Sdf.Layer, output_path: str,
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
