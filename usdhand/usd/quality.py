"""Input of ``usdhand quality``: the rig and triangles of a rigged USD layer (as ``usdhand
bake`` takes), or of a glTF/GLB hand rigged in memory with ``usdhand rig``'s defaults."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from pxr import UsdGeom

from usdhand.geometry.mesh import triangulate
from usdhand.io.loaders import load_hand
from usdhand.metrics import QualityRow, parse_poses, parse_stacks, quality_report
from usdhand.rig.build import build_rig
from usdhand.usd.rig_check import check_rig_prim
from usdhand.usd.rigio import find_rigged_mesh
from usdhand.usd.stage import UsdInputError, open_stage

GLTF = (".glb", ".gltf")


def read_rigged_mesh(path: str, prim_path: str | None = None):
    """(rig, triangles (T, 3)) of the rigged mesh of ``path``. A glTF/GLB file is rigged in
    memory exactly as ``usdhand rig`` would (default weights and creases)."""
    if Path(path).suffix.lower() in GLTF:
        asset = load_hand(path, prim_path=prim_path)
        return build_rig(asset), np.asarray(asset.triangles, dtype=np.int64)
    stage = open_stage(path)
    prim = find_rigged_mesh(stage, prim_path)
    rig = check_rig_prim(prim)
    mesh = UsdGeom.Mesh(prim)
    counts, indices = mesh.GetFaceVertexCountsAttr().Get(), mesh.GetFaceVertexIndicesAttr().Get()
    if not counts or not indices:
        raise UsdInputError(f"{path}: {prim.GetPath()} has no faces")
    return rig, triangulate(np.array(counts), np.array(indices))


def quality_file(path: str, poses: str | None = None, deformers: str | None = None,
                 prim_path: str | None = None,
                 progress: Callable[[int, int], None] | None = None) -> list[QualityRow]:
    """The quality report of the rigged mesh of ``path``: ``poses`` and ``deformers`` as on
    the command line (``rest,fist``; ``sweep,palm;lbs``), None for the defaults."""
    names = parse_poses(poses)  # before reading anything: a typo fails at once
    if deformers is not None:
        parse_stacks(deformers, [])
    rig, triangles = read_rigged_mesh(path, prim_path)
    return quality_report(rig, triangles, names, parse_stacks(deformers, rig.deformers),
                          progress)
