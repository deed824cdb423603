"""A UsdSkel SkelAnimation drives the pose: joint rotations converted to DOF angles."""
from __future__ import annotations

import numpy as np
from conftest import assert_valid_usd
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

import usdhand
from usdhand.rig.pose import pose_skeleton
from usdhand.rig.skeleton import DOF_NAMES


def _angles(frames: int) -> np.ndarray:
    a = np.zeros((frames, len(DOF_NAMES)))
    s = np.linspace(0.0, 1.0, frames)
    for dof, top in (("index_mp_flex", 60.0), ("middle_pip_flex", 45.0),
                     ("ring_mp_abd", -10.0), ("thumb_cmc_abd", 20.0), ("thumb_ip_flex", 30.0),
                     ("little_dip_flex", 40.0), ("wrist_flex", 15.0)):
        a[:, DOF_NAMES.index(dof)] = top * s
    return a


def _write_animation(rigged: str, out: str, rig, angles: np.ndarray) -> None:
    """A layer over ``rigged`` whose SkelAnimation poses the skeleton like ``angles``."""
    layer = Sdf.Layer.CreateNew(out)
    layer.subLayerPaths.append(rigged)
    stage = Usd.Stage.Open(layer)
    src = Usd.Stage.Open(rigged)
    mesh = [p for p in src.Traverse() if p.IsA(UsdGeom.Mesh)][0]
    skel_path = UsdSkel.BindingAPI(mesh).GetSkeletonRel().GetTargets()[0]
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(skel_path))
    joints = [str(j) for j in skel.GetJointsAttr().Get()]
    bind = np.array(skel.GetBindTransformsAttr().Get())
    parents = [joints.index(j.rpartition("/")[0]) if "/" in j else -1 for j in joints]
    ours = [list(rig.source_joints).index(j) for j in joints]
    anim = UsdSkel.Animation.Define(stage, skel_path.GetParentPath().AppendChild("Anim"))
    anim.GetJointsAttr().Set(joints)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets(
        [anim.GetPath()])
    rot, trans = pose_skeleton(rig, angles)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(len(angles))
    for f in range(len(angles)):
        world = []
        for i, j in enumerate(ours):
            g = np.eye(4)
            g[:3, :3] = rot[f, j].T
            g[3, :3] = trans[f, j]
            world.append(bind[i] @ g)
        local = [Gf.Matrix4d(*(world[i] @ (np.linalg.inv(world[p]) if p >= 0 else np.eye(4)))
                             .reshape(-1).tolist()) for i, p in enumerate(parents)]
        t, r, s = UsdSkel.DecomposeTransforms(Vt.Matrix4dArray(local))
        anim.GetTranslationsAttr().Set(t, f + 1)
        anim.GetRotationsAttr().Set(r, f + 1)
        anim.GetScalesAttr().Set(s, f + 1)
    layer.Save()


def test_skel_animation_drives_the_bake(glb_path, tmp_path):
    rigged, anim, baked = (str(tmp_path / n) for n in ("r.usda", "a.usda", "b.usdc"))
    usdhand.rig_file(str(glb_path), rigged)
    stage = Usd.Stage.Open(rigged)
    rig = usdhand.read_rig([p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)][0])
    angles = _angles(5)
    _write_animation(rigged, anim, rig, angles)
    usdhand.bake(anim, baked)
    out = Usd.Stage.Open(baked)
    assert_valid_usd(out)
    mesh = UsdGeom.Mesh([p for p in out.Traverse() if p.IsA(UsdGeom.Mesh)][0])
    expect = rig.deform(angles)
    for f in range(len(angles)):
        got = np.array(mesh.GetPointsAttr().Get(f + 1))
        assert np.abs(got - expect[f]).max() <= 1e-4 * rig.frame.length
    # the baked points are final: UsdSkel must not skin them again
    assert not UsdSkel.BindingAPI(mesh.GetPrim()).GetSkeletonRel().GetTargets()
