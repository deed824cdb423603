"""The writing verbs as library calls: ``sample``, ``rig`` and ``animate`` (all atomic, all
leaving their inputs untouched)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Usd, UsdGeom, UsdSkel

from usdhand.anatomy import JOINT_NAMES
from usdhand.frames import MAX_FRAMES, check_frame_range
from usdhand.io.asset import HandAsset
from usdhand.io.jointmap import load_joint_map
from usdhand.io.loaders import load_hand
from usdhand.io.usdskel import find_hand_mesh, find_plain_mesh
from usdhand.rig.build import build_rig
from usdhand.rig.crease_files import load_crease_source, template_image
from usdhand.rig.creases import DEFAULT_MASK_DEPTH_MM
from usdhand.rig.model import HandRig
from usdhand.rig.pose import clamp_angles
from usdhand.rig.presets import preset_angles
from usdhand.usd.assetio import new_stage_for
from usdhand.usd.guides import write_guides
from usdhand.usd.poseio import write_pose
from usdhand.usd.rig_check import read_rig
from usdhand.usd.rigio import find_rigged_mesh, write_rig
from usdhand.usd.stage import (
    USD_EXTENSIONS,
    UsdInputError,
    check_output_path,
    export_layer,
    layer_paths,
    new_layer_over,
    open_stage,
)
from usdhand.usd.trackingio import mesh_with_joints

FPS = 24.0


def _asset_stage(asset: HandAsset) -> tuple[Usd.Stage, Usd.Prim]:
    """An in-memory stage holding ``asset`` (mesh + skeleton, with stage metadata) and its
    mesh prim."""
    stage = new_stage_for(asset)
    return stage, find_hand_mesh(stage)


def write_sample(asset: HandAsset, output: str) -> Path:
    """Write a generated hand (mesh + skeleton) as a new USD file."""
    check_output_path(output, [])
    stage, _ = _asset_stage(asset)
    export_layer(stage.GetRootLayer(), output)
    return Path(output)


def _source_joints(mesh: Usd.Prim, asset: HandAsset) -> tuple[str, ...]:
    """The bound Skeleton's joint path for each canonical joint."""
    rel = UsdSkel.BindingAPI(mesh).GetSkeletonRel()
    targets = rel.GetTargets() if rel else []
    if not targets:
        return ()
    skel = UsdSkel.Skeleton(mesh.GetStage().GetPrimAtPath(targets[0]))
    joints = [str(j) for j in (skel.GetJointsAttr().Get() or [])]
    out = []
    for canonical, src in zip(JOINT_NAMES, asset.source_joint_names):
        hit = [j for j in joints if j == src] or \
            [j for j in joints if j.split("/")[-1] in (src.split("/")[-1], canonical)]
        out.append(hit[0] if len(hit) == 1 else "")
    return tuple(out)


@dataclass
class RigReport:
    output: Path
    prim: str
    rig: HandRig


def rig_file(input_path: str, output: str, weights: str | None = None,
             joint_map: str | None = None, prim_path: str | None = None,
             creases: str | None = None, crease_depth_mm: float = DEFAULT_MASK_DEPTH_MM,
             no_creases: bool = False, joints: str | None = None) -> RigReport:
    """Rig the hand of ``input_path`` (USD or glTF/GLB) into a new layer at ``output``.

    USD input: the new layer sublayers the input and adds the rig as an ``over`` on the mesh.
    glTF input: the new layer holds the converted mesh and skeleton with the rig on it.
    ``creases``: a JSON crease file or a painted mask image of the palm's (u, v) square
    (depth ``crease_depth_mm``); default: the crease set in ``samples/creases.json``.
    ``joints``: a one-frame tracking file holding the rest joints of a mesh without a
    skeleton, USD or glTF (:func:`usdhand.usd.trackingio.mesh_with_joints`), rigged with
    funnel weights.
    """
    suffix = Path(input_path).suffix.lower()
    if joints is not None:
        _check_joints_options(input_path, joint_map, weights)
    overrides = load_joint_map(joint_map) if joint_map else None
    if suffix in USD_EXTENSIONS:
        src_stage = open_stage(input_path)
        check_output_path(output, [input_path, *layer_paths(src_stage)])
    else:
        check_output_path(output, [input_path])
    asset = mesh_with_joints(input_path, joints, prim_path) if joints is not None else \
        load_hand(input_path, prim_path=prim_path, joint_map=overrides)
    crease_args: dict = {"creases": [] if no_creases else None}
    if creases and not no_creases:
        src = load_crease_source(creases, asset.meters_per_unit, crease_depth_mm)
        crease_args = {"creases": src.curves, "crease_mask": src.mask,
                       "mask_depth": src.mask_depth, "crease_source": src.source}
    if suffix in USD_EXTENSIONS:
        src_mesh = find_plain_mesh(src_stage, prim_path) if joints is not None else \
            find_hand_mesh(src_stage, prim_path)
        _to_authored_space(asset, np.array(UsdGeom.Mesh(src_mesh).GetPointsAttr().Get(),
                                           dtype=np.float64))
        rig = build_rig(asset, weights=weights, **crease_args)
        layer = new_layer_over(src_stage, input_path)
        stage = Usd.Stage.Open(layer)
        mesh = stage.GetPrimAtPath(src_mesh.GetPath())
    else:
        rig = build_rig(asset, weights=weights, **crease_args)
        stage, mesh = _asset_stage(asset)
        layer = stage.GetRootLayer()
    rig.source_joints = _source_joints(mesh, asset)
    write_rig(mesh, rig)
    write_guides(stage, mesh, rig)
    export_layer(layer, output)
    return RigReport(Path(output), str(mesh.GetPath()), rig)


