"""Validation of a rigged mesh prim: the stored ``hand:`` attributes, the pose, baked points.

Rules are small objects (:class:`PrimRule`), one per check, run in order by
:func:`validate_rig_prim`, which collects every problem before anything is built from the
data: first the attribute rules below (present, right type, right length, finite), then, when
those pass, the rig is read and the pure rig rules of :mod:`usdhand.rig.rig_rules` run on it.
:func:`check_rig_prim` is the raising wrapper every reader uses (``read_rig``, ``bake``,
``render``): an invalid rig never produces output. Add a rule by appending to
:data:`PRIM_RULES`; add an attribute to :data:`ATTRIBUTES`.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from pxr import Sdf, Tf, Usd

from usdhand.geometry.mesh import triangulate
from usdhand.io.mesh_rules import index_range_problem, validate_mesh
from usdhand.problems import ERROR, Problem, Rule, errors
from usdhand.rig.model import SCHEMA_VERSION, HandRig
from usdhand.rig.rig_rules import RIG_RULES, InvalidRigError, validate_rig
from usdhand.rig.skeleton import DOF_NAMES
from usdhand.usd.poseio import pose_times
from usdhand.usd.rigio import has_rig, read_unchecked

T = Sdf.ValueTypeNames

J, D, S, K, NS = ("hand:joints entry", "hand:dof:names entry", "hand:sweep:names entry",
                  "key: the sum of hand:sweep:keyCounts",
                  "vertex and sweep: points x hand:sweep:names")
"""Length kinds: an attribute holds one value per joint, DOF, sweep, key or (vertex, sweep);
each names the attributes that define it, so a mismatch message points at both sides."""


@dataclass(frozen=True)
class AttributeSpec:
    """What :func:`usdhand.usd.rigio.write_rig` authors: a name, a value type and a length."""

    name: str
    type: Sdf.ValueTypeName
    length: str | None = None
    """None for a scalar, else one of J, D, S, K, NS, or "any" (a non-empty array)."""
    required: bool = True


ATTRIBUTES: list[AttributeSpec] = [
    AttributeSpec("hand:schemaVersion", T.Int),
    AttributeSpec("hand:side", T.Token),
    AttributeSpec("hand:deformers", T.TokenArray, "any"),
    AttributeSpec("hand:weights:method", T.Token),
    AttributeSpec("hand:frame:origin", T.Point3d),
    AttributeSpec("hand:frame:fingerDirection", T.Vector3d),
    AttributeSpec("hand:frame:radial", T.Vector3d),
    AttributeSpec("hand:frame:palmNormal", T.Vector3d),
    AttributeSpec("hand:frame:length", T.Double),
    AttributeSpec("hand:frame:palmWidth", T.Double),
    AttributeSpec("hand:joints", T.TokenArray, "any"),
    AttributeSpec("hand:sourceJoints", T.TokenArray, required=False),
    AttributeSpec("hand:jointParents", T.IntArray, J),
    AttributeSpec("hand:jointRestPositions", T.Point3dArray, J),
    AttributeSpec("hand:jointFlexAxes", T.Vector3dArray, J),
    AttributeSpec("hand:jointAbductionAxes", T.Vector3dArray, J),
    AttributeSpec("hand:jointPalmSide", T.Vector3dArray, J),
    AttributeSpec("hand:jointRestFlex", T.DoubleArray, J),
    AttributeSpec("hand:dof:names", T.TokenArray, "any"),
    AttributeSpec("hand:dof:lowerLimits", T.FloatArray, D),
    AttributeSpec("hand:dof:upperLimits", T.FloatArray, D),
    AttributeSpec("hand:sweep:names", T.TokenArray, "any"),
    AttributeSpec("hand:sweep:keyCounts", T.IntArray, S),
    AttributeSpec("hand:sweep:keyJoints", T.IntArray, K),
    AttributeSpec("hand:sweep:keyBlend", T.FloatArray, K),
    AttributeSpec("hand:sweep:keyRestPositions", T.Point3dArray, K),
    AttributeSpec("hand:sweep:keyRestOrientations", T.QuatdArray, K),
    AttributeSpec("hand:binding:t", T.FloatArray, NS),
    AttributeSpec("hand:binding:theta", T.FloatArray, NS),
    AttributeSpec("hand:binding:d", T.FloatArray, NS),
    AttributeSpec("hand:binding:h", T.FloatArray, NS),
    AttributeSpec("primvars:hand:sweepWeights", T.FloatArray, NS),
    # the palm surface and creases (schema version 2; absent on version-1 rigs)
    AttributeSpec("hand:palm:gridShape", T.IntArray, "any", required=False),
    AttributeSpec("hand:palm:hostTriangles", T.IntArray, "any", required=False),
    AttributeSpec("hand:palm:hostBarycentrics", T.Double3Array, "any", required=False),
    AttributeSpec("hand:palm:changeable", T.IntArray, "any", required=False),
    AttributeSpec("hand:palm:changeableJoints", T.TokenArray, "any", required=False),
    AttributeSpec("hand:palm:bulgeSamples", T.DoubleArray, "any", required=False),
    AttributeSpec("hand:palm:bulgePaths", T.Vector3dArray, "any", required=False),
    AttributeSpec("hand:palm:uParams", T.DoubleArray, "any", required=False),
    AttributeSpec("hand:palm:vParams", T.DoubleArray, "any", required=False),
    AttributeSpec("hand:palm:uKnots", T.DoubleArray, "any", required=False),
    AttributeSpec("hand:palm:vKnots", T.DoubleArray, "any", required=False),
    AttributeSpec("hand:palm:vertices", T.IntArray, required=False),
    AttributeSpec("hand:palm:uv", T.Float2Array, required=False),
    AttributeSpec("hand:palm:offsets", T.Float3Array, required=False),
    AttributeSpec("hand:crease:names", T.TokenArray, required=False),
    AttributeSpec("hand:crease:pointCounts", T.IntArray, required=False),
    AttributeSpec("hand:crease:points", T.Float2Array, required=False),
    AttributeSpec("hand:crease:widths", T.FloatArray, required=False),
    AttributeSpec("hand:crease:maxDepths", T.FloatArray, required=False),
    AttributeSpec("hand:crease:mpMaxAngles", T.FloatArray, required=False),
    # the input's own joint skin weights, K per vertex (for the lbs/dqs stages; optional)
    AttributeSpec("hand:skin:jointIndices", T.IntArray, "any", required=False),
    AttributeSpec("hand:skin:jointWeights", T.FloatArray, "any", required=False),
]
"""The stored rig (docs/usd-schema.md). Palm/crease attributes join this list."""

_FLOATING = {t.type for t in (T.Float, T.Double, T.Half, T.FloatArray, T.DoubleArray,
                              T.HalfArray, T.Point3d, T.Vector3d, T.Point3dArray,
                              T.Vector3dArray, T.Point3f, T.Point3fArray, T.Vector3f,
                              T.Vector3fArray, T.QuatdArray, T.QuatfArray, T.QuathArray)}


_DEFAULT = Usd.TimeCode.Default()


def _get(prim: Usd.Prim, name: str, time: Usd.TimeCode = _DEFAULT):
    """An attribute's value, or None when it is missing or unreadable (corrupt data)."""
    attr = prim.GetAttribute(name)
    if not attr:
        return None
    try:
        return attr.Get(time)
    except Tf.ErrorException:
        return None


