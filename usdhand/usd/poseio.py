"""The pose interface on the stage: ``hand:pose:dofs`` / ``hand:pose:angles`` time samples,
and UsdSkel SkelAnimations converted to DOF angles."""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from pxr import Sdf, Usd, UsdSkel, Vt

from usdhand.frames import MAX_FRAMES, check_frame_range
from usdhand.geometry.rotations import (
    euler_xy,
    euler_z,
    frame_from_axes,
    matrices_to_quats,
    nearest_rotations,
    quat_conjugate,
    quat_multiply,
)
from usdhand.rig.pose import PoseError, angles_array
from usdhand.rig.skeleton import DOF_NAMES
from usdhand.usd.stage import UsdInputError

T = Sdf.ValueTypeNames


def write_pose(prim: Usd.Prim, angles: np.ndarray, times: np.ndarray,
               dofs: tuple[str, ...] = DOF_NAMES) -> None:
    """Author ``hand:pose:dofs`` and one ``hand:pose:angles`` sample per time (degrees)."""
    prim.CreateAttribute("hand:pose:dofs", T.TokenArray, custom=False,
                         variability=Sdf.VariabilityUniform).Set(list(dofs))
    attr = prim.CreateAttribute("hand:pose:angles", T.FloatArray, custom=False)
    with Sdf.ChangeBlock():
        for t, a in zip(times, angles):
            attr.Set(Vt.FloatArray.FromNumpy(np.asarray(a, dtype=np.float32)), Usd.TimeCode(t))


def pose_times(prim: Usd.Prim) -> list[float]:
    """Time codes of the authored pose samples (hand:pose:angles or a bound SkelAnimation)."""
    attr = prim.GetAttribute("hand:pose:angles")
    if attr and attr.GetNumTimeSamples():
        return list(attr.GetTimeSamples())
    anim = _skel_animation(prim)
    if anim is not None:
        return list(anim.GetRotationsAttr().GetTimeSamples())
    return []


def read_pose(prim: Usd.Prim, times: list[float], rig=None) -> np.ndarray:
    """(F, 25) angles at ``times``: from hand:pose:angles, else from a bound SkelAnimation."""
    attr = prim.GetAttribute("hand:pose:angles")
    where = f"{prim.GetPath()}.hand:pose:angles"
    if attr and (attr.GetNumTimeSamples() or attr.HasAuthoredValue()):
        dofs = prim.GetAttribute("hand:pose:dofs").Get()
        if dofs is None:
            raise PoseError(f"{prim.GetPath()}: hand:pose:angles is authored but "
                            "hand:pose:dofs is not")
        query = Usd.AttributeQuery(attr)  # value resolution once, not per time
        rows = np.empty((len(times), len(dofs)))
        for f, t in enumerate(times):
            v = query.Get(Usd.TimeCode(t))
            if v is None or len(v) != len(dofs):
                n = "no value" if v is None else f"{len(v)} angles"
                raise PoseError(f"{where}: {n} at time {t:g}, expected {len(dofs)} "
                                "(one per hand:pose:dofs entry)")
            rows[f] = np.asarray(v)
        return angles_array(list(dofs), rows, where, times)
    if rig is not None and _skel_animation(prim) is not None:
        return skel_animation_angles(prim, rig, times)
    raise PoseError(f"{prim.GetPath()}: no pose: author hand:pose:angles time samples "
                    "(`usdhand animate`) or bind a SkelAnimation")


def _bound_skeleton(prim: Usd.Prim) -> UsdSkel.Skeleton | None:
    rel = UsdSkel.BindingAPI(prim).GetSkeletonRel()
    targets = rel.GetTargets() if rel else []
    skel = UsdSkel.Skeleton(prim.GetStage().GetPrimAtPath(targets[0])) if targets else None
    return skel if skel else None


def _skel_animation(prim: Usd.Prim) -> UsdSkel.Animation | None:
    skel = _bound_skeleton(prim)
    if skel is None:
        return None
    src = UsdSkel.BindingAPI(skel.GetPrim()).GetAnimationSourceRel()
    anim_targets = src.GetTargets() if src else []
    if not anim_targets:
        return None
    anim = UsdSkel.Animation(prim.GetStage().GetPrimAtPath(anim_targets[0]))
    return anim if anim else None


