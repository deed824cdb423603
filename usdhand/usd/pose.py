"""The pose interface on the stage: ``hand:pose:dofs`` / ``hand:pose:angles`` time samples,
and UsdSkel SkelAnimations converted to DOF angles."""
from __future__ import annotations

import numpy as np
from pxr import Sdf, Usd, UsdSkel, Vt

from usdhand.rig.pose import PoseError, angles_array
from usdhand.rig.skeleton import DOF_NAMES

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
    """(F, 24) angles at ``times``: from hand:pose:angles, else from a bound SkelAnimation."""
    attr = prim.GetAttribute("hand:pose:angles")
    where = f"{prim.GetPath()}.hand:pose:angles"
    if attr and (attr.GetNumTimeSamples() or attr.HasAuthoredValue()):
        dofs = prim.GetAttribute("hand:pose:dofs").Get()
        if dofs is None:
            raise PoseError(f"{prim.GetPath()}: hand:pose:angles is authored but "
                            "hand:pose:dofs is not")
        rows = []
        for t in times:
            v = attr.Get(Usd.TimeCode(t))
            if v is None or len(v) != len(dofs):
                n = "no value" if v is None else f"{len(v)} angles"
                raise PoseError(f"{where}: {n} at time {t:g}, expected {len(dofs)} "
                                "(one per hand:pose:dofs entry)")
            rows.append(np.array(v, dtype=np.float64))
        return angles_array(list(dofs), np.array(rows).reshape(len(times), len(dofs)), where,
                            times)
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
    """Convert the bound SkelAnimation's joint rotations to DOF angles (F, 24).

    Each rig joint's rotation relative to its parent, in rest-world axes, is decomposed as
    Rot(flex axis, flex) Rot(abduction axis, abd) Rot(bone, twist); twist is dropped (the
    rig has no twist DOF).
    """
    from scipy.spatial.transform import Rotation

    cache = UsdSkel.Cache()
    skel_root = UsdSkel.Root.Find(prim)
    if not skel_root:
        raise PoseError(f"{prim.GetPath()}: a SkelAnimation drives it but it has no SkelRoot")
    cache.Populate(skel_root, Usd.TraverseInstanceProxies())
    query = cache.GetSkelQuery(_bound_skeleton(prim))
    order = [str(j) for j in query.GetJointOrder()]
    source = prim.GetAttribute("hand:sourceJoints").Get()
    if source is None:
        raise PoseError(f"{prim.GetPath()}: hand:sourceJoints missing: cannot map the "
                        "SkelAnimation's joints to the rig")
    index = []
    for s in source:
        s = str(s)
        index.append(order.index(s) if s in order else -1)
    out = np.zeros((len(times), len(DOF_NAMES)))
    t = rig.dofs
    for f, time in enumerate(times):
        # skinning transforms = inverse(bind) x posed, in skeleton space (row vectors)
        skin = np.array(query.ComputeSkinningTransforms(Usd.TimeCode(time)))
        rot = np.transpose(skin[:, :3, :3], (0, 2, 1))
        delta = {j: rot[i] if i >= 0 else np.eye(3) for j, i in enumerate(index)}
        for d in range(len(t.names)):
            j = t.joints[d]
            p = rig.parents[j]
            local = (delta[p].T if p >= 0 else np.eye(3)) @ delta[j]
            fx = rig.axes.flex[j]
            ab = rig.axes.abd[j] if np.linalg.norm(rig.axes.abd[j]) > 0 else \
                np.cross(rig.axes.palm_side[j], fx)
            ab = ab - ab.dot(fx) * fx
            ab /= np.linalg.norm(ab)
            basis = np.stack([fx, ab, np.cross(fx, ab)], axis=1)
            e = Rotation.from_matrix(basis.T @ local @ basis).as_euler("XYZ", degrees=True)
            out[f, d] = e[0] if t.is_flex[d] else e[1]
    return out
