"""Writing a :class:`~usdhand.io.asset.HandAsset` as a UsdSkel-bound mesh.

Layout written by :func:`write_asset` (``root_path="/Hand"``, mesh named ``asset.name``)::

    def SkelRoot "Hand"
        def Mesh "<asset.name>"          points, topology, normals (vertex), primvars:st,
                                          skel:skeleton -> ../Skeleton,
                                          primvars:skel:jointIndices/jointWeights (elementSize K),
                                          primvars:skel:geomBindTransform = identity
        def Skeleton "Skeleton"           joints = wrist, wrist/thumb_cmc, ... (canonical names
                                          as last components), bindTransforms, restTransforms

Matrices follow USD's row-vector convention (translation in the last row). ``bindTransforms``
are the joints' world rest matrices (``asset.joint_matrices``, or bone-aligned frames built by
:func:`bone_frames`), ``restTransforms`` the matching parent-relative matrices
(``local = bind @ inverse(bind_parent)``), so UsdSkel's rest pose reproduces the rest points.
The points are written as they are (the bind space is the SkelRoot's space); the declared
side is kept as ``customData["usdhand:side"]`` on the mesh so :func:`usdhand.io.usdskel.
read_usdskel` can return it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt

from usdhand.anatomy import JOINT_NAMES, chain, joint_parents
from usdhand.errors import UsdhandError
from usdhand.io.asset import HandAsset

__all__ = ["bone_frames", "joint_paths", "new_stage_for", "write_asset"]

SIDE_KEY = "usdhand:side"


def joint_paths() -> list[str]:
    """UsdSkel joint paths of the canonical hierarchy (``wrist``, ``wrist/thumb_cmc``, ...)."""
    parents = joint_parents()
    paths: list[str] = []
    for i, name in enumerate(JOINT_NAMES):
        paths.append(name if parents[i] < 0 else f"{paths[parents[i]]}/{name}")
    return paths


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else None


def bone_frames(joint_positions: np.ndarray, side: str | None = None) -> np.ndarray:
    """Bone-aligned world rest frames (25, 4, 4), row-vector convention.

    Origin at the joint; **+Y along the bone** to the joint's child (the wrist: towards the
    middle finger's chain; fingertips: along the parent bone); **+Z** as close as possible to
    the palm normal ``(index_mp - wrist) x (little_mp - wrist)`` (flipped for left hands, so it
    points out of the back of the hand for both sides); ``X = Y x Z``. Orthonormal, det +1.
    """
    p = np.asarray(joint_positions, dtype=np.float64)
    idx = {n: i for i, n in enumerate(JOINT_NAMES)}
    parents = joint_parents()
    children: dict[int, list[int]] = {}
    for i, par in enumerate(parents):
        if par >= 0:
            children.setdefault(int(par), []).append(i)
    normal = np.cross(p[idx["index_mp"]] - p[idx["wrist"]], p[idx["little_mp"]] - p[idx["wrist"]])
    if side == "left":
        normal = -normal
    normal = _unit(normal)
    if normal is None:
        normal = np.array([0.0, 0.0, 1.0])
    out = np.zeros((len(JOINT_NAMES), 4, 4))
    for i, name in enumerate(JOINT_NAMES):
        y = None
        if name == "wrist":
            for j in chain("middle"):
                y = _unit(p[idx[j]] - p[i])
                if y is not None:
                    break
        else:
            k = i
            while y is None and k in children:  # towards the first distinct descendant
                k = children[k][0]
                y = _unit(p[k] - p[i])
            k = i
            while y is None and parents[k] >= 0:  # tips: along the parent bone
                y = _unit(p[k] - p[parents[k]])
                k = int(parents[k])
        if y is None:
            y = np.array([0.0, 1.0, 0.0])
        z = _unit(normal - np.dot(normal, y) * y)
        if z is None:
            helper = np.eye(3)[int(np.argmin(np.abs(y)))]
            z = _unit(helper - np.dot(helper, y) * y)
        x = np.cross(y, z)
        out[i, 0, :3], out[i, 1, :3], out[i, 2, :3] = x, y, z
        out[i, 3, :3] = p[i]
        out[i, 3, 3] = 1.0
    return out


def _local_transforms(world: np.ndarray) -> np.ndarray:
    parents = joint_parents()
    local = np.empty_like(world)
    for i, par in enumerate(parents):
        local[i] = world[i] if par < 0 else world[i] @ np.linalg.inv(world[par])
    return local


def _mesh_name(asset: HandAsset) -> str:
    name = Tf.MakeValidIdentifier(asset.name or "Hand")
    return "HandMesh" if name == "Skeleton" else name


def write_asset(stage: Usd.Stage, asset: HandAsset, root_path: str = "/Hand") -> Usd.Prim:
    """Author ``asset`` under a new ``SkelRoot`` at ``root_path``; return the Mesh prim.

    Sets the stage's defaultPrim to the root's top-level ancestor when it has none. Stage
    metadata (upAxis, metersPerUnit) is left to the caller (see :func:`new_stage_for`).
    """
    root_path = Sdf.Path(root_path)
    root = UsdSkel.Root.Define(stage, root_path)
    if not stage.GetDefaultPrim():
        top = root_path
        while top.GetParentPath() != Sdf.Path.absoluteRootPath:
            top = top.GetParentPath()
        stage.SetDefaultPrim(stage.GetPrimAtPath(top))

    points = np.asarray(asset.points, dtype=np.float64)
    mesh = UsdGeom.Mesh.Define(stage, root_path.AppendChild(_mesh_name(asset)))
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(
        np.asarray(asset.face_counts, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
        np.asarray(asset.face_indices, dtype=np.int32)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    lo, hi = points.min(axis=0), points.max(axis=0)
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
    if asset.normals is not None:
        mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(
            np.asarray(asset.normals, dtype=np.float32)))
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    if asset.uvs is not None:
        st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(
            "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
        st.Set(Vt.Vec2fArray.FromNumpy(np.asarray(asset.uvs, dtype=np.float32)))
    if asset.side:
        mesh.GetPrim().SetCustomDataByKey(SIDE_KEY, asset.side)

    skel = UsdSkel.Skeleton.Define(stage, root_path.AppendChild("Skeleton"))
    world = (np.asarray(asset.joint_matrices, dtype=np.float64)
             if asset.joint_matrices is not None
             else bone_frames(asset.joint_positions, asset.side))
    skel.CreateJointsAttr(Vt.TokenArray(joint_paths()))
    skel.CreateJointNamesAttr(Vt.TokenArray(list(JOINT_NAMES)))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(world)))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(
        np.ascontiguousarray(_local_transforms(world))))

    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    if asset.skin_indices is not None and asset.skin_weights is not None:
        idx = np.asarray(asset.skin_indices, dtype=np.int32)
        wts = np.asarray(asset.skin_weights, dtype=np.float32)
        if idx.shape != wts.shape or idx.ndim != 2 or len(idx) != len(points):
            raise UsdhandError(f"{asset.source or asset.name}: skin_indices/skin_weights must be "
                            f"(N, K) with N = {len(points)}, got {idx.shape} and {wts.shape}")
        k = idx.shape[1]
        binding.CreateJointIndicesPrimvar(False, k).Set(Vt.IntArray.FromNumpy(idx.reshape(-1)))
        binding.CreateJointWeightsPrimvar(False, k).Set(Vt.FloatArray.FromNumpy(wts.reshape(-1)))
        binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    del root
    return mesh.GetPrim()


def new_stage_for(asset: HandAsset, path=None, root_path: str = "/Hand",
                  write: bool = True) -> Usd.Stage:
    """A stage with upAxis/metersPerUnit from ``asset`` holding it (via :func:`write_asset`).

    ``path=None`` gives an in-memory stage; otherwise a new file layer (an existing file is
    replaced once the caller saves). ``write=False`` only defines the SkelRoot (as defaultPrim).
    """
    if path is None:
        stage = Usd.Stage.CreateInMemory()
    else:
        path = str(Path(path))
        layer = Sdf.Layer.Find(path)
        if layer is not None:
            layer.Clear()
            stage = Usd.Stage.Open(layer)
        else:
            stage = Usd.Stage.CreateNew(path)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if str(asset.up_axis).upper() == "Z"
                           else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, float(asset.meters_per_unit))
    if write:
        write_asset(stage, asset, root_path)
    else:
        prim = UsdSkel.Root.Define(stage, root_path).GetPrim()
        stage.SetDefaultPrim(prim)
    return stage
