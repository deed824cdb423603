"""The rig <-> ``hand:`` attributes of ``HandRigAPI`` on a UsdGeom.Mesh prim.

Stored: what is expensive to recompute (bindings, weights) and what defines the rig (joints,
axes, limits, keys). Derived at load: key parameters (chord length of the keys), joint
parameters, DOF joint indices and kinds, the axial rotation axes (from the rest joints), and
the limits of DOFs a rig stored before they were added (their anatomical ranges).
"""
from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from usdhand.errors import RigError
from usdhand.geometry.bspline import chord_length_params
from usdhand.geometry.mesh import triangulate
from usdhand.geometry.rotations import matrices_to_quats, quats_to_matrices
from usdhand.rig.keys import SweepKeys
from usdhand.rig.model import SCHEMA_VERSION, HandRig
from usdhand.rig.skeleton import (
    DOF_NAMES,
    JOINT_INDEX,
    DofTable,
    HandFrame,
    JointAxes,
    dof_table,
    twist_axes,
)
from usdhand.usd.palmio import read_palm, write_palm
from usdhand.usd.schema import SCHEMA_NAME
from usdhand.usd.stage import UsdInputError

T = Sdf.ValueTypeNames

def _set(prim: Usd.Prim, name: str, type_name, value) -> None:
    prim.CreateAttribute(name, type_name, custom=False,
                         variability=Sdf.VariabilityUniform).Set(value)


def _vec3d(a: np.ndarray) -> Vt.Vec3dArray:
    return Vt.Vec3dArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float64))


def write_rig(prim: Usd.Prim, rig: HandRig) -> None:
    """Apply ``HandRigAPI`` to the mesh prim and author every rig attribute on it."""
    prim.ApplyAPI(SCHEMA_NAME)
    f = rig.frame
    _set(prim, "hand:schemaVersion", T.Int, SCHEMA_VERSION)
    _set(prim, "hand:side", T.Token, f.side)
    _set(prim, "hand:deformers", T.TokenArray, list(rig.deformers))
    _set(prim, "hand:weights:method", T.Token, rig.weight_method)
    _set(prim, "hand:frame:origin", T.Point3d, Gf.Vec3d(*f.origin))
    _set(prim, "hand:frame:fingerDirection", T.Vector3d, Gf.Vec3d(*f.finger_dir))
    _set(prim, "hand:frame:radial", T.Vector3d, Gf.Vec3d(*f.radial))
    _set(prim, "hand:frame:palmNormal", T.Vector3d, Gf.Vec3d(*f.palm_normal))
    _set(prim, "hand:frame:length", T.Double, f.length)
    _set(prim, "hand:frame:palmWidth", T.Double, f.palm_width)
    _set(prim, "hand:joints", T.TokenArray, list(rig.joint_names))
    _set(prim, "hand:sourceJoints", T.TokenArray, list(rig.source_joints))
    _set(prim, "hand:jointParents", T.IntArray, Vt.IntArray([int(p) for p in rig.parents]))
    _set(prim, "hand:jointRestPositions", T.Point3dArray, _vec3d(rig.joint_positions))
    _set(prim, "hand:jointFlexAxes", T.Vector3dArray, _vec3d(rig.axes.flex))
    _set(prim, "hand:jointAbductionAxes", T.Vector3dArray, _vec3d(rig.axes.abd))
    _set(prim, "hand:jointPalmSide", T.Vector3dArray, _vec3d(rig.axes.palm_side))
    _set(prim, "hand:jointRestFlex", T.DoubleArray, Vt.DoubleArray(list(rig.axes.rest_flex_deg)))
    _set(prim, "hand:dof:names", T.TokenArray, list(rig.dofs.names))
    _set(prim, "hand:dof:lowerLimits", T.FloatArray, Vt.FloatArray(list(rig.dofs.lower)))
    _set(prim, "hand:dof:upperLimits", T.FloatArray, Vt.FloatArray(list(rig.dofs.upper)))
    sw = rig.sweeps
    _set(prim, "hand:sweep:names", T.TokenArray, [s.name for s in sw])
    _set(prim, "hand:sweep:keyCounts", T.IntArray, Vt.IntArray([len(s.positions) for s in sw]))
    _set(prim, "hand:sweep:keyJoints", T.IntArray,
         Vt.IntArray([int(j) for s in sw for j in s.joints]))
    _set(prim, "hand:sweep:keyBlend", T.FloatArray,
         Vt.FloatArray([float(b) for s in sw for b in s.blend]))
    _set(prim, "hand:sweep:keyRestPositions", T.Point3dArray,
         _vec3d(np.concatenate([s.positions for s in sw])))
    quats = matrices_to_quats(np.concatenate([s.frames for s in sw]))
    _set(prim, "hand:sweep:keyRestOrientations", T.QuatdArray,
         Vt.QuatdArray([Gf.Quatd(float(q[0]), Gf.Vec3d(*map(float, q[1:]))) for q in quats]))
    for name, values in (("t", rig.bind_t), ("theta", rig.bind_tdh[..., 0]),
                         ("d", rig.bind_tdh[..., 1]), ("h", rig.bind_tdh[..., 2])):
        _set(prim, f"hand:binding:{name}", T.FloatArray,
             Vt.FloatArray.FromNumpy(np.ascontiguousarray(values, dtype=np.float32).reshape(-1)))
    pv = UsdGeom.PrimvarsAPI(prim).CreatePrimvar("hand:sweepWeights", T.FloatArray,
                                                 UsdGeom.Tokens.vertex, len(sw))
    pv.Set(Vt.FloatArray.FromNumpy(np.ascontiguousarray(rig.weights, np.float32).reshape(-1)))
    if rig.palm is not None:
        write_palm(prim, rig.palm, rig.creases, rig.n_points)
    if rig.skin_indices is not None and rig.skin_weights is not None:
        _set(prim, "hand:skin:jointIndices", T.IntArray, Vt.IntArray.FromNumpy(
            np.ascontiguousarray(rig.skin_indices, dtype=np.int32).reshape(-1)))
        _set(prim, "hand:skin:jointWeights", T.FloatArray, Vt.FloatArray.FromNumpy(
            np.ascontiguousarray(rig.skin_weights, dtype=np.float32).reshape(-1)))
    if not prim.GetAttribute("hand:pose:dofs").HasAuthoredValue():
        _set(prim, "hand:pose:dofs", T.TokenArray, list(rig.dofs.names))


