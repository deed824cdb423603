"""Validation of a :class:`HandRig`: one small rule object per check (no pxr).

In the style of OpenUSD's validators: each rule has a name and a one-line description and
yields every :class:`Problem` it finds; :func:`validate_rig` runs a list of rules and collects
all problems at once instead of stopping at the first. Problems name the ``hand:`` attribute
the offending field is stored in (:mod:`usdhand.usd.rigio`), so a message about a rig read
from USD points the user at the attribute to look at.

Adding a rule is adding an object to :data:`RIG_RULES` (mesh rules:
:mod:`usdhand.io.mesh_rules`)::

    class PalmParamsInDomain(RigRule):
        name = "palmParamsInDomain"
        description = "palm (u, v) bindings lie inside the surface's domain"

        def check(self, rig):
            if getattr(rig, "palm", None) is not None and ...:
                yield self.error("hand:palm:binding:u", "...")

    RIG_RULES.append(PalmParamsInDomain())
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence

import numpy as np

from usdhand.anatomy import JOINT_NAMES
from usdhand.errors import RigError
from usdhand.geometry.bspline import interpolation_operator
from usdhand.problems import Problem, Rule, bad_count, errors
from usdhand.rig.foldjoints import fold_joint_keys, unbound_fold_joints
from usdhand.rig.model import SCHEMA_VERSION
from usdhand.rig.skeleton import DOF_NAMES
from usdhand.stages.registry import available

WEIGHT_SUM_TOL = 1e-4
"""How far a vertex's sweep weights may sum from 1 (they are stored as float32)."""
ORTHONORMAL_TOL = 1e-4
"""How far a key frame may be from a rotation matrix (quaternions are stored as doubles)."""
MIN_KEYS = 4
"""A cubic position curve needs at least four keys."""


class InvalidRigError(RigError):
    """A rig that failed validation; ``problems`` lists every error found."""

    def __init__(self, where: str, problems: Sequence[Problem]) -> None:
        self.problems = list(problems)
        more = f" (and {len(self.problems) - 1} more problems: run `usdhand info`)" \
            if len(self.problems) > 1 else ""
        super().__init__(f"{where}: invalid rig: {self.problems[0]}{more}")


class RigRule(Rule):
    """A rule over a :class:`usdhand.rig.model.HandRig`."""

    def check(self, rig) -> Iterator[Problem]:
        raise NotImplementedError


def _shape(a) -> tuple[int, ...]:
    return tuple(np.shape(a))


MIN_STEP = 1e-9
"""Spline parameters (key parameters, palm (u, v) parameters, bulge samples) must increase by
at least this fraction of their span: steps like 1e-311 (a corrupted value) pass ``> 0`` but
make the interpolation's divisions overflow to inf and NaN."""