def skel_animation_angles(prim: Usd.Prim, rig, times: list[float]) -> np.ndarray:
    """Convert the bound SkelAnimation's joint rotations to DOF angles (F, D) in degrees.

    Each rig joint's rotation relative to its parent, in rest-world axes, is decomposed as
    Rot(flex axis, flex) Rot(abduction axis, abd) Rot(bone, twist); the twist is the axial
    rotation DOF where the joint has one (``thumb_cmc_rot``), else dropped. The animation's
    rotations are read once per time; everything after that is array code over (frames,
    joints) (:func:`~usdhand.geometry.rotations.euler_xy` and ``euler_z`` for the angles).

    UsdSkel semantics: skeleton joints the animation does not list keep their rest local
    rotations (``restTransforms``, else the bind pose's); animation joints the skeleton does
    not have are ignored. Translations and scales are ignored (the rig keeps its own bones),
    with one warning when they are not those of the bind pose.
    """
    skel, anim = _bound_skeleton(prim), _skel_animation(prim)
    if not UsdSkel.Root.Find(prim):
        raise PoseError(f"{prim.GetPath()}: a SkelAnimation drives it but it has no SkelRoot")
    setup = _skeleton_setup(prim, skel, rig)
    anim_joints, skel_index = _animated_joints(anim, skel, setup.joints)
    quats = _read_rotations(anim, anim_joints, times)
    _warn_non_rigid(anim, anim_joints, skel_index, setup, times)
    return _angles_from_rotations(rig, setup, skel_index, quats, _geom_bind_rotation(prim))


@dataclass
class _Skeleton:
    """What the conversion needs of the bound Skeleton, read once."""

    joints: list[str]
    parents: np.ndarray
    rest_local: np.ndarray
    """(S, 4) rest local rotations (w, x, y, z) for joints the animation omits."""
    bind_world: np.ndarray
    """(S, 4) world bind rotations (w, x, y, z)."""
    bind_local_translations: np.ndarray
    """(S, 3) parent-relative bind translations: what rigid animation translations equal."""
    size: float
    """Extent of the bind joints, the scale of the translation tolerance."""
    rig_source: np.ndarray
    """(J,) the skeleton joint of each rig joint, -1 for none."""


def _matrix_array(attr, n: int) -> np.ndarray | None:
    v = attr.Get() if attr else None
    if v is None or len(v) != n:
        return None
    m = np.array(v, dtype=np.float64).reshape(n, 4, 4)
    return m if np.all(np.isfinite(m)) else None


def _skeleton_setup(prim: Usd.Prim, skel: UsdSkel.Skeleton, rig) -> _Skeleton:
    where = skel.GetPath()
    joints = [str(j) for j in (skel.GetJointsAttr().Get() or [])]
    if not joints:
        raise PoseError(f"{where}: the Skeleton has no joints")
    topology = UsdSkel.Topology(Vt.TokenArray(joints))
    ok, why = topology.Validate()
    if not ok:
        raise PoseError(f"{where}.joints: {why}")
    parents = np.array(topology.GetParentIndices(), dtype=np.int64)
    n = len(joints)
    bind = _matrix_array(skel.GetBindTransformsAttr(), n)
    rest = _matrix_array(skel.GetRestTransformsAttr(), n)
    if bind is None and rest is None:
        raise PoseError(f"{where}: neither bindTransforms nor restTransforms hold {n} finite "
                        "matrices: cannot convert the SkelAnimation")
    if bind is None:  # as the importer does: the rest pose is the bind pose
        bind = rest.copy()
        for j in range(n):
            if parents[j] >= 0:
                bind[j] = rest[j] @ bind[parents[j]]
    bind_local = bind.copy()
    for j in range(n):
        if parents[j] >= 0:
            bind_local[j] = bind[j] @ np.linalg.inv(bind[parents[j]])
    if rest is None:
        rest = bind_local
    # row-vector matrices: the column-vector rotation is the transposed linear part
    rest_rot = matrices_to_quats(nearest_rotations(np.swapaxes(rest[:, :3, :3], 1, 2)))
    bind_rot = matrices_to_quats(nearest_rotations(np.swapaxes(bind[:, :3, :3], 1, 2)))
    size = float(np.ptp(bind[:, 3, :3], axis=0).max()) if n > 1 else 0.0
    return _Skeleton(joints, parents, rest_rot, bind_rot, bind_local[:, 3, :3],
                     size if size > 0 else 1.0, _rig_sources(prim, skel, rig, joints))