def _get(prim: Usd.Prim, name: str):
    attr = prim.GetAttribute(name)
    value = attr.Get() if attr else None
    if value is None:
        raise RigError(f"{prim.GetPath()}: rig attribute {name} is missing")
    return value


def _array(prim: Usd.Prim, name: str, dtype=np.float64) -> np.ndarray:
    return np.array(_get(prim, name), dtype=dtype)


def has_rig(prim: Usd.Prim) -> bool:
    """True when the prim carries HandRigAPI (applied or authored)."""
    return prim.HasAPI(SCHEMA_NAME) or prim.HasAttribute("hand:sweep:keyCounts")


def find_rigged_mesh(stage: Usd.Stage, prim_path: str | None = None) -> Usd.Prim:
    """The rigged mesh prim: ``prim_path`` or the only mesh carrying HandRigAPI."""
    src = stage.GetRootLayer().identifier
    if prim_path:
        prim = stage.GetPrimAtPath(prim_path)
        if not prim or not prim.IsA(UsdGeom.Mesh):
            raise UsdInputError(f"{src}: no UsdGeom.Mesh at {prim_path}")
        return prim
    rigged = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and has_rig(p)]
    if not rigged:
        raise UsdInputError(f"{src}: no mesh with a HandRigAPI rig (run `usdhand rig` first)")
    if len(rigged) > 1:
        paths = ", ".join(str(p.GetPath()) for p in rigged)
        raise UsdInputError(f"{src}: several rigged meshes ({paths}); choose one with --prim")
    return rigged[0]


def _triangles(prim: Usd.Prim) -> np.ndarray | None:
    """The mesh's faces, fan-triangulated (None when it has none authored)."""
    mesh = UsdGeom.Mesh(prim)
    counts = mesh.GetFaceVertexCountsAttr().Get()
    indices = mesh.GetFaceVertexIndicesAttr().Get()
    if not counts or not indices:
        return None
    return triangulate(np.asarray(counts), np.asarray(indices))


