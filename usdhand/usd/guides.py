"""Rig guides for usdview: the rig's own geometry as ``purpose = guide`` prims beside the mesh.

Layout (docs/usd-schema.md)::

    <mesh parent>/<mesh name>Guides     Xform, purpose guide, the mesh's local transform
        sweepCurves                     BasisCurves (linear): each sweep's position curve T(t)
        sweepKeys                       Points: the sweeps' key positions (paper section 2.2)

``rig_file`` writes them at rest (:func:`write_guides`); ``bake`` gives them one time sample
per frame (:func:`animate_guides`), so a baked layer opened with guides shown moves the rig
with the skin. Each prim is one :class:`GuideKind` in :data:`GUIDE_KINDS`; more kinds (the palm
surface Mesh, its interpolation points, crease curves) are appended there and need nothing
else: authoring, baking and ``usdhand render --guides`` iterate over the list.

The mesh also gets a variant set ``handDisplay`` for viewers: ``skin`` (the default, nothing
authored) and ``weights``, whose ``primvars:displayColor`` shows the sweep weights blended
over one colour per sweep (paper Fig. 7), the colours ``render --color weights`` uses. (A
displayColor the input authors on the mesh itself is stronger than any variant and wins.)
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from usdhand.deformers.palm_stage import PosedPalmGrid
from usdhand.deformers.sweep_stage import SweepBlend
from usdhand.geometry.bspline import interpolation_operator
from usdhand.geometry.mesh import extent
from usdhand.rig.model import HandRig
from usdhand.rig.pose import concatenated_keys, pose_skeleton
from usdhand.stages.base import FrameBatch, frames_last
from usdhand.usd.vtarray import vec3f_array

CURVE_SAMPLES = 48
"""Points per sweep on the ``sweepCurves`` guide (T(t) at evenly spaced t)."""

SWEEP_COLORS = np.array([
    [0.90, 0.16, 0.14],   # thumb: red
    [0.98, 0.62, 0.05],   # index: orange
    [0.20, 0.72, 0.25],   # middle: green
    [0.12, 0.45, 0.92],   # ring: blue
    [0.62, 0.24, 0.85],   # little: purple
])
"""One colour per sweep, in sweep order (thumb first), for weights and guides alike."""

DISPLAY_VARIANT_SET = "handDisplay"


def sweep_colors(n: int) -> np.ndarray:
    """(n, 3) colours for n sweeps (the palette repeats past five)."""
    return SWEEP_COLORS[np.arange(n) % len(SWEEP_COLORS)]


def weight_colors(weights: np.ndarray) -> np.ndarray:
    """Per-vertex colours (N, 3): sweep colours blended by the sweep weights (paper Fig. 7)."""
    w = np.asarray(weights, dtype=np.float64)
    total = w.sum(axis=1, keepdims=True)
    return (w / np.where(total > 0, total, 1.0)) @ sweep_colors(w.shape[1])


@dataclass(frozen=True)
class GuideKind:
    """One guide prim: its name, USD type, and how to build its geometry.

    ``positions(rig, batch)`` -> (F, n, 3) points per frame from a :class:`FrameBatch` (its
    ``points`` are the rest mesh); ``topology(rig)`` -> attributes authored once (e.g.
    ``curveVertexCounts``, ``faceVertexCounts``/``faceVertexIndices``); ``colors(rig)`` ->
    (n, 3) per-point colours; ``width`` is a fraction of the hand length (curves, points).
    """

    name: str
    prim_type: str
    positions: Callable[[HandRig, FrameBatch], np.ndarray]
    topology: Callable[[HandRig], dict[str, np.ndarray]]
    colors: Callable[[HandRig], np.ndarray]
    width: float = 0.0
    available: Callable[[HandRig], bool] = field(default=lambda rig: True)


def _curve_params(rig: HandRig) -> list[np.ndarray]:
    return [np.linspace(k.params[0], k.params[-1], CURVE_SAMPLES) for k in rig.sweeps]


def _once(batch: FrameBatch, name: str, compute: Callable[[], np.ndarray]) -> np.ndarray:
    """``compute()`` once per batch: several guide kinds share the posed keys and palm grid."""
    return batch.once(("guides", name), compute)


def _sweep_key_positions(rig: HandRig, batch: FrameBatch) -> np.ndarray:
    """The posed key positions of every sweep: (F, total keys, 3). Each key moves rigidly
    with its bone (the positions of :func:`~usdhand.rig.pose.pose_keys`, without the key
    frames' slerp, which no guide needs)."""
    keys = _per_rig(rig, "keys", lambda: concatenated_keys(rig.sweeps))

    def compute() -> np.ndarray:
        r = keys.joints
        frames = len(batch.rotations)
        rot = np.concatenate([batch.rotations, np.broadcast_to(np.eye(3), (frames, 1, 3, 3))],
                             axis=1)[:, r]  # index -1 -> identity (forearm)
        trans = np.concatenate([batch.translations, np.zeros((frames, 1, 3))], axis=1)[:, r]
        return np.einsum("fkij,kj->fki", rot, keys.positions) + trans

    return _once(batch, "keys", compute)


def _sweep_curve_positions(rig: HandRig, batch: FrameBatch) -> np.ndarray:
    """T(t) of every sweep (the position curves of eq. (1)), posed: (F, 5 x samples, 3)."""
    op = _per_rig(rig, "curve operator", lambda: sp.block_diag(
        [interpolation_operator(k.params, t) for k, t in zip(rig.sweeps, _curve_params(rig))],
        format="csr"))
    pos = _sweep_key_positions(rig, batch)  # (F, K, 3)
    frames, keys = pos.shape[:2]
    out = op @ pos.transpose(1, 0, 2).reshape(keys, -1)
    return out.reshape(-1, frames, 3).transpose(1, 0, 2)


PALM_SAMPLES = 12
"""Samples per direction of the ``palmSurface`` guide mesh over the (u, v) square."""
CREASE_SAMPLES = 16
"""Points per crease on the ``creaseCurves`` guide."""


_RIG_CACHE: dict = {"rig": None}
"""What guides precompute for the last rig (operators, the host-vertex sweep): a bake asks
for the guides of one rig batch after batch."""


def _per_rig(rig: HandRig, name: str, compute: Callable[[], object]):
    """``compute()`` once per rig (the last rig seen, with the same palm, creases, sweeps)."""
    owner = (rig, rig.palm, rig.creases, rig.sweeps)
    if _RIG_CACHE["rig"] is None or any(a is not b for a, b in zip(_RIG_CACHE["rig"], owner)):
        _RIG_CACHE.clear()
        _RIG_CACHE["rig"] = owner
    if name not in _RIG_CACHE:
        _RIG_CACHE[name] = compute()
    return _RIG_CACHE[name]


def _host_sweep(rig: HandRig):
    """The sweeps evaluated at the palm's host-triangle vertices, and the corner index."""
    host = rig.palm.host_triangles
    ids, where = np.unique(host, return_inverse=True)
    return (SweepBlend(rig.sweeps, rig.parents, rig.bind_t[ids], rig.bind_tdh[ids],
                       rig.weights[ids]), where.reshape(host.shape))


def _posed_palm_grid(rig: HandRig):
    return PosedPalmGrid(rig)


def _palm_grid(rig: HandRig, batch: FrameBatch) -> np.ndarray:
    """The posed palm grid (F, R*C, 3) as the palm stage sees it after the sweep stage: the
    host triangles' corners by the sweeps, plus the bulge."""
    def corners() -> np.ndarray:
        sweep, where = _per_rig(rig, "host sweep", lambda: _host_sweep(rig))
        return frames_last(np.asarray(sweep(batch.rotations, batch.translations)))[where]

    def compute() -> np.ndarray:
        grid = _per_rig(rig, "palm grid", lambda: _posed_palm_grid(rig))
        return grid.from_corners(_once(batch, "corners", corners), batch.angles,
                                 batch.rotations).transpose(2, 0, 1)

    return _once(batch, "palm grid", compute)


def _palm_uv_samples() -> np.ndarray:
    g = np.linspace(0.0, 1.0, PALM_SAMPLES)
    uu, vv = np.meshgrid(g, g)
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def _palm_quads() -> dict[str, np.ndarray]:
    n = PALM_SAMPLES
    r, c = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (r * n + c).ravel()
    quads = np.stack([a, a + 1, a + n + 1, a + n], axis=1)
    return {"faceVertexCounts": np.full(len(quads), 4), "faceVertexIndices": quads.ravel()}


def _on_palm(rig: HandRig, batch: FrameBatch, uv: np.ndarray) -> np.ndarray:
    """S(u, v) of the posed palm surface at the given (u, v) (n, 2): (F, n, 3)."""
    op = _per_rig(rig, ("on palm", uv.tobytes()),
                  lambda: rig.palm.surface.operator(uv[:, 0], uv[:, 1]))
    return op @ _palm_grid(rig, batch)


def _crease_uv(rig: HandRig) -> np.ndarray:
    """Each crease polyline resampled at CREASE_SAMPLES points evenly along its length."""
    out = []
    for c in rig.creases.curves:
        pts = c.points if len(c.points) > 1 else np.repeat(c.points, 2, axis=0)
        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        s = np.linspace(0.0, along[-1], CREASE_SAMPLES)
        out.append(np.stack([np.interp(s, along, pts[:, 0]), np.interp(s, along, pts[:, 1])], 1))
    return np.concatenate(out)


GUIDE_KINDS: list[GuideKind] = [
    GuideKind(
        "sweepCurves", "BasisCurves", _sweep_curve_positions,
        topology=lambda rig: {"curveVertexCounts": np.full(len(rig.sweeps), CURVE_SAMPLES)},
        colors=lambda rig: np.repeat(sweep_colors(len(rig.sweeps)), CURVE_SAMPLES, axis=0),
        width=0.012),
    GuideKind(
        "sweepKeys", "Points", _sweep_key_positions,
        topology=lambda rig: {},
        colors=lambda rig: np.repeat(sweep_colors(len(rig.sweeps)),
                                     [len(k.positions) for k in rig.sweeps], axis=0),
        width=0.03),
    GuideKind(
        "palmSurface", "Mesh", lambda rig, batch: _on_palm(rig, batch, _palm_uv_samples()),
        topology=lambda rig: _palm_quads(),
        colors=lambda rig: np.tile([0.35, 0.75, 0.85], (PALM_SAMPLES ** 2, 1)),
        available=lambda rig: rig.palm is not None),
    GuideKind(
        "palmPoints", "Points", _palm_grid,
        topology=lambda rig: {},
        colors=lambda rig: np.where(
            np.isin(np.arange(np.prod(rig.palm.grid_shape)), rig.palm.changeable)[:, None],
            [0.9, 0.1, 0.1], [0.1, 0.8, 0.1]),
        width=0.025, available=lambda rig: rig.palm is not None),
    GuideKind(
        "creaseCurves", "BasisCurves", lambda rig, batch: _on_palm(rig, batch, _crease_uv(rig)),
        topology=lambda rig: {"curveVertexCounts": np.full(len(rig.creases.curves),
                                                           CREASE_SAMPLES)},
        colors=lambda rig: np.tile([1.0, 0.5, 0.0], (CREASE_SAMPLES * len(rig.creases.curves),
                                                     1)),
        width=0.006,
        available=lambda rig: rig.palm is not None and rig.creases is not None
        and len(rig.creases.curves) > 0),
]
"""Every guide the rig writes, in order."""


def guide_kinds(rig: HandRig) -> list[GuideKind]:
    """The kinds this rig has data for."""
    return [k for k in GUIDE_KINDS if k.available(rig)]


def guide_points(rig: HandRig, angles: np.ndarray, posed: FrameBatch | None = None,
                 swept: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Every guide's points for a batch of poses: angles (F, 25) degrees -> {name: (F, n, 3)}.

    Angles are clamped to the rig's limits silently (the deformer already warned about them).
    A caller that has already posed the batch (the bake) passes its ``posed`` FrameBatch and
    ``swept``, the sweep stage's points (F, N, 3), so that nothing is evaluated twice.
    """
    if posed is None:
        a = np.clip(np.atleast_2d(np.asarray(angles, dtype=np.float64)), rig.dofs.lower,
                    rig.dofs.upper)
        rot, trans = pose_skeleton(rig, a)
        rest = np.broadcast_to(rig.rest_points, (len(a),) + rig.rest_points.shape)
        posed = FrameBatch(a, rot, trans, rest)
    batch = FrameBatch(posed.angles, posed.rotations, posed.translations, posed.points)
    if swept is not None and rig.palm is not None:
        _once(batch, "corners",
              lambda: frames_last(np.asarray(swept), reuse=True)[rig.palm.host_triangles])
    return {k.name: k.positions(rig, batch) for k in guide_kinds(rig)}


def guides_path(mesh_path: Sdf.Path) -> Sdf.Path:
    """Where the guides of the mesh at ``mesh_path`` live: a sibling ``<name>Guides``."""
    mesh_path = Sdf.Path(mesh_path)
    return mesh_path.GetParentPath().AppendChild(f"{mesh_path.name}Guides")


def _extent(points: np.ndarray, width: float) -> Vt.Vec3fArray:
    ext = extent(points)
    ext[0] -= width / 2
    ext[1] += width / 2
    return Vt.Vec3fArray.FromNumpy(ext.astype(np.float32))


def write_guides(stage: Usd.Stage, mesh_prim: Usd.Prim, rig: HandRig) -> list[Sdf.Path]:
    """Define the guide prims of the rig on ``mesh_prim`` at rest and the mesh's
    ``handDisplay`` variants; returns the guide prim paths."""
    root_path = guides_path(mesh_prim.GetPath())
    root = UsdGeom.Xform.Define(stage, root_path)
    root.CreatePurposeAttr(UsdGeom.Tokens.guide)
    local = UsdGeom.Xformable(mesh_prim).GetLocalTransformation(Usd.TimeCode.Default())
    if local != Gf.Matrix4d(1.0):
        root.MakeMatrixXform().Set(local)
    rest = guide_points(rig, np.zeros((1, len(rig.dofs.names))))
    paths = []
    for kind in guide_kinds(rig):
        prim = stage.DefinePrim(root_path.AppendChild(kind.name), kind.prim_type)
        geom = UsdGeom.PointBased(prim)
        geom.CreatePurposeAttr(UsdGeom.Tokens.guide)
        width = kind.width * rig.frame.length
        pts = rest[kind.name][0]
        geom.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
        geom.CreateExtentAttr(_extent(pts, width))
        for name, value in kind.topology(rig).items():
            prim.CreateAttribute(name, Sdf.ValueTypeNames.IntArray, custom=False).Set(
                Vt.IntArray.FromNumpy(np.asarray(value, dtype=np.int32)))
        if kind.prim_type == "BasisCurves":
            curves = UsdGeom.BasisCurves(prim)
            curves.CreateTypeAttr(UsdGeom.Tokens.linear)
            curves.CreateWrapAttr(UsdGeom.Tokens.nonperiodic)
        if width > 0:
            widths = UsdGeom.Points(prim) if kind.prim_type == "Points" else UsdGeom.Curves(prim)
            widths.CreateWidthsAttr(Vt.FloatArray([width]))
            widths.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        color = geom.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
        color.Set(Vt.Vec3fArray.FromNumpy(kind.colors(rig).astype(np.float32)))
        paths.append(prim.GetPath())
    _display_variants(mesh_prim, weight_colors(rig.weights))
    return paths


def _display_variants(mesh_prim: Usd.Prim, colors: np.ndarray) -> None:
    """``handDisplay`` = skin (selected) | weights (displayColor = the weight colours)."""
    vset = mesh_prim.GetVariantSets().AddVariantSet(DISPLAY_VARIANT_SET)
    vset.AddVariant("skin")
    vset.AddVariant("weights")
    vset.SetVariantSelection("weights")
    with vset.GetVariantEditContext():
        pv = UsdGeom.PrimvarsAPI(mesh_prim).CreatePrimvar(
            "displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.vertex)
        pv.Set(Vt.Vec3fArray.FromNumpy(colors.astype(np.float32)))
    vset.SetVariantSelection("skin")


@dataclass(frozen=True)
class GuideTarget:
    """Where one guide prim's animation goes: its kind and its points/extent attribute paths."""

    kind: GuideKind
    points: Sdf.Path
    extent: Sdf.Path


def present_guide_kinds(stage: Usd.Stage, mesh_path: Sdf.Path, rig: HandRig
                        ) -> list[GuideKind]:
    """The guide kinds of the rig whose prims the stage has (the ones a bake animates)."""
    root = guides_path(mesh_path)
    return [k for k in guide_kinds(rig) if stage.GetPrimAtPath(root.AppendChild(k.name))]


def guide_targets(stage: Usd.Stage, mesh_path: Sdf.Path, rig: HandRig) -> list[GuideTarget]:
    """Over the guide prims the stage has, create points and extent attribute specs in its
    edit target, for :func:`write_guide_samples`."""
    root = guides_path(mesh_path)
    out = []
    for kind in present_guide_kinds(stage, mesh_path, rig):
        geom = UsdGeom.PointBased(stage.OverridePrim(root.AppendChild(kind.name)))
        out.append(GuideTarget(kind, geom.CreatePointsAttr().GetPath(),
                               geom.CreateExtentAttr().GetPath()))
    return out


def write_guide_samples(layer: Sdf.Layer, targets: list[GuideTarget], rig: HandRig,
                        points: dict[str, np.ndarray], times: list[float]) -> None:
    """One points and extent time sample per frame on each target, straight into the layer
    (``points`` from :func:`guide_points` for these ``times``)."""
    with Sdf.ChangeBlock():
        for target in targets:
            width = target.kind.width * rig.frame.length
            pts = np.ascontiguousarray(points[target.kind.name], dtype=np.float32)  # (F, n, 3)
            ext = extent(pts)
            ext[:, 0] -= width / 2
            ext[:, 1] += width / 2
            for f, t in enumerate(times):
                layer.SetTimeSample(target.points, t, vec3f_array(pts[f]))
                layer.SetTimeSample(target.extent, t, vec3f_array(ext[f]))


def animate_guides(stage: Usd.Stage, mesh_path: Sdf.Path, rig: HandRig, angles: np.ndarray,
                   times: list[float]) -> int:
    """Author one points and extent time sample per frame on each guide prim the stage has
    (over the composed definitions); returns how many guide prims were animated."""
    targets = guide_targets(stage, mesh_path, rig)
    if targets:
        write_guide_samples(stage.GetEditTarget().GetLayer(), targets, rig,
                            guide_points(rig, angles), times)
    return len(targets)