def _geom_bind_rotation(prim: Usd.Prim) -> np.ndarray | None:
    """The rotation part of the mesh's ``primvars:skel:geomBindTransform`` (mesh space ->
    skeleton space, row vectors) as a quaternion (w, x, y, z); None when it has none.

    The rig lives in the mesh's own space (``usdhand rig`` maps the joints back into it), the
    animation in the skeleton's: a skeleton-space rotation R is Q^-1 R Q on the mesh, so
    each DOF's frame is taken through Q (a scale does not rotate; a mirror M conjugates as
    the rotation -M does)."""
    attr = UsdSkel.BindingAPI(prim).GetGeomBindTransformAttr()
    value = attr.Get() if attr and attr.HasAuthoredValue() else None
    if value is None:
        return None
    lin = np.array(value, dtype=np.float64)[:3, :3].T  # column vectors
    if not np.all(np.isfinite(lin)) or abs(np.linalg.det(lin)) < 1e-12:
        raise PoseError(f"{prim.GetPath()}.primvars:skel:geomBindTransform: not an invertible "
                        "finite matrix")
    if np.array_equal(lin, np.eye(3)):
        return None
    return matrices_to_quats(nearest_rotations(lin if np.linalg.det(lin) > 0 else -lin))


def _rig_sources(prim: Usd.Prim, skel: UsdSkel.Skeleton, rig, joints: list[str]
                 ) -> np.ndarray:
    """Skeleton index of each rig joint (hand:sourceJoints); -1 where the rig has none."""
    source = prim.GetAttribute("hand:sourceJoints").Get()
    if source is None:
        raise PoseError(f"{prim.GetPath()}: hand:sourceJoints missing: cannot map the "
                        "SkelAnimation's joints to the rig")
    source = [str(s) for s in source]
    if len(source) != len(rig.joint_names):
        raise PoseError(f"{prim.GetPath()}.hand:sourceJoints: {len(source)} entries for "
                        f"{len(rig.joint_names)} rig joints")
    where = {j: i for i, j in enumerate(joints)}
    for name, s in zip(rig.joint_names, source):
        if s and s not in where:
            raise PoseError(f"{prim.GetPath()}.hand:sourceJoints: joint {s!r} (rig joint "
                            f"{name}) is not a joint of {skel.GetPath()}")
    return np.array([where[s] if s else -1 for s in source], dtype=np.int64)


def _animated_joints(anim: UsdSkel.Animation, skel: UsdSkel.Skeleton, joints: list[str]
                     ) -> tuple[list[str], np.ndarray]:
    """The animation's joint order and each one's skeleton index (-1: not in the skeleton,
    ignored as UsdSkel ignores it)."""
    anim_joints = [str(j) for j in (anim.GetJointsAttr().Get() or [])]
    if len(set(anim_joints)) != len(anim_joints):
        raise PoseError(f"{anim.GetPath()}.joints: joint names repeat")
    where = {j: i for i, j in enumerate(joints)}
    index = np.array([where.get(j, -1) for j in anim_joints], dtype=np.int64)
    if not np.any(index >= 0):
        raise PoseError(f"{anim.GetPath()}.joints: none of its {len(anim_joints)} joints is a "
                        f"joint of {skel.GetPath()}")
    return anim_joints, index


def _read_rotations(anim: UsdSkel.Animation, anim_joints: list[str], times: list[float]
                    ) -> np.ndarray:
    """(F, A, 4) unit quaternions (w, x, y, z) of the animation at ``times``."""
    query, n = Usd.AttributeQuery(anim.GetRotationsAttr()), len(anim_joints)
    where = f"{anim.GetPath()}.rotations"
    quats = np.empty((len(times), n, 4))
    for f, t in enumerate(times):
        v = query.Get(Usd.TimeCode(t))
        if v is None or len(v) != n:
            got = "no value" if v is None else f"{len(v)} rotations"
            raise PoseError(f"{where}: {got} at time {t:g}, expected {n} (one per joint)")
        quats[f] = np.asarray(v)  # GfQuatf's memory: x, y, z, w
    quats = np.concatenate([quats[..., 3:], quats[..., :3]], axis=-1)
    norm = np.linalg.norm(quats, axis=-1)
    bad = ~(np.isfinite(norm) & (norm > 1e-6))  # zero, NaN, inf
    if np.any(bad):
        f, j = (int(i[0]) for i in np.nonzero(bad))
        raise PoseError(f"{where}: joint {anim_joints[j]} has a zero or non-finite "
                        f"quaternion at time {times[f]:g}")
    return quats / norm[..., None]


