"""Hand tracking on stages: ``animate --from`` (a recording -> ``hand:pose:angles`` samples),
``export-joints`` (a posed rig -> a tracking file) and the rest joints of ``rig --joints``
(one tracked frame -> the skeleton of a mesh that has none)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Usd
from scipy.spatial import cKDTree

from usdhand import tracking
from usdhand.anatomy import FINGERS, JOINT_NAMES
from usdhand.errors import TrackingError
from usdhand.frames import MAX_FRAMES, check_frame_range
from usdhand.geometry.mesh import triangulate
from usdhand.geometry.raycast import inside_mesh
from usdhand.io.asset import HandAsset
from usdhand.io.loaders import load_mesh
from usdhand.tracking.filtering import check_one_euro, fixed_times, is_regular
from usdhand.tracking.jointnames import RIG_NAMES
from usdhand.tracking.restjoints import rest_joints
from usdhand.usd.poseio import pose_times, read_pose, write_pose
from usdhand.usd.rig_check import read_rig
from usdhand.usd.rigio import find_rigged_mesh
from usdhand.usd.stage import (
    UsdInputError,
    check_output_path,
    export_layer,
    layer_paths,
    new_layer_over,
    open_stage,
)

EXPORT_FAMILY = {"webxr-hand": "webxr", "openxr-hand": "openxr",
                 "mediapipe-hand": "mediapipe", "csv": "webxr"}
"""The joint family each export format writes (CSV: WebXR joints with orientations)."""

NEAR_MM = 10.0
"""How far outside the mesh a rest joint may lie (a fingertip joint on the skin, a joint of a
thin finger just outside it) before ``rig --joints`` refuses it."""


@dataclass
class TrackingReport:
    """What :func:`animate_from_tracking` wrote: the output, the first time code, the frame
    rate and the solution (its angles, fingertip errors and filled frames)."""

    output: Path
    start_frame: int
    fps: float
    solution: tracking.Solution
    family: str

    @property
    def frames(self) -> int:
        return len(self.solution.times)

    def residual_text(self) -> str:
        """The median and worst fingertip error (mm, after scaling) and the worst's frame."""
        err = self.solution.tip_error_mm
        f, k = np.unravel_index(int(np.argmax(err)), err.shape)
        return (f"fingertip error after scaling: median {float(np.median(err)):.2f} mm, worst "
                f"{float(err[f, k]):.2f} mm ({FINGERS[k]}, frame {self.start_frame + f})")


def _stage_fps(stage: Usd.Stage) -> float:
    return float(stage.GetTimeCodesPerSecond())


def animate_from_tracking(input_path: str, tracking_path: str, output: str, *,
                          format: str | None = None, fps: float | None = None,
                          smooth: tuple[float, float] | None = None, mirror: bool = False,
                          start_frame: int = 1, prim_path: str | None = None,
                          max_frames: int = MAX_FRAMES) -> TrackingReport:
    """Solve the recording ``tracking_path`` onto the rig of ``input_path`` and write its
    ``hand:pose:angles`` samples into a new layer over it, as a preset does: one sample per
    frame from ``start_frame``, at ``fps`` frames per second (default: the stage's
    timeCodesPerSecond; a recording at another rate or at irregular times is resampled)."""
    stage = open_stage(input_path)
    check_output_path(output, [input_path, tracking_path, *layer_paths(stage)])
    prim = find_rigged_mesh(stage, prim_path)
    rig = read_rig(prim)
    rate = _stage_fps(stage) if fps is None else float(fps)
    if not (np.isfinite(rate) and rate > 0):
        raise UsdInputError(f"--fps {fps}: must be a positive frame rate")
    if smooth is not None:
        check_one_euro(*smooth)
    seq = tracking.read(tracking_path, format)
    n = len(fixed_times(seq.times, rate))
    check_frame_range(float(start_frame), float(start_frame + n - 1),
                      f"{tracking_path}: the recording at {rate:g} fps, frames", max_frames,
                      hint="trim the recording")
    steps = np.diff(seq.times)
    same_rate = is_regular(seq.times) and (len(steps) == 0 or abs(
        float(np.median(steps)) * rate - 1.0) < 1e-6)
    sol = tracking.solve(rig, seq, mirror=mirror, smooth=smooth,
                         fps=None if same_rate else rate)
    times = start_frame + np.arange(len(sol.times), dtype=np.float64)
    layer = new_layer_over(stage, input_path)
    layer.startTimeCode, layer.endTimeCode = float(times[0]), float(times[-1])
    layer.timeCodesPerSecond = layer.framesPerSecond = rate
    out = Usd.Stage.Open(layer)
    write_pose(out.OverridePrim(prim.GetPath()), sol.angles, times, tuple(rig.dofs.names))
    export_layer(layer, output)
    return TrackingReport(Path(output), start_frame, rate, sol, seq.family)


