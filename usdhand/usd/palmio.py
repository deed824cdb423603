"""The palm surface and creases <-> ``hand:palm:*`` / ``hand:crease:*`` attributes.

Per-vertex data a user wants to look at are vertex primvars over the whole mesh:
``primvars:hand:palmBlend`` (how much of the palm result a vertex takes, 0 off the palm) and
``primvars:hand:creaseDepth`` (each vertex's maximum crease depth, MAX_WRK_DEPTH of eq. 4).
"""
from __future__ import annotations

import numpy as np
from pxr import Sdf, Usd, UsdGeom, Vt

from usdhand.anatomy import JOINT_NAMES
from usdhand.errors import RigError
from usdhand.geometry.surface import SplineSurface
from usdhand.rig.creases import Crease, CreaseRig
from usdhand.rig.palm import PalmRig

T = Sdf.ValueTypeNames


def _set(prim: Usd.Prim, name: str, type_name, value) -> None:
    prim.CreateAttribute(name, type_name, custom=False,
                         variability=Sdf.VariabilityUniform).Set(value)


def _np(type_, a, dtype) -> object:
    return type_.FromNumpy(np.ascontiguousarray(a, dtype=dtype))


def _vertex_primvar(prim: Usd.Prim, name: str, n: int, ids: np.ndarray,
                    values: np.ndarray) -> None:
    full = np.zeros(n, dtype=np.float32)
    full[ids] = values
    pv = UsdGeom.PrimvarsAPI(prim).CreatePrimvar(name, T.FloatArray, UsdGeom.Tokens.vertex)
    pv.Set(Vt.FloatArray.FromNumpy(full))


def write_palm(prim: Usd.Prim, palm: PalmRig, creases: CreaseRig | None, n_points: int) -> None:
    """Author the palm surface, its bound vertices and the creases on the mesh prim."""
    s = palm.surface
    _set(prim, "hand:palm:gridShape", T.IntArray, Vt.IntArray(list(palm.grid_shape)))
    _set(prim, "hand:palm:hostTriangles", T.IntArray,
         _np(Vt.IntArray, palm.host_triangles.reshape(-1), np.int32))
    _set(prim, "hand:palm:hostBarycentrics", T.Double3Array,
         _np(Vt.Vec3dArray, palm.host_barycentric, np.float64))
    _set(prim, "hand:palm:changeable", T.IntArray, _np(Vt.IntArray, palm.changeable, np.int32))
    _set(prim, "hand:palm:changeableJoints", T.TokenArray,
         [JOINT_NAMES[j] for j in palm.changeable_joints])
    _set(prim, "hand:palm:bulgeSamples", T.DoubleArray,
         _np(Vt.DoubleArray, palm.bulge_samples, np.float64))
    _set(prim, "hand:palm:bulgePaths", T.Vector3dArray,
         _np(Vt.Vec3dArray, palm.bulge_paths.reshape(-1, 3), np.float64))
    _set(prim, "hand:palm:degree", T.Int, int(s.degree))
    for name, a in (("uParams", s.u_params), ("vParams", s.v_params), ("uKnots", s.u_knots),
                    ("vKnots", s.v_knots)):
        _set(prim, f"hand:palm:{name}", T.DoubleArray, _np(Vt.DoubleArray, a, np.float64))
    _set(prim, "hand:palm:vertices", T.IntArray, _np(Vt.IntArray, palm.vertices, np.int32))
    _set(prim, "hand:palm:uv", T.Float2Array, _np(Vt.Vec2fArray, palm.uv, np.float32))
    _set(prim, "hand:palm:offsets", T.Float3Array, _np(Vt.Vec3fArray, palm.offsets, np.float32))
    _vertex_primvar(prim, "hand:palmBlend", n_points, palm.vertices, palm.blend)
    if creases is None:
        return
    c = creases.curves
    _set(prim, "hand:crease:names", T.TokenArray, [x.name for x in c])
    _set(prim, "hand:crease:pointCounts", T.IntArray, Vt.IntArray([len(x.points) for x in c]))
    pts = np.concatenate([x.points for x in c]) if c else np.zeros((0, 2))
    _set(prim, "hand:crease:points", T.Float2Array, _np(Vt.Vec2fArray, pts, np.float32))
    _set(prim, "hand:crease:widths", T.FloatArray, Vt.FloatArray([x.width for x in c]))
    _set(prim, "hand:crease:maxDepths", T.FloatArray, Vt.FloatArray([x.depth for x in c]))
    _set(prim, "hand:crease:mpMaxAngles", T.FloatArray, _np(Vt.FloatArray, creases.mp_max,
                                                             np.float32))
    _set(prim, "hand:crease:source", T.String, creases.source)
    _vertex_primvar(prim, "hand:creaseDepth", n_points, palm.vertices, creases.vertex_depth)