def _check_joints_options(input_path: str, joint_map: str | None,
                          weights: str | None) -> None:
    """``--joints`` excludes a joint map and skin weights (the file's type is checked where
    it is read, as without ``--joints``)."""
    if joint_map:
        raise UsdInputError("--joints and --joint-map exclude each other (the joints file "
                            "is the skeleton)")
    if weights == "skin":
        raise UsdInputError(f"{input_path}: --joints rigs a mesh without a skin: "
                            "--weights skin needs one")


def _to_authored_space(asset: HandAsset, authored: np.ndarray) -> None:
    """Express the asset in the mesh's own point space (the rig deforms authored points).

    The UsdSkel importer returns points in skeleton space (points x geomBindTransform); when
    that differs from the authored points, the affine map between them is fitted exactly and
    undone on the joints.
    """
    pts = np.asarray(asset.points, dtype=np.float64)
    scale = float(np.ptp(authored, axis=0).max()) or 1.0
    if pts.shape == authored.shape and np.abs(pts - authored).max() <= 1e-9 * scale:
        return
    homog = np.hstack([authored, np.ones((len(authored), 1))])
    affine, *_ = np.linalg.lstsq(homog, pts, rcond=None)  # pts = [authored 1] @ affine
    lin, off = affine[:3], affine[3]
    asset.joint_positions = np.linalg.solve(lin.T, (asset.joint_positions - off).T).T
    asset.points = authored
    asset.joint_matrices = None


def animate_file(input_path: str, preset: str, output: str, frames: str | None = None,
                 prim_path: str | None = None, max_frames: int = MAX_FRAMES
                 ) -> tuple[Path, int]:
    """Write preset ``hand:pose:angles`` samples over the rigged asset into a new layer
    (``frames`` "A:B", at most ``max_frames`` frames)."""
    a, b = _frame_range(frames, input_path, max_frames)
    stage = open_stage(input_path)
    check_output_path(output, [input_path, *layer_paths(stage)])
    prim = find_rigged_mesh(stage, prim_path)
    rig = read_rig(prim)
    times = np.arange(a, b + 1, dtype=np.float64)
    angles = preset_angles(preset, len(times))
    angles = clamp_angles(rig.dofs, angles, list(times))
    layer = new_layer_over(stage, input_path)
    layer.startTimeCode, layer.endTimeCode = float(a), float(b)
    layer.timeCodesPerSecond = layer.framesPerSecond = FPS
    out = Usd.Stage.Open(layer)
    write_pose(out.OverridePrim(prim.GetPath()), angles, times)
    export_layer(layer, output)
    return Path(output), len(times)


def _frame_range(spec: str | None, input_path: str, max_frames: int) -> tuple[int, int]:
    """``--frames A:B`` (whole numbers, A < B, at most ``max_frames`` frames) or 1:48."""
    if spec is None:
        return 1, 48
    try:
        a, b = (float(x) for x in spec.split(":"))
        if not (a.is_integer() and b.is_integer()):
            raise ValueError
    except ValueError:
        raise UsdInputError(f"--frames {spec!r}: expected integers A:B, e.g. 1:48") from None
    if b <= a:
        raise UsdInputError(f"--frames {spec!r}: need A < B")
    check_frame_range(a, b, f"{input_path}: --frames", max_frames)
    return int(a), int(b)


def write_crease_template(input_path: str, output: str, size: int = 1024,
                          prim_path: str | None = None) -> Path:
    """Write the palm's (u, v) square of a rigged mesh as an image (PNG or EXR) to paint
    creases on."""
    from usdhand.io.images import write_image  # lazy: start-up time (OpenImageIO)

    stage = open_stage(input_path)
    check_output_path(output, [input_path, *layer_paths(stage)])
    if not 64 <= size <= 8192:
        raise UsdInputError(f"--size {size}: must be between 64 and 8192 pixels")
    rig = read_rig(find_rigged_mesh(stage, prim_path))
    rgb = np.round(255 * np.clip(template_image(rig, size), 0, 1)).astype(np.uint8)
    return write_image(output, rgb)