def _len(value) -> int:
    try:
        return len(value)
    except TypeError:
        return -1


class PrimRule(Rule):
    """A rule over a rigged mesh prim; ``check(prim, context)`` where ``context`` holds the
    lengths the attribute rules derived (:func:`lengths`) and what the caller needs."""

    def check(self, prim: Usd.Prim, context: dict) -> Iterator[Problem]:
        raise NotImplementedError


class SchemaVersionReadable(PrimRule):
    name = "schemaVersionReadable"
    description = "hand:schemaVersion is authored and not newer than this usdhand"

    def check(self, prim, context):
        v = _get(prim, "hand:schemaVersion")
        if isinstance(v, int) and v > SCHEMA_VERSION:
            yield self.error("hand:schemaVersion", f"version {v} is newer than this usdhand "
                             f"supports ({SCHEMA_VERSION}); upgrade usdhand")
        elif isinstance(v, int) and v < 1:
            yield self.error("hand:schemaVersion", f"version {v} is not a valid version")


class PointsValid(PrimRule):
    name = "pointsValid"
    description = "the mesh has finite rest points and indices that refer to them"

    def check(self, prim, context):
        pts = _get(prim, "points")
        if pts is None or len(pts) == 0:
            yield self.error("points", "the mesh has no rest points (default value)")
            return
        a = np.asarray(pts, dtype=np.float64)
        if not np.all(np.isfinite(a)):
            yield self.error("points", f"{int(np.sum(~np.isfinite(a)))} values are NaN or "
                             "infinite")
        counts, idx = _get(prim, "faceVertexCounts"), _get(prim, "faceVertexIndices")
        if counts is None or idx is None:
            yield self.error("faceVertexIndices", "the mesh has no topology")
            return
        counts, idx = np.asarray(counts, dtype=np.int64), np.asarray(idx, dtype=np.int64)
        if int(counts.sum()) != len(idx) or (len(counts) and counts.min() < 3):
            yield self.error("faceVertexCounts", f"counts sum to {int(counts.sum())} for "
                             f"{len(idx)} indices (or a face has fewer than 3 corners)")
        elif msg := index_range_problem(idx, len(a)):
            yield self.error("faceVertexIndices", msg)