def _angles_from_rotations(rig, setup: _Skeleton, skel_index: np.ndarray, quats: np.ndarray,
                           geom_bind: np.ndarray | None = None) -> np.ndarray:
    """DOF angles (F, D) from the animation's unit quaternions (F, A, 4) (w, x, y, z): each
    DOF the angle of its kind in its joint's frame (:func:`_dof_frames`), an axial rotation
    signed by its axis (the frame's third column is the bone, either way)."""
    t = rig.dofs
    q = _dof_rotations(rig, setup, skel_index, quats, geom_bind)
    flex, abd = euler_xy(q)
    rot = t.of_kind("rot")
    twist = np.zeros_like(flex)
    if np.any(rot):
        along = np.sign(np.einsum("da,da->d", _dof_frames(rig)[rot, :, 2],
                                  rig.axes.twist[t.joints[rot]]))
        twist[rot] = along[:, None] * euler_z(q[rot])
    out = np.zeros((len(quats), len(DOF_NAMES)))
    out[:, [DOF_NAMES.index(n) for n in t.names]] = np.degrees(
        np.where(t.is_flex[:, None], flex, np.where(rot[:, None], twist, abd))).T
    return out


def _dof_rotations(rig, setup: _Skeleton, skel_index: np.ndarray, quats: np.ndarray,
                   geom_bind: np.ndarray | None = None) -> np.ndarray:
    """(D, F, 4) each DOF joint's rotation relative to its parent, in the DOF's frame, from
    the animation's unit quaternions (F, A, 4) (w, x, y, z), as UsdSkel poses the skeleton
    (world = parent world x local, skinning rotation = world x bind^-1), in quaternions:
    elementwise array code over (frames, joints). ``geom_bind``: the mesh -> skeleton
    rotation (:func:`_geom_bind_rotation`)."""
    frames, t = len(quats), rig.dofs
    src = setup.rig_source
    parent = rig.parents[t.joints]
    dof_src = src[t.joints]
    parent_src = np.where(parent >= 0, src[np.maximum(parent, 0)], -1)
    # the skeleton joints these DOFs read, with their ancestors (sorted: parents first)
    need = set(int(s) for s in np.concatenate([dof_src, parent_src]) if s >= 0)
    for s in list(need):
        while setup.parents[s] >= 0:
            s = int(setup.parents[s])
            need.add(s)
    need = np.array(sorted(need), dtype=np.int64)
    n = len(need)
    at = np.full(len(setup.joints) + 1, n)  # skeleton joint -> row of `need`; -1 -> row n
    at[need] = np.arange(n)
    anim_row = np.full(len(setup.joints), -1)
    anim_row[skel_index[skel_index >= 0]] = np.flatnonzero(skel_index >= 0)
    rows = anim_row[need]
    # world rotations, joints first (contiguous gathers); row n the identity (no joint);
    # unanimated joints at rest
    world = np.empty((n + 1, frames, 4))
    world[:n] = setup.rest_local[need][:, None]
    world[n] = (1.0, 0.0, 0.0, 0.0)
    animated = np.flatnonzero(rows >= 0)
    world[animated] = np.swapaxes(quats[:, rows[animated]], 0, 1)
    up = at[setup.parents[need]]
    depth = np.zeros(n, dtype=np.int64)
    for k in range(n):
        depth[k] = 0 if up[k] == n else depth[up[k]] + 1
    for d in range(1, int(depth.max()) + 1 if n else 0):
        ks = np.flatnonzero(depth == d)
        world[ks] = quat_multiply(world[up[ks]], world[ks])
    # each DOF: rel = delta_parent^-1 delta_joint (delta = world bind^-1, UsdSkel's skinning
    # rotation), in the DOF's frame: conj(q_F) rel q_F = conj(delta_p q_F) (delta_j q_F)
    bind = np.concatenate([setup.bind_world[need], [[1.0, 0.0, 0.0, 0.0]]])
    frame_q = matrices_to_quats(_dof_frames(rig))
    if geom_bind is not None:  # the rig's axes are in the mesh's space, the skeleton's not
        frame_q = quat_multiply(geom_bind, frame_q)
    right_j = quat_multiply(quat_conjugate(bind[at[dof_src]]), frame_q)[:, None]
    right_p = quat_multiply(quat_conjugate(bind[at[parent_src]]), frame_q)[:, None]
    return quat_multiply(quat_conjugate(quat_multiply(world[at[parent_src]], right_p)),
                         quat_multiply(world[at[dof_src]], right_j))