def export_joints(input_path: str, output: str, format: str | None = None,
                  prim_path: str | None = None) -> tuple[Path, str, int]:
    """Write the posed joints of the rig of ``input_path`` at each of its pose samples as a
    tracking file (``format``: a key of :data:`EXPORT_FAMILY`; None: ``csv`` for a ``.csv``
    output, else ``webxr-hand``; times in seconds, the time code over the stage's
    timeCodesPerSecond): (the output, the format, the frames written)."""
    if format is None:
        format = "csv" if Path(output).suffix.lower() == ".csv" else "webxr-hand"
    if format not in EXPORT_FAMILY:
        raise TrackingError(f"unknown tracking format {format!r}; choose from "
                            f"{', '.join(EXPORT_FAMILY)}")
    stage = open_stage(input_path)
    check_output_path(output, [input_path, *layer_paths(stage)])
    prim = find_rigged_mesh(stage, prim_path)
    rig = read_rig(prim)
    times = pose_times(prim)
    if not times:
        raise UsdInputError(f"{input_path}: {prim.GetPath()} has no pose time samples to "
                            "export (run `usdhand animate`)")
    angles = read_pose(prim, times, rig)
    seq = tracking.joints_from_rig(rig, angles, EXPORT_FAMILY[format],
                                   times=np.asarray(times) / _stage_fps(stage))
    seq.source = str(input_path)
    tracking.write(output, seq, format)
    return Path(output), format, len(times)


def mesh_with_joints(mesh_path: str, joints_path: str, prim_path: str | None = None
                     ) -> HandAsset:
    """The hand mesh of ``mesh_path`` (a USD or glTF mesh without a skeleton,
    :func:`usdhand.io.loaders.load_mesh`) with the rest joints of the one-frame tracking file
    ``joints_path`` (metres, in the mesh's rest pose and point space); a joint neither inside
    the mesh nor within :data:`NEAR_MM` of it is refused."""
    seq = tracking.read(joints_path)
    asset = load_mesh(mesh_path, rest_joints(seq), seq.handedness, prim_path)
    check_joints_in_mesh(asset, seq, joints_path)
    return asset


def check_joints_in_mesh(asset: HandAsset, seq: tracking.HandSequence, where: str) -> None:
    """Refuse rest joints that lie outside the mesh by more than :data:`NEAR_MM`, naming the
    file, the frame and the first such joint (in the file's own naming)."""
    pts = np.asarray(asset.points, dtype=np.float64)
    joints = np.asarray(asset.joint_positions, dtype=np.float64)
    mm = float(asset.meters_per_unit) * 1000.0
    dist = cKDTree(pts).query(joints)[0] * mm
    inside = inside_mesh(joints, pts, triangulate(asset.face_counts, asset.face_indices))
    bad = np.flatnonzero(~inside & (dist > NEAR_MM))
    if len(bad):
        j = int(bad[0])
        names = [seq.joints[k] for k, n in enumerate(RIG_NAMES[seq.family])
                 if n == JOINT_NAMES[j]]
        name = names[0] if names else f"{JOINT_NAMES[j]} (placed from the wrist and knuckle)"
        raise TrackingError(
            f"{where}: frame 0 (time {seq.times[0]:g} s): joint {name}: lies {dist[j]:.0f} mm "
            f"outside the mesh {asset.source}:{asset.name} ({len(bad)} of 25 joints do); the "
            "joints must be in the mesh's rest pose and its point space, in metres")