def lengths(prim: Usd.Prim) -> dict[str, int | None]:
    """The expected length of each kind, from the attributes that define it (None: unknown)."""
    n = _len(_get(prim, "points"))
    counts = _get(prim, "hand:sweep:keyCounts")
    s = _len(_get(prim, "hand:sweep:names"))
    k = int(np.sum(counts)) if counts is not None and len(counts) == s and \
        min(counts, default=0) >= 0 else None
    return {J: _len(_get(prim, "hand:joints")), D: _len(_get(prim, "hand:dof:names")),
            S: s, K: k, NS: n * s if n >= 0 and s >= 0 else None}


class AttributesPresent(PrimRule):
    name = "attributesPresent"
    description = "every rig attribute is authored, with its schema type and length"

    def check(self, prim, context):
        want = context["lengths"]
        for spec in ATTRIBUTES:
            attr = prim.GetAttribute(spec.name)
            if not attr or not attr.HasAuthoredValue():
                if spec.required:
                    yield self.error(spec.name, "missing")
                continue
            if attr.GetTypeName().type != spec.type.type:
                yield self.error(spec.name, f"type {attr.GetTypeName()}, expected {spec.type}")
                continue
            value = _get(prim, spec.name)
            if value is None:
                yield self.error(spec.name, "cannot be read (corrupted data)")
                continue
            if spec.type.type in _FLOATING:
                a = np.asarray(value, dtype=np.float64)
                if not np.all(np.isfinite(a)):
                    yield self.error(spec.name, f"{int(np.sum(~np.isfinite(a)))} values are "
                                     "NaN or infinite")
            if spec.length is None:
                continue
            n, expected = _len(value), want.get(spec.length)
            if spec.length == "any":
                if n < 1:
                    yield self.error(spec.name, "is empty")
            elif expected is not None and n != expected:
                yield self.error(spec.name, f"{n} values, expected {expected} (one per "
                                 f"{spec.length})")
            if spec.name == "hand:sweep:keyCounts" and n > 0 and min(value) < 4:
                yield self.error(spec.name, f"a sweep has {min(value)} keys, needs >= 4")
            if spec.name == "hand:dof:names":
                unknown = [str(d) for d in value if d not in DOF_NAMES]
                if unknown:
                    yield self.error(spec.name, f"unknown DOF name(s) {', '.join(unknown)}")