def _authored(prim: Usd.Prim, name: str) -> bool:
    """Authored, not just a schema fallback (HandRigAPI declares every attribute)."""
    attr = prim.GetAttribute(name)
    return bool(attr) and attr.HasAuthoredValue()


def _none_authored(prim: Usd.Prim, prefix: str, key: str) -> None:
    """Without ``key`` no other ``prefix`` attribute may be authored (a half-written or
    damaged palm/crease record), else a RigError naming ``key``."""
    others = [a.GetName() for a in prim.GetAttributes()
              if a.GetName().startswith(prefix) and a.HasAuthoredValue()]
    if others:
        raise RigError(f"{prim.GetPath()}: {key} is missing (or blocked) but {others[0]} "
                       "and other attributes of that record are authored")


def _get(prim: Usd.Prim, name: str, dtype=np.float64) -> np.ndarray:
    attr = prim.GetAttribute(name)
    value = attr.Get() if attr else None
    if value is None:
        raise RigError(f"{prim.GetPath()}: rig attribute {name} is missing")
    return np.array(value, dtype=dtype)


def _check(prim: Usd.Prim, name: str, a: np.ndarray, shape: tuple[int, ...],
           per: str = "") -> np.ndarray:
    """``a`` has ``shape`` and finite values, else a RigError naming ``name`` and, for a
    length mismatch, the attribute(s) ``per`` that define the expected length."""
    if a.shape != shape:
        why = f" (one per {per})" if per else ""
        raise RigError(f"{prim.GetPath()}: {name} has shape {a.shape}, expected {shape}{why}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise RigError(f"{prim.GetPath()}: {name} holds NaN or infinite values")
    return a


def read_palm(prim: Usd.Prim, n_points: int) -> tuple[PalmRig | None, CreaseRig | None]:
    """The palm and creases stored on a mesh prim, or (None, None) for a rig without one."""
    if not _authored(prim, "hand:palm:gridShape"):
        _none_authored(prim, "hand:palm:", "hand:palm:gridShape")
        return None, None
    shape = _get(prim, "hand:palm:gridShape", np.int64)
    if shape.shape != (2,) or shape.min() < 1:
        raise RigError(f"{prim.GetPath()}: hand:palm:gridShape must be [rows, columns], got "
                       f"{shape.tolist()}")
    rows, cols = (int(x) for x in shape)
    p = rows * cols
    grid = "grid point (hand:palm:gridShape rows x columns)"
    host = _get(prim, "hand:palm:hostTriangles", np.int64)
    _check(prim, "hand:palm:hostTriangles", host, (p * 3,), f"3 per {grid}")
    if host.size and (host.min() < 0 or host.max() >= n_points):
        raise RigError(f"{prim.GetPath()}: hand:palm:hostTriangles indexes outside the "
                            f"mesh's {n_points} points")
    bary = _check(prim, "hand:palm:hostBarycentrics",
                  _get(prim, "hand:palm:hostBarycentrics"), (p, 3), grid)
    changeable = _get(prim, "hand:palm:changeable", np.int64)
    m = len(changeable)
    if m and (changeable.min() < 0 or changeable.max() >= p):
        raise RigError(f"{prim.GetPath()}: hand:palm:changeable indexes outside the grid")
    joint_names = [str(x) for x in prim.GetAttribute("hand:palm:changeableJoints").Get() or ()]
    unknown = [j for j in joint_names if j not in JOINT_NAMES]
    if len(joint_names) != m or unknown:
        raise RigError(f"{prim.GetPath()}: hand:palm:changeableJoints must name {m} "
                            f"joints of hand:joints (unknown: {unknown})")
    samples = _get(prim, "hand:palm:bulgeSamples")
    paths = _check(prim, "hand:palm:bulgePaths", _get(prim, "hand:palm:bulgePaths"),
                   (m * len(samples), 3), "hand:palm:changeable entry and "
                   "hand:palm:bulgeSamples value").reshape(m, len(samples), 3)
    surface = SplineSurface(
        _check(prim, "hand:palm:uParams", _get(prim, "hand:palm:uParams"), (cols,),
               "column of hand:palm:gridShape"),
        _check(prim, "hand:palm:vParams", _get(prim, "hand:palm:vParams"), (rows,),
               "row of hand:palm:gridShape"),
        _get(prim, "hand:palm:uKnots"), _get(prim, "hand:palm:vKnots"),
        int(_get(prim, "hand:palm:degree", np.int64)))
    vertices = _get(prim, "hand:palm:vertices", np.int64)
    n = len(vertices)
    if n and (vertices.min() < 0 or vertices.max() >= n_points):
        raise RigError(f"{prim.GetPath()}: hand:palm:vertices indexes outside the mesh's "
                            f"{n_points} points")
    each = "hand:palm:vertices entry"
    uv = _check(prim, "hand:palm:uv", _get(prim, "hand:palm:uv"), (n, 2), each)
    offsets = _check(prim, "hand:palm:offsets", _get(prim, "hand:palm:offsets"), (n, 3), each)
    blend = _check(prim, "primvars:hand:palmBlend", _get(prim, "primvars:hand:palmBlend"),
                   (n_points,), "mesh point")[vertices]
    palm = PalmRig((rows, cols), host.reshape(p, 3), bary, changeable,
                   np.array([JOINT_NAMES.index(j) for j in joint_names], dtype=np.int64),
                   samples, paths, surface, vertices, uv, offsets, blend)
    if not _authored(prim, "hand:crease:names"):
        _none_authored(prim, "hand:crease:", "hand:crease:names")
        return palm, None
    counts = _get(prim, "hand:crease:pointCounts", np.int64)
    names = [str(x) for x in prim.GetAttribute("hand:crease:names").Get() or ()]
    k = len(names)
    each = "hand:crease:names entry"
    _check(prim, "hand:crease:pointCounts", counts, (k,), each)
    if counts.size and counts.min() < 1:
        raise RigError(f"{prim.GetPath()}: hand:crease:pointCounts must be >= 1 per crease")
    pts = _check(prim, "hand:crease:points", _get(prim, "hand:crease:points"),
                 (int(counts.sum()), 2), "point counted by hand:crease:pointCounts")
    widths = _check(prim, "hand:crease:widths", _get(prim, "hand:crease:widths"), (k,), each)
    depths = _check(prim, "hand:crease:maxDepths", _get(prim, "hand:crease:maxDepths"), (k,),
                    each)
    starts = np.concatenate([[0], np.cumsum(counts)])
    curves = [Crease(names[i], pts[starts[i]:starts[i + 1]], float(widths[i]), float(depths[i]))
              for i in range(k)]
    depth = _check(prim, "primvars:hand:creaseDepth", _get(prim, "primvars:hand:creaseDepth"),
                   (n_points,), "mesh point")[vertices]
    mp_max = _check(prim, "hand:crease:mpMaxAngles", _get(prim, "hand:crease:mpMaxAngles"), (5,))
    source = str(prim.GetAttribute("hand:crease:source").Get() or "")
    return palm, CreaseRig(curves, depth, mp_max, source)