def _spaced(a) -> bool:
    """``a`` is 1-D, finite, with >= 2 values increasing by >= :data:`MIN_STEP` of the span."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 1 or len(a) < 2 or bad_count(a):
        return False
    span = a[-1] - a[0]
    return bool(span > 0 and np.all(np.diff(a) >= MIN_STEP * span))


class SchemaVersionSupported(RigRule):
    name = "schemaVersionSupported"
    description = "the rig's layout version is one this usdhand reads"

    def check(self, rig):
        v = rig.schema_version
        if not (1 <= v <= SCHEMA_VERSION):
            yield self.error("hand:schemaVersion", f"version {v} is not supported (this "
                             f"usdhand reads 1..{SCHEMA_VERSION}; upgrade usdhand)")


class RestPointsFinite(RigRule):
    name = "restPointsFinite"
    description = "the rest points are an (N, 3) array of finite numbers"

    def check(self, rig):
        p = np.asarray(rig.rest_points)
        if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
            yield self.error("points", f"shape {_shape(p)}, expected (N, 3) with N > 0")
        elif bad := bad_count(p):
            yield self.error("points", f"{bad} values are NaN or infinite")


class SkeletonValid(RigRule):
    name = "skeletonValid"
    description = ("the 25 canonical joints, parents before children, finite rest positions "
                   "and axes")

    def check(self, rig):
        nj = len(JOINT_NAMES)
        if tuple(rig.joint_names) != JOINT_NAMES:
            yield self.error("hand:joints", f"{len(rig.joint_names)} joints, expected the "
                             f"{nj} canonical joints in order ({', '.join(JOINT_NAMES[:3])}, ...)")
        parents = np.asarray(rig.parents)
        if _shape(parents) != (nj,):
            yield self.error("hand:jointParents", f"shape {_shape(parents)}, expected ({nj},)")
        elif parents[0] != -1 or np.any(parents[1:] < 0) or \
                np.any(parents[1:] >= np.arange(1, nj)):
            yield self.error("hand:jointParents", "must be -1 for the wrist and name an "
                             "earlier joint for every other joint")
        for attr, a in (("hand:jointRestPositions", rig.joint_positions),
                        ("hand:jointFlexAxes", rig.axes.flex),
                        ("hand:jointAbductionAxes", rig.axes.abd),
                        ("hand:jointPalmSide", rig.axes.palm_side)):
            a = np.asarray(a)
            if _shape(a) != (nj, 3):
                yield self.error(attr, f"shape {_shape(a)}, expected ({nj}, 3)")
            elif bad := bad_count(a):
                yield self.error(attr, f"{bad} values are NaN or infinite")
            elif attr != "hand:jointRestPositions":
                norm = np.linalg.norm(a, axis=1)
                off = (norm > 1e-9) & (np.abs(norm - 1.0) > 1e-4)
                if np.any(off):
                    j = int(np.nonzero(off)[0][0])
                    yield self.error(attr, f"axis of {JOINT_NAMES[j]} has length "
                                     f"{norm[j]:.4g}, expected 1 (or 0: no such DOF)")
        rest = np.asarray(rig.axes.rest_flex_deg)
        if _shape(rest) != (nj,) or bad_count(rest):
            yield self.error("hand:jointRestFlex", f"expected {nj} finite angles")


class FrameValid(RigRule):
    name = "frameValid"
    description = "the hand frame is finite, has a positive size and a known side"

    def check(self, rig):
        f = rig.frame
        for attr, v in (("hand:frame:origin", f.origin), ("hand:frame:fingerDirection",
                        f.finger_dir), ("hand:frame:radial", f.radial),
                        ("hand:frame:palmNormal", f.palm_normal)):
            if _shape(v) != (3,) or bad_count(np.asarray(v)):
                yield self.error(attr, "expected 3 finite numbers")
        for attr, v in (("hand:frame:length", f.length), ("hand:frame:palmWidth",
                                                           f.palm_width)):
            if not (np.isfinite(v) and v > 0):
                yield self.error(attr, f"{v!r} is not a positive length")
        if f.side not in ("left", "right"):
            yield self.error("hand:side", f"{f.side!r}, expected left or right")
        mpu = rig.meters_per_unit
        if not (np.isfinite(mpu) and mpu > 0):
            yield self.error("metersPerUnit", f"{mpu!r} is not a positive number")


class DofsKnown(RigRule):
    name = "dofsKnown"
    description = "DOF names are known and unique"

    def check(self, rig):
        names = list(rig.dofs.names)
        unknown = [d for d in names if d not in DOF_NAMES]
        if unknown:
            yield self.error("hand:dof:names", f"unknown DOF name(s) {', '.join(unknown)}")
        if len(set(names)) != len(names):
            yield self.error("hand:dof:names", "DOF names repeat")


class LimitsSane(RigRule):
    name = "limitsSane"
    description = "one finite [lower, upper] range per DOF that contains the rest pose (0)"

    def check(self, rig):
        n = len(rig.dofs.names)
        lo, hi = np.asarray(rig.dofs.lower), np.asarray(rig.dofs.upper)
        for attr, a in (("hand:dof:lowerLimits", lo), ("hand:dof:upperLimits", hi)):
            if _shape(a) != (n,):
                yield self.error(attr, f"{a.size} values for {n} DOFs")
                return
            if bad := bad_count(a):
                yield self.error(attr, f"{bad} values are NaN or infinite")
                return
        wrong = [rig.dofs.names[i] for i in np.nonzero(~((lo <= 0) & (0 <= hi)
                                                         & (hi - lo <= 360)))[0]]
        if wrong:
            yield self.error("hand:dof:lowerLimits", f"limits of {', '.join(wrong)} must "
                             "satisfy lower <= 0 <= upper within one turn")


class SweepKeysValid(RigRule):
    name = "sweepKeysValid"
    description = ("every sweep has at least four finite keys on rig joints, rotation key "
                   "frames, blends in [0, 1] and strictly increasing parameters from 0 to 1")

    def check(self, rig):
        nj = len(rig.joint_names)
        if not rig.sweeps:
            yield self.error("hand:sweep:names", "no sweeps")
        for s in rig.sweeps:
            k = len(s.positions)
            where = f"sweep {s.name!r}"
            if k < MIN_KEYS:
                yield self.error("hand:sweep:keyCounts", f"{where} has {k} keys, needs "
                                 f">= {MIN_KEYS} (cubic curve)")
                continue
            if _shape(s.positions) != (k, 3) or bad_count(s.positions):
                yield self.error("hand:sweep:keyRestPositions",
                                 f"{where}: expected {k} finite points")
            frames = np.asarray(s.frames)
            if _shape(frames) != (k, 3, 3) or bad_count(frames):
                yield self.error("hand:sweep:keyRestOrientations",
                                 f"{where}: expected {k} finite rotations")
            else:
                err = np.abs(np.swapaxes(frames, 1, 2) @ frames - np.eye(3)).max()
                if err > ORTHONORMAL_TOL or np.any(np.linalg.det(frames) < 0):
                    yield self.error("hand:sweep:keyRestOrientations",
                                     f"{where}: a key frame is not a rotation "
                                     "(quaternion not unit length)")
            joints = np.asarray(s.joints)
            if _shape(joints) != (k,) or np.any(joints < -1) or np.any(joints >= nj):
                yield self.error("hand:sweep:keyJoints",
                                 f"{where}: key joints must index the {nj} joints (or -1)")
            blend = np.asarray(s.blend)
            if _shape(blend) != (k,) or not np.all((blend >= 0) & (blend <= 1)):
                yield self.error("hand:sweep:keyBlend", f"{where}: blends must lie in [0, 1]")
            p = np.asarray(s.params)
            if _shape(p) != (k,) or not _spaced(p) or \
                    abs(p[0]) > 1e-12 or abs(p[-1] - 1) > 1e-12:
                yield self.error("hand:sweep:keyRestPositions",
                                 f"{where}: key parameters must increase strictly from 0 to "
                                 "1 (two keys coincide?)")


class BindingsValid(RigRule):
    name = "bindingsValid"
    description = "one finite (t, theta, d, h) binding per vertex and sweep, t in [0, 1]"

    def check(self, rig):
        n, s = rig.n_points, len(rig.sweeps)
        t, tdh = np.asarray(rig.bind_t), np.asarray(rig.bind_tdh)
        if _shape(t) != (n, s):
            yield self.error("hand:binding:t", f"shape {_shape(t)}, expected ({n}, {s})")
        elif bad := bad_count(t):
            yield self.error("hand:binding:t", f"{bad} values are NaN or infinite")
        elif t.size and (t.min() < -1e-6 or t.max() > 1 + 1e-6):
            yield self.error("hand:binding:t", f"values span [{t.min():.7g}, {t.max():.7g}], "
                             "outside the curve's domain [0, 1]")
        if _shape(tdh) != (n, s, 3):
            yield self.error("hand:binding:theta", f"shape {_shape(tdh)[:2]}, expected "
                             f"({n}, {s})")
            return
        for c, attr in enumerate(("hand:binding:theta", "hand:binding:d", "hand:binding:h")):
            if bad := bad_count(tdh[..., c]):
                yield self.error(attr, f"{bad} values are NaN or infinite")
        if np.any(tdh[..., 1] < 0):
            yield self.error("hand:binding:d", "negative distances")


class FoldJointsBound(RigRule):
    name = "foldJointsBound"
    description = ("every fold joint (MP, PIP, DIP; thumb MP, IP) has vertices bound mostly "
                   "to its sweep near it, which the fold stages measure the skin by")

    def check(self, rig):
        n, s = rig.n_points, len(rig.sweeps)
        t, w = np.asarray(rig.bind_t), np.asarray(rig.weights)
        if _shape(t) != (n, s) or _shape(w) != (n, s) or bad_count(t) or bad_count(w):
            return  # bindingsValid and weightsNormalized report these
        if any(len(k.params) < MIN_KEYS or bad_count(k.params) for k in rig.sweeps):
            return  # sweepKeysValid reports these
        missing = unbound_fold_joints(rig)
        if missing:
            names = ", ".join(j for _, j, _ in missing[:3]) + (", ..." if len(missing) > 3
                                                                else "")
            total = sum(len(list(fold_joint_keys(k))) for k in rig.sweeps)
            yield self.error("hand:binding:t", f"no vertex is bound near {len(missing)} of "
                             f"the {total} fold joints ({names}; bound: t near the joint and "
                             "primvars:hand:sweepWeights >= 0.5): the rig has no skin there "
                             "(re-run `usdhand rig`)")


class WeightsNormalized(RigRule):
    name = "weightsNormalized"
    description = "sweep weights are finite, non-negative and sum to 1 per vertex"

    def check(self, rig):
        attr = "primvars:hand:sweepWeights"
        n, s = rig.n_points, len(rig.sweeps)
        w = np.asarray(rig.weights)
        if _shape(w) != (n, s):
            yield self.error(attr, f"shape {_shape(w)}, expected ({n}, {s})")
            return
        if bad := bad_count(w):
            yield self.error(attr, f"{bad} values are NaN or infinite")
            return
        if np.any(w < 0):
            yield self.error(attr, f"{int(np.sum(w < 0))} negative weights")
        off = np.abs(w.sum(axis=1) - 1.0) > WEIGHT_SUM_TOL
        if np.any(off):
            i = int(np.nonzero(off)[0][0])
            yield self.error(attr, f"{int(off.sum())} vertices' weights do not sum to 1 "
                             f"(vertex {i}: {w[i].sum():.6g})")


class DeformersKnown(RigRule):
    name = "deformersKnown"
    description = "the deformer stack is non-empty and names registered stages"

    def check(self, rig):
        known = available()
        if not rig.deformers:
            yield self.error("hand:deformers", "empty deformer stack")
        unknown = [d for d in rig.deformers if d not in known]
        if unknown:
            yield self.error("hand:deformers", f"unknown stage(s) {', '.join(unknown)}; "
                             f"known: {', '.join(known)}")


class PalmValid(RigRule):
    name = "palmValid"
    description = ("the palm grid lies on the mesh, its parameters and knots make a cubic "
                   "interpolant, and palm bindings lie inside the surface's domain")

    def check(self, rig):
        palm = getattr(rig, "palm", None)
        if palm is None:
            return
        rows, cols = palm.grid_shape
        if rows < 4 or cols < 4:
            yield self.error("hand:palm:gridShape", f"{rows} x {cols}: a cubic surface needs "
                             "at least 4 x 4 interpolation points")
            return
        host = palm.host_triangles
        if host.size and (host.min() < 0 or host.max() >= rig.n_points):
            yield self.error("hand:palm:hostTriangles", "indexes outside the mesh's points")
        bary = palm.host_barycentric
        if bad_count(bary) or np.abs(bary.sum(axis=1) - 1).max(initial=0) > 1e-6 \
                or bary.min(initial=0) < -1e-9:
            yield self.error("hand:palm:hostBarycentrics", "not barycentric coordinates "
                             "(finite, >= 0, summing to 1)")
        s = palm.surface
        for attr, params, knots in (("u", s.u_params, s.u_knots), ("v", s.v_params, s.v_knots)):
            if not _spaced(params) or params[0] != 0 or params[-1] != 1:
                yield self.error(f"hand:palm:{attr}Params", "must increase strictly from 0 to 1")
            if len(knots) != len(params) + s.degree + 1 or np.any(np.diff(knots) < 0) \
                    or bad_count(knots):
                yield self.error(f"hand:palm:{attr}Knots", f"{len(knots)} knots, expected a "
                                 f"non-decreasing vector of {len(params) + s.degree + 1}")
                continue
            try:  # Schoenberg-Whitney, and the domain [0, 1] inside the knots' base interval
                interpolation_operator(params, np.array([0.0, 1.0]), s.degree, 0, knots)
                if knots[s.degree] > 0 or knots[-s.degree - 1] < 1:
                    raise ValueError("the knots do not cover [0, 1]")
            except (ValueError, np.linalg.LinAlgError) as exc:
                yield self.error(f"hand:palm:{attr}Knots", "not an interpolating knot vector "
                                 f"for hand:palm:{attr}Params ({exc})")
        uv = palm.uv
        if bad_count(uv) or uv.min(initial=0) < 0 or uv.max(initial=0) > 1:
            yield self.error("hand:palm:uv", "palm bindings must be finite and inside the "
                             "surface's domain [0, 1]^2")
        if bad_count(palm.offsets):
            yield self.error("hand:palm:offsets", f"{bad_count(palm.offsets)} non-finite values")
        if bad_count(palm.blend) or palm.blend.min(initial=0) < 0 \
                or palm.blend.max(initial=0) > 1:
            yield self.error("primvars:hand:palmBlend", "must be finite and within [0, 1]")
        if bad_count(palm.bulge_paths):
            yield self.error("hand:palm:bulgePaths", "non-finite values")
        if not _spaced(palm.bulge_samples):
            yield self.error("hand:palm:bulgeSamples", "must be finite and increase strictly "
                             f"(steps of at least {MIN_STEP:g} of their span)")
        not_mp = [JOINT_NAMES[j] for j in palm.changeable_joints
                  if not JOINT_NAMES[j].endswith("_mp")]
        if not_mp:
            yield self.error("hand:palm:changeableJoints", f"not MP joints: {', '.join(not_mp)}")


class CreasesValid(RigRule):
    name = "creasesValid"
    description = "crease curves lie in the palm's (u, v) square, depths are finite and >= 0"

    def check(self, rig):
        creases = getattr(rig, "creases", None)
        if creases is None:
            return
        for c in creases.curves:
            if bad_count(c.points) or c.points.min(initial=0) < 0 or c.points.max(initial=0) > 1:
                yield self.error("hand:crease:points", f"crease {c.name}: (u, v) outside [0, 1]")
            if not (np.isfinite(c.width) and c.width > 0):
                yield self.error("hand:crease:widths", f"crease {c.name}: width must be > 0")
            if not (np.isfinite(c.depth) and c.depth >= 0):
                yield self.error("hand:crease:maxDepths", f"crease {c.name}: depth must be >= 0")
        d = creases.vertex_depth
        if bad_count(d) or d.min(initial=0) < 0:
            yield self.error("primvars:hand:creaseDepth", "must be finite and >= 0")
        m = creases.mp_max
        if _shape(m) != (5,) or bad_count(m) or np.any(m <= 0):
            yield self.error("hand:crease:mpMaxAngles", "needs 5 positive MP maxima (degrees)")


class StagesHaveData(RigRule):
    name = "stagesHaveData"
    description = "the palm, crease and volume stages of the stack have their data"

    def check(self, rig):
        if "palm" in rig.deformers and getattr(rig, "palm", None) is None:
            yield self.error("hand:deformers", "the palm stage needs hand:palm:* data (re-run "
                             "`usdhand rig`)")
        if "crease" in rig.deformers and getattr(rig, "creases", None) is None:
            yield self.error("hand:deformers", "the crease stage needs hand:crease:* data "
                             "(re-run `usdhand rig`)")
        if "volume" in rig.deformers and getattr(rig, "triangles", None) is None:
            yield self.error("hand:deformers", "the volume stage needs the mesh's faces "
                             "(faceVertexCounts/faceVertexIndices)")


class SkinWeightsValid(RigRule):
    name = "skinWeightsValid"
    description = ("the input's joint skin weights (when stored) are (vertices, K) indices of "
                   "rig joints with finite, non-negative weights summing to 1 per vertex")

    def check(self, rig):
        idx, w = getattr(rig, "skin_indices", None), getattr(rig, "skin_weights", None)
        if idx is None and w is None:
            return
        if idx is None or w is None:
            yield self.error("hand:skin:jointWeights", "jointIndices and jointWeights must "
                             "both be stored, or neither")
            return
        n = rig.n_points
        if len(_shape(idx)) != 2 or _shape(idx) != _shape(w) or _shape(idx)[0] != n:
            yield self.error("hand:skin:jointIndices", f"shapes {_shape(idx)} and {_shape(w)}, "
                             f"expected the same ({n}, K)")
            return
        bad = (idx < 0) | (idx >= len(rig.joint_names))
        if np.any(bad):
            yield self.error("hand:skin:jointIndices", f"{int(bad.sum())} indices outside "
                             f"[0, {len(rig.joint_names)}) (one per hand:joints entry)")
        if nonfinite := bad_count(w):
            yield self.error("hand:skin:jointWeights", f"{nonfinite} values are NaN or infinite")
            return
        if np.any(w < 0):
            yield self.error("hand:skin:jointWeights", f"{int(np.sum(w < 0))} negative weights")
        off = np.abs(np.sum(w, axis=1, dtype=np.float64) - 1.0) > WEIGHT_SUM_TOL
        if np.any(off):
            i = int(np.nonzero(off)[0][0])
            yield self.error("hand:skin:jointWeights", f"{int(off.sum())} vertices' weights "
                             f"do not sum to 1 (vertex {i}: {w[i].sum():.6g})")


RIG_RULES: list[RigRule] = [
    SchemaVersionSupported(), RestPointsFinite(), SkeletonValid(), FrameValid(), DofsKnown(),
    LimitsSane(), SweepKeysValid(), BindingsValid(), WeightsNormalized(), FoldJointsBound(),
    DeformersKnown(), PalmValid(), CreasesValid(), StagesHaveData(), SkinWeightsValid(),
]
"""The rules :func:`validate_rig` runs by default, in order; append to add one."""


def validate_rig(rig, rules: Iterable[RigRule] | None = None) -> list[Problem]:
    """Every problem the rules find in ``rig`` (errors and warnings), in rule order."""
    return [p for rule in (RIG_RULES if rules is None else rules) for p in rule.run(rig)]


def check_rig(rig, where: str = "rig") -> None:
    """Raise :class:`InvalidRigError` listing every error :func:`validate_rig` finds."""
    found = errors(validate_rig(rig))
    if found:
        raise InvalidRigError(where, found)