class PoseValid(PrimRule):
    name = "poseValid"
    description = ("hand:pose:dofs names known DOFs once each; every hand:pose:angles sample "
                   "has one finite angle per DOF")

    def check(self, prim, context):
        dofs = _get(prim, "hand:pose:dofs")
        attr = prim.GetAttribute("hand:pose:angles")
        has_angles = bool(attr) and (attr.GetNumTimeSamples() > 0 or attr.HasAuthoredValue())
        if dofs is not None:
            unknown = [str(d) for d in dofs if d not in DOF_NAMES]
            if unknown:
                yield self.error("hand:pose:dofs", f"unknown DOF name(s) {', '.join(unknown)}")
            if len(set(dofs)) != len(dofs):
                yield self.error("hand:pose:dofs", "DOF names repeat")
        if not has_angles:
            return
        if dofs is None:
            yield self.error("hand:pose:dofs", "missing (hand:pose:angles is authored)")
            return
        if attr.GetTypeName().type != T.FloatArray.type:
            yield self.error("hand:pose:angles", f"type {attr.GetTypeName()}, expected "
                             "float[]")
            return
        times = [Usd.TimeCode(t) for t in attr.GetTimeSamples()] or [Usd.TimeCode.Default()]
        for tc in times:
            when = "default" if tc.IsDefault() else f"time {tc.GetValue():g}"
            v = _get(prim, "hand:pose:angles", tc)
            if v is None:
                yield self.error("hand:pose:angles", f"no readable value at {when}")
                return
            if len(v) != len(dofs):
                yield self.error("hand:pose:angles", f"{len(v)} angles at {when}, expected "
                                 f"{len(dofs)} (one per hand:pose:dofs entry)")
                return
            if len(v) and not np.all(np.isfinite(np.asarray(v, dtype=np.float64))):
                yield self.error("hand:pose:angles", f"NaN or infinite angle at {when}")
                return


class PoseSamplesPresent(PrimRule):
    name = "poseSamplesPresent"
    description = "a pose to bake: hand:pose:angles samples or a bound SkelAnimation"

    def check(self, prim, context):
        if not context.get("needs_pose"):
            return
        attr = prim.GetAttribute("hand:pose:angles")
        if not pose_times(prim) and not (attr and attr.HasAuthoredValue()):
            yield self.error("hand:pose:angles", "no pose time samples (run `usdhand "
                             "animate`, or bind a SkelAnimation)")


class BakedPointsValid(PrimRule):
    name = "bakedPointsValid"
    description = "every time sample of points has one finite point per vertex"

    def check(self, prim, context):
        attr = prim.GetAttribute("points")
        n = _len(_get(prim, "points"))
        for t in (attr.GetTimeSamples() if attr else []):
            v = _get(prim, "points", Usd.TimeCode(t))
            if v is None or len(v) != n:
                yield self.error("points", f"{_len(v) if v is not None else 'no'} points at "
                                 f"time {t:g}, expected {n}")
                return
            if not np.all(np.isfinite(np.asarray(v, dtype=np.float64))):
                yield self.error("points", f"NaN or infinite points at time {t:g}")
                return


class SkinInfluencesShaped(PrimRule):
    name = "skinInfluencesShaped"
    description = ("hand:skin:jointIndices and hand:skin:jointWeights are stored together, "
                   "with the same number of values, K per point")

    def check(self, prim, context):
        idx, w = _get(prim, "hand:skin:jointIndices"), _get(prim, "hand:skin:jointWeights")
        if idx is None and w is None:
            return
        if idx is None or w is None:
            missing = "jointIndices" if idx is None else "jointWeights"
            yield self.error(f"hand:skin:{missing}", "missing (the other hand:skin: array is "
                             "authored)")
            return
        n = _len(_get(prim, "points"))
        if len(idx) != len(w):
            yield self.error("hand:skin:jointWeights", f"{len(w)} values, expected {len(idx)} "
                             "(one per hand:skin:jointIndices entry)")
        elif n > 0 and len(idx) % n:
            yield self.error("hand:skin:jointIndices", f"{len(idx)} values, not a multiple "
                             f"of the {n} points")