def _dof_frames(rig) -> np.ndarray:
    """(D, 3, 3) per DOF: columns flex axis, abduction axis (made orthogonal to it; the palm
    side x flex where the joint has none), and their cross product."""
    j = rig.dofs.joints
    fx, ab = rig.axes.flex[j], rig.axes.abd[j]
    none = np.linalg.norm(ab, axis=-1) == 0
    ab = np.where(none[:, None], np.cross(rig.axes.palm_side[j], fx), ab)
    return frame_from_axes(fx, ab)[..., [2, 0, 1]]


TRANSLATION_TOLERANCE = 1e-4
"""Animation translations farther than this x the skeleton's size from the bind pose's are
not rigid (float3 rounding is 1e-7)."""
SCALE_TOLERANCE = 2e-3
"""Animation scales farther than this from 1 are not rigid (half3: steps of 1e-3 at 1)."""


def _warn_non_rigid(anim: UsdSkel.Animation, anim_joints: list[str], skel_index: np.ndarray,
                    setup: _Skeleton, times: list[float]) -> None:
    """One warning naming the animation when its translations differ from the bind pose's
    or its scales from 1 (both ignored: the rig derives positions from its own bones)."""
    animated = np.flatnonzero(skel_index >= 0)
    reference = {"translations": setup.bind_local_translations[skel_index[animated]],
                 "scales": np.ones((len(animated), 3))}
    tolerance = {"translations": TRANSLATION_TOLERANCE * setup.size, "scales": SCALE_TOLERANCE}
    found = []
    for name, attr in (("translations", anim.GetTranslationsAttr()),
                       ("scales", anim.GetScalesAttr())):
        if not attr or not attr.HasValue() or not times:
            continue
        query = Usd.AttributeQuery(attr)
        when = times if query.ValueMightBeTimeVarying() else times[:1]
        values = [query.Get(Usd.TimeCode(t)) for t in when]
        wrong = [k for k, v in enumerate(values) if v is not None and len(v) != len(anim_joints)]
        if wrong:
            v, t = values[wrong[0]], when[wrong[0]]
            found.append(f"{name} ({len(v)} values for {len(anim_joints)} joints at time {t:g})")
            continue
        fs = [k for k, v in enumerate(values) if v is not None]
        if not fs:
            continue
        got = np.array([np.asarray(values[k]) for k in fs], dtype=np.float64)[:, animated]
        err = np.abs(got - reference[name]).max(axis=-1)
        err = np.where(np.isnan(err), np.inf, err)
        if np.all(err <= tolerance[name]):
            continue
        f, j = np.unravel_index(int(np.argmax(err)), err.shape)
        what = "from the bind pose's" if name == "translations" else "from 1"
        found.append(f"{name} (up to {err[f, j]:.3g} {what}, joint "
                     f"{anim_joints[animated[j]]} at time {when[fs[f]]:g})")
    if found:
        warnings.warn(f"{anim.GetPath()}: {' and '.join(found)} ignored: the rig keeps its "
                      "own bones (only joint rotations pose it)", stacklevel=3)


def parse_frames(spec: str | None, stage: Usd.Stage, prim: Usd.Prim,
                 max_frames: int = MAX_FRAMES) -> list[float]:
    """Frames to bake: ``A:B`` (inclusive, integer steps) or every frame of the pose range;
    at most ``max_frames`` (checked before the list is built, :mod:`usdhand.frames`)."""
    src = stage.GetRootLayer().identifier
    authored = pose_times(prim)
    if stage.HasAuthoredTimeCodeRange():
        lo, hi = stage.GetStartTimeCode(), stage.GetEndTimeCode()
        where = f"{src}: the stage's time range"
    elif authored:
        lo, hi = min(authored), max(authored)
        where = f"{src}: the time range of {prim.GetPath()}'s pose samples"
    else:
        lo = hi = None
    if spec is None:
        if lo is None:
            raise UsdInputError(f"{src}: {prim.GetPath()} has no pose time samples to bake "
                                "(run `usdhand animate`, or pass --frames)")
        a, b = lo, hi
    else:
        try:
            a_s, b_s = spec.split(":")
            a, b = float(a_s), float(b_s)
        except ValueError:
            raise UsdInputError(f"--frames {spec!r}: expected A:B, e.g. 1:48") from None
        if not (np.isfinite(a) and np.isfinite(b)) or b < a:
            raise UsdInputError(f"--frames {spec!r}: need finite A <= B")
        if lo is not None and (a < lo or b > hi):
            raise UsdInputError(f"--frames {spec}: outside the stage's range {lo:g}:{hi:g}")
        where = f"{src}: --frames"
    check_frame_range(a, b, where, max_frames)
    return [float(t) for t in np.arange(a, b + 0.5, 1.0)] if b > a else [float(a)]