def read_unchecked(prim: Usd.Prim) -> HandRig:
    """The :class:`HandRig` stored on a mesh prim (its rest points: the default), as stored:
    no rule runs (:func:`usdhand.usd.rig_check.read_rig` validates first)."""
    path = prim.GetPath()
    if not has_rig(prim):
        raise RigError(f"{path}: no HandRigAPI rig on this prim (run `usdhand rig` first)")
    version = int(_get(prim, "hand:schemaVersion"))
    if version > SCHEMA_VERSION:
        raise RigError(f"{path}: hand:schemaVersion {version} is newer than this usdhand "
                       f"supports ({SCHEMA_VERSION}); upgrade usdhand")
    points = np.array(UsdGeom.Mesh(prim).GetPointsAttr().Get(Usd.TimeCode.Default()),
                      dtype=np.float64)
    joint_names = tuple(_get(prim, "hand:joints"))
    frame = HandFrame(
        origin=np.array(_get(prim, "hand:frame:origin")),
        finger_dir=np.array(_get(prim, "hand:frame:fingerDirection")),
        radial=np.array(_get(prim, "hand:frame:radial")),
        palm_normal=np.array(_get(prim, "hand:frame:palmNormal")),
        side=str(_get(prim, "hand:side")),
        length=float(_get(prim, "hand:frame:length")),
        palm_width=float(_get(prim, "hand:frame:palmWidth")))
    positions = _array(prim, "hand:jointRestPositions")
    palm_side = _array(prim, "hand:jointPalmSide")
    twist = twist_axes(positions, palm_side, frame.palm_normal) \
        if positions.shape == (len(JOINT_INDEX), 3) else np.zeros_like(positions)
    axes = JointAxes(_array(prim, "hand:jointFlexAxes"), _array(prim, "hand:jointAbductionAxes"),
                     palm_side, _array(prim, "hand:jointRestFlex"), twist)
    dofs = _dofs(tuple(str(d) for d in _get(prim, "hand:dof:names")), axes,
                 _array(prim, "hand:dof:lowerLimits"), _array(prim, "hand:dof:upperLimits"))
    counts = _array(prim, "hand:sweep:keyCounts", np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)])
    kj = _array(prim, "hand:sweep:keyJoints", np.int64)
    kb = _array(prim, "hand:sweep:keyBlend")
    kp = _array(prim, "hand:sweep:keyRestPositions")
    kq = quats_to_matrices(np.array([[q.GetReal(), *q.GetImaginary()]
                                     for q in _get(prim, "hand:sweep:keyRestOrientations")]))
    sweeps = []
    for k, name in enumerate(_get(prim, "hand:sweep:names")):
        sl = slice(starts[k], starts[k + 1])
        params = chord_length_params(kp[sl])
        is_joint = (kb[sl] != 1.0)
        is_joint[-2] = True  # the tip (the last key lies past it)
        sweeps.append(SweepKeys(str(name), kp[sl], kq[sl], kj[sl], kb[sl], params,
                                params[is_joint]))
    n, s = len(points), len(sweeps)

    def per_vertex(name: str) -> np.ndarray:
        a = _array(prim, name)
        if a.size != n * s:
            raise RigError(f"{path}: {name} has {a.size} values, expected {n} x {s} = {n * s}")
        return a.reshape(n, s)

    tdh = np.stack([per_vertex(f"hand:binding:{x}") for x in ("theta", "d", "h")], axis=-1)
    weights = per_vertex("primvars:hand:sweepWeights")
    mpu = UsdGeom.GetStageMetersPerUnit(prim.GetStage())
    palm, creases = read_palm(prim, n)
    skin_idx, skin_w = read_skin(prim, n)
    return HandRig(points, joint_names, _array(prim, "hand:jointParents", np.int64),
                   positions, axes, frame, dofs, sweeps,
                   per_vertex("hand:binding:t"), tdh, weights,
                   str(_get(prim, "hand:weights:method")),
                   [str(x) for x in _get(prim, "hand:deformers")], mpu,
                   tuple(str(x) for x in (prim.GetAttribute("hand:sourceJoints").Get() or ())),
                   version, palm, creases, _triangles(prim), skin_indices=skin_idx,
                   skin_weights=skin_w)


def _dofs(names: tuple[str, ...], axes: JointAxes, lower: np.ndarray, upper: np.ndarray
          ) -> DofTable:
    """The table of :data:`DOF_NAMES` with the stored limits, a DOF the rig does not store
    (a rig written before it was added) with its default range; names that are unknown,
    repeat or do not match the limits are kept as stored, for the rig rules to name."""
    if len(set(names)) == len(names) == len(lower) == len(upper) and \
            set(names) <= set(DOF_NAMES):
        return dof_table(axes, dict(zip(names, zip(lower, upper))))
    n = len(names)
    return DofTable(names, np.zeros(n, np.int64), np.full(n, "flex"), lower, upper)


def read_skin(prim: Usd.Prim, n: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The input's joint skin weights stored by ``usdhand rig`` (``hand:skin:jointIndices``
    and ``hand:skin:jointWeights``, K per vertex) as (N, K) arrays; (None, None) when the rig
    has none (a mesh without skin weights, or a rig written before they were stored)."""
    idx, w = (prim.GetAttribute(f"hand:skin:{x}") for x in ("jointIndices", "jointWeights"))
    if not (idx and w and idx.HasAuthoredValue() and w.HasAuthoredValue()):
        return None, None
    idx, w = np.array(idx.Get(), dtype=np.int32), np.array(w.Get(), dtype=np.float32)
    if len(idx) != len(w) or n == 0 or len(idx) % n:
        raise RigError(f"{prim.GetPath()}: hand:skin:jointIndices/jointWeights hold "
                       f"{len(idx)}/{len(w)} values, expected the same multiple of {n} points")
    return idx.reshape(n, -1), w.reshape(n, -1)