PRIM_RULES: list[PrimRule] = [
    SchemaVersionReadable(), PointsValid(), AttributesPresent(), PoseValid(),
    PoseSamplesPresent(), BakedPointsValid(), SkinInfluencesShaped(),
]
"""Attribute-level rules, run before the rig is read; append to add one."""


def validate_rig_prim(prim: Usd.Prim, needs_pose: bool = False,
                      rules: Iterable[PrimRule] | None = None,
                      rig_rules=None, mesh: bool = True) -> list[Problem]:
    """Every problem of the rig on ``prim``: attribute rules, then (when they found no error)
    the rig rules and mesh warnings. Locations are ``<prim path>.<attribute>``."""
    problems, _ = validate_and_read(prim, needs_pose, rules, rig_rules, mesh)
    return problems


def validate_and_read(prim: Usd.Prim, needs_pose: bool = False,
                      rules: Iterable[PrimRule] | None = None, rig_rules=None,
                      mesh: bool = True):
    """(problems, rig): as :func:`validate_rig_prim`, plus the rig when it could be read
    (None when an attribute rule found an error)."""
    path = str(prim.GetPath())
    if not has_rig(prim):
        return [Problem("hasRig", path, "no HandRigAPI rig on this prim (run `usdhand rig` "
                        "first)")], None
    context = {"lengths": lengths(prim), "needs_pose": needs_pose}
    found = [p for rule in (PRIM_RULES if rules is None else rules)
             for p in rule.run(prim, context)]
    if errors(found):
        return [p.at(path) for p in found], None
    try:
        rig = read_unchecked(prim)
    except (ValueError, IndexError, TypeError, Tf.ErrorException) as exc:
        msg = " ".join(str(exc).split())
        return [p.at(path) for p in found] + \
            [Problem("readable", path, f"the rig cannot be read ({msg})")], None
    found += validate_rig(rig, RIG_RULES if rig_rules is None else rig_rules)
    if mesh and not errors(found):
        found += validate_mesh(rig.rest_points, triangulate(
            np.asarray(_get(prim, "faceVertexCounts")), np.asarray(_get(prim,
                                                                        "faceVertexIndices"))))
    return [p.at(path) for p in found], rig


def check_rig_prim(prim: Usd.Prim, needs_pose: bool = False):
    """Validate the rig on ``prim`` and return it (:class:`HandRig`); raise
    :class:`InvalidRigError` (a :class:`RigError`) listing every error otherwise. Warnings
    are not raised (mesh warnings are given when the rig is built)."""
    problems, rig = validate_and_read(prim, needs_pose, mesh=False)
    bad = [p for p in problems if p.severity == ERROR]
    if bad:
        layer = prim.GetStage().GetRootLayer()
        raise InvalidRigError(layer.realPath or layer.identifier, bad)
    return rig



def read_rig(prim: Usd.Prim, validate: bool = True) -> HandRig:
    """Rebuild the :class:`HandRig` stored on a mesh prim (its rest points: the default).

    With ``validate`` (the default) every attribute and rig rule of this module runs first,
    so corrupted data raises a :class:`RigError` naming the attribute instead of producing a
    broken rig; without, :func:`usdhand.usd.rigio.read_unchecked`.
    """
    return check_rig_prim(prim) if validate else read_unchecked(prim)

__all__ = ["ATTRIBUTES", "PRIM_RULES", "AttributeSpec", "PrimRule", "check_rig_prim", "lengths",
           "read_rig", "validate_and_read", "validate_rig_prim"]
