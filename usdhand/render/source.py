"""What ``usdhand render`` draws, read from a stage: the rigged mesh's points at each time
(baked ``points`` samples, or the rig deformed by the pose), in world space, plus the rig's
guides for ``--guides``."""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from pxr import Usd, UsdGeom

from usdhand.deformers.stack import deform
from usdhand.frames import MAX_FRAMES
from usdhand.geometry.mesh import triangulate, weld
from usdhand.render.scene import GuideGeometry, spheres, tubes
from usdhand.rig.model import HandRig
from usdhand.usd.guides import guide_kinds, guide_points
from usdhand.usd.poseio import parse_frames, pose_times, read_pose
from usdhand.usd.rig_check import check_rig_prim
from usdhand.usd.rigio import find_rigged_mesh
from usdhand.usd.stage import UsdInputError, open_stage

REST = None
"""The time of an unanimated stage: its default (rest) values."""


@dataclass
class RenderSource:
    """A rigged mesh on an open stage, ready to be drawn at its time codes."""

    stage: Usd.Stage
    prim: Usd.Prim
    triangles: np.ndarray = field(init=False)
    seam: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        mesh = UsdGeom.Mesh(self.prim)
        self.triangles = triangulate(np.array(mesh.GetFaceVertexCountsAttr().Get()),
                                     np.array(mesh.GetFaceVertexIndicesAttr().Get()))
        self.seam, _ = weld(self._local_points(REST))

    @classmethod
    def open(cls, path: str, prim_path: str | None = None) -> RenderSource:
        stage = open_stage(path)
        return cls(stage, find_rigged_mesh(stage, prim_path))

    @property
    def up_axis(self) -> str:
        return str(UsdGeom.GetStageUpAxis(self.stage))

    @property
    def baked(self) -> bool:
        """True when the mesh has point time samples (render them as they are)."""
        return UsdGeom.Mesh(self.prim).GetPointsAttr().GetNumTimeSamples() > 0

    @cached_property
    def rig(self) -> HandRig:
        """The rig, validated (every problem raised at once, before anything is drawn)."""
        return check_rig_prim(self.prim)

    def times(self, spec: str | None = None, max_frames: int = MAX_FRAMES
              ) -> list[float | None]:
        """Time codes to draw: ``A:B`` or ``T``, else every frame (at most ``max_frames``);
        ``[REST]`` for a stage with no animation at all."""
        animated = (pose_times(self.prim) or self.baked or self.stage.HasAuthoredTimeCodeRange())
        if spec is None and not animated:
            return [REST]
        if spec is not None and ":" not in spec:
            spec = f"{spec}:{spec}"
        return parse_frames(spec, self.stage, self.prim, max_frames)

    def _tc(self, t: float | None) -> Usd.TimeCode:
        return Usd.TimeCode.Default() if t is REST else Usd.TimeCode(t)

    def _local_points(self, t: float | None) -> np.ndarray:
        pts = UsdGeom.Mesh(self.prim).GetPointsAttr().Get(self._tc(t))
        if pts is None or len(pts) == 0:
            raise UsdInputError(f"{self.prim.GetPath()}: no points at time {t}")
        return np.array(pts, dtype=np.float64)

    def _world(self, t: float | None) -> np.ndarray:
        """Row-vector local-to-world 4x4 of the mesh at ``t``."""
        xf = UsdGeom.Xformable(self.prim).ComputeLocalToWorldTransform(self._tc(t))
        return np.array(xf, dtype=np.float64)

    def angles(self, times: list[float | None]) -> np.ndarray:
        """(F, 25) pose angles at ``times`` (zeros for the rest)."""
        if times == [REST] or not pose_times(self.prim):
            return np.zeros((len(times), len(self.rig.dofs.names)))
        return read_pose(self.prim, times, self.rig)

    def points(self, times: list[float | None]) -> np.ndarray:
        """World-space points (F, N, 3): baked samples, or the rig's stack on the pose."""
        if self.baked or times == [REST]:
            local = np.stack([self._local_points(t) for t in times])
        else:
            local = deform(self.rig, self.angles(times))
        if not np.all(np.isfinite(local)):
            raise UsdInputError(f"{self.prim.GetPath()}: points are not finite; nothing drawn")
        return np.stack([_apply(self._world(t), p) for t, p in zip(times, local)])

    def guides(self, times: list[float | None]) -> list[GuideGeometry]:
        """Per frame, every guide kind of the rig as triangles (world space)."""
        return rig_guides(self.rig, self.angles(times), [self._world(t) for t in times])


def rig_guides(rig: HandRig, angles: np.ndarray,
               worlds: list[np.ndarray] | None = None) -> list[GuideGeometry]:
    """Every guide kind of the rig posed by ``angles`` (F, 25), as triangles per frame, mapped
    by the row-vector 4x4 ``worlds`` (default: the mesh's own space)."""
    per_kind = guide_points(rig, angles)
    out = []
    for f in range(len(angles)):
        world = np.eye(4) if worlds is None else worlds[f]
        scale = abs(np.linalg.det(world[:3, :3])) ** (1 / 3)
        parts = [_guide_triangles(kind.prim_type, _apply(world, per_kind[kind.name][f]),
                                  kind.topology(rig), kind.colors(rig),
                                  0.5 * kind.width * rig.frame.length * scale)
                 for kind in guide_kinds(rig)]
        out.append(GuideGeometry.concatenate(parts))
    return out


def _apply(world: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ world[:3, :3] + world[3, :3]


def _guide_triangles(prim_type: str, points: np.ndarray, topology: dict, colors: np.ndarray,
                     radius: float) -> GuideGeometry:
    """How each guide prim type is drawn: curves as tubes, points as spheres, meshes as is."""
    if prim_type == "BasisCurves":
        return tubes(points, np.asarray(topology["curveVertexCounts"]), colors, radius)
    if prim_type == "Points":
        return spheres(points, colors, radius)
    if prim_type == "Mesh":
        faces = triangulate(np.asarray(topology["faceVertexCounts"]),
                            np.asarray(topology["faceVertexIndices"]))
        return GuideGeometry(points, faces, colors)
    raise ValueError(f"guide prim type {prim_type!r} cannot be drawn")
