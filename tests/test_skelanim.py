"""A UsdSkel SkelAnimation drives the pose: joint rotations converted to DOF angles."""
from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from conftest import GLB_PREFIXES, assert_valid_usd
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

import usdhand
from usdhand.deformers.stack import deform
from usdhand.rig.pose import PoseError, pose_skeleton
from usdhand.rig.skeleton import DOF_NAMES
from usdhand.usd.poseio import pose_times, read_pose, write_pose
from usdhand.usd.usdskel_skinning import row_matrices


def _angles(frames: int) -> np.ndarray:
    a = np.zeros((frames, len(DOF_NAMES)))
    s = np.linspace(0.0, 1.0, frames)
    for dof, top in (("index_mp_flex", 60.0), ("middle_pip_flex", 45.0),
                     ("ring_mp_abd", -10.0), ("thumb_cmc_abd", 20.0), ("thumb_ip_flex", 30.0),
                     ("little_dip_flex", 40.0), ("wrist_flex", 15.0)):
        a[:, DOF_NAMES.index(dof)] = top * s
    return a


def _random_angles(rig, frames: int, seed: int = 7) -> np.ndarray:
    """Random angles over every DOF, anywhere within the rig's limits (fixed seed)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(rig.dofs.lower, rig.dofs.upper, (frames, len(DOF_NAMES)))


def _mesh_prim(stage: Usd.Stage) -> Usd.Prim:
    return [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)][0]


def _write_animation(rigged: str, out: str, rig, angles: np.ndarray, *, drop=(),
                     extra: bool = False, reverse: bool = False, stretch: dict | None = None,
                     scale: dict | None = None) -> str:
    """A layer over ``rigged`` whose SkelAnimation poses the skeleton like ``angles``.

    ``drop``: skeleton joints (last path component) the animation does not list;
    ``extra``: list a joint the skeleton does not have; ``reverse``: list the joints in
    reverse order; ``stretch`` / ``scale``: {joint: factor} on its translations / scales
    (non-rigid). Returns the animation's path.
    """
    layer = Sdf.Layer.CreateNew(out)
    layer.subLayerPaths.append(rigged)
    stage = Usd.Stage.Open(layer)
    mesh = _mesh_prim(stage)
    skel_path = UsdSkel.BindingAPI(mesh).GetSkeletonRel().GetTargets()[0]
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(skel_path))
    joints = [str(j) for j in skel.GetJointsAttr().Get()]
    bind = np.array(skel.GetBindTransformsAttr().Get())
    parents = list(UsdSkel.Topology(Vt.TokenArray(joints)).GetParentIndices())
    ours = [list(rig.source_joints).index(j) for j in joints]
    rot, trans = pose_skeleton(rig, angles)
    posed = row_matrices(rot[:, ours], trans[:, ours])  # the rig's, in the mesh's space
    geom = UsdSkel.BindingAPI(mesh).GetGeomBindTransformAttr().Get()
    if geom is not None:  # mesh -> skeleton space: points x geomBindTransform
        geom = np.array(geom)
        posed = np.linalg.inv(geom) @ posed @ geom
    world = bind @ posed  # (F, S, 4, 4)
    local = world.copy()
    for i, p in enumerate(parents):
        if p >= 0:
            local[:, i] = world[:, i] @ np.linalg.inv(world[:, p])
    keep = [i for i, j in enumerate(joints) if j.split("/")[-1] not in drop]
    if reverse:
        keep = keep[::-1]
    names = [joints[i] for i in keep] + (["wrist/not_in_the_skeleton"] if extra else [])
    anim = UsdSkel.Animation.Define(stage, skel_path.GetParentPath().AppendChild("Anim"))
    anim.GetJointsAttr().Set(names)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets(
        [anim.GetPath()])
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(len(angles))
    for f in range(len(angles)):
        m = [Gf.Matrix4d(*local[f, i].reshape(-1).tolist()) for i in keep]
        if extra:
            m.append(Gf.Matrix4d(1.0))
        t, r, s = UsdSkel.DecomposeTransforms(Vt.Matrix4dArray(m))
        t, r, s = np.array(t), np.array(r), np.array(s)
        for k, name in enumerate(names):
            leaf = name.split("/")[-1]
            t[k] *= (stretch or {}).get(leaf, 1.0)
            s[k] *= (scale or {}).get(leaf, 1.0)
        anim.GetTranslationsAttr().Set(Vt.Vec3fArray.FromNumpy(t), f + 1)
        anim.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(r), f + 1)
        anim.GetScalesAttr().Set(Vt.Vec3hArray.FromNumpy(s), f + 1)
    layer.Save()
    return str(anim.GetPath())


def _usdskel_skinning(prim: Usd.Prim):
    """UsdSkel's own skinning transforms at a time (its joint order), as the old code read
    them. (UsdSkel builds each joint's matrix from its quaternion in float32.)"""
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root.Find(prim), Usd.TraverseInstanceProxies())
    query = cache.GetSkelQuery(_skeleton_of(prim.GetStage()))
    order = [str(j) for j in query.GetJointOrder()]
    return order, lambda time: np.array(query.ComputeSkinningTransforms(Usd.TimeCode(time)))


def _double_skinning(prim: Usd.Prim):
    """The same skinning transforms computed in float64 from the stored values (an animation
    covering every joint; unit quaternions): local = scale x rotation x translation,
    world = local x parent's world, skinning = bind^-1 x world (row vectors)."""
    from scipy.spatial.transform import Rotation

    skel = _skeleton_of(prim.GetStage())
    joints = [str(j) for j in skel.GetJointsAttr().Get()]
    parents = list(UsdSkel.Topology(Vt.TokenArray(joints)).GetParentIndices())
    inv_bind = np.linalg.inv(np.array(skel.GetBindTransformsAttr().Get()))
    anim = UsdSkel.Animation(prim.GetStage().GetPrimAtPath(
        UsdSkel.BindingAPI(skel.GetPrim()).GetAnimationSourceRel().GetTargets()[0]))
    order = [joints.index(str(j)) for j in anim.GetJointsAttr().Get()]

    def skinning(time: float) -> np.ndarray:
        xyzw = np.array(anim.GetRotationsAttr().Get(time), dtype=np.float64)
        rot = np.swapaxes(Rotation.from_quat(xyzw).as_matrix(), 1, 2)  # row vectors
        scale = np.array(anim.GetScalesAttr().Get(time), dtype=np.float64)
        local = np.zeros((len(joints), 4, 4))
        local[order, :3, :3] = scale[:, :, None] * rot
        local[order, 3, :3] = np.array(anim.GetTranslationsAttr().Get(time))
        local[:, 3, 3] = 1.0
        world = local.copy()
        for i, p in enumerate(parents):
            if p >= 0:
                world[i] = local[i] @ world[p]
        return inv_bind @ world

    return joints, skinning


def _old_skel_animation_angles(prim: Usd.Prim, rig, times: list[float],
                               skinning=_usdskel_skinning) -> np.ndarray:
    """The per-frame scipy implementation this module replaced, kept as the reference:
    the skinning transforms per time, one scipy Euler decomposition per DOF."""
    from scipy.spatial.transform import Rotation

    order, transforms = skinning(prim)
    index = [order.index(str(s)) if str(s) in order else -1
             for s in prim.GetAttribute("hand:sourceJoints").Get()]
    out = np.zeros((len(times), len(DOF_NAMES)))
    t = rig.dofs
    for f, time in enumerate(times):
        # skinning transforms = inverse(bind) x posed, in skeleton space (row vectors)
        skin = transforms(time)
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
            if t.kinds[d] == "rot":  # the twist, signed by the rig's axis
                out[f, d] = e[2] * np.sign(basis[:, 2] @ rig.axes.twist[j])
            else:
                out[f, d] = e[0] if t.is_flex[d] else e[1]
    return out


def _skeleton_of(stage: Usd.Stage) -> UsdSkel.Skeleton:
    prim = _mesh_prim(stage)
    return UsdSkel.Skeleton(stage.GetPrimAtPath(
        UsdSkel.BindingAPI(prim).GetSkeletonRel().GetTargets()[0]))


@pytest.fixture(scope="module", params=["sample", *GLB_PREFIXES])
def rigged(request, tmp_path_factory):
    """(rigged layer path, its rig) for the sample hand and each skinned glTF hand (the
    generated one always, the real one when present)."""
    out = tmp_path_factory.mktemp(f"skel_{request.param}")
    if request.param == "sample":
        src = str(out / "hand.usda")
        usdhand.write_sample(usdhand.make_sample_hand(3000), src)
    else:
        src = str(request.getfixturevalue(f"{request.param}_path"))
    path = str(out / "rigged.usda")
    return path, usdhand.rig_file(src, path).rig


def _read(path: str):
    stage = Usd.Stage.Open(path)
    prim = _mesh_prim(stage)
    rig = usdhand.read_rig(prim)
    return stage, prim, rig


def test_known_angles_come_back(rigged, tmp_path):
    """Random angles anywhere within the rig's limits -> SkelAnimation -> the same angles
    (the rig twists only where it has an axial rotation DOF, which reads the twist back, so
    every rotation it makes decomposes exactly)."""
    path, rig = rigged
    angles = _random_angles(rig, 40)
    _write_animation(path, str(tmp_path / "a.usda"), rig, angles)
    _, prim, rig = _read(str(tmp_path / "a.usda"))
    times = pose_times(prim)
    assert times == [float(f) for f in range(1, 41)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a rigid animation: nothing to warn about
        got = read_pose(prim, times, rig)
    assert got.shape == angles.shape
    assert np.abs(got - angles).max() <= 1e-4


def test_agrees_with_the_per_frame_scipy_path(rigged, tmp_path):
    """The array code against the per-frame scipy implementation it replaced, given the
    same skinning transforms computed in float64: within 1e-6 degrees. Against the old path
    as it ran (UsdSkel's skinning transforms, whose joint matrices UsdSkel builds from the
    float32 quaternions in float32, ~3e-8 per entry, unnormalized): within 3e-5 degrees."""
    path, rig = rigged
    angles = _random_angles(rig, 25, seed=3)
    out = str(tmp_path / "a.usda")
    _write_animation(path, out, rig, angles)
    _, prim, rig = _read(out)
    times = pose_times(prim)
    new = read_pose(prim, times, rig)
    same = _old_skel_animation_angles(prim, rig, times, _double_skinning)
    assert np.abs(new - same).max() <= 1e-6
    assert np.abs(new - _old_skel_animation_angles(prim, rig, times)).max() <= 3e-5


def test_partial_coverage_takes_the_rest_pose(rigged, tmp_path):
    """Joints the animation omits keep their restTransforms (UsdSkel): their own DOFs read
    0, or the rest pose's rotation when restTransforms bend them, and their children keep
    their angles; joints listed in any order; a joint the skeleton lacks is ignored."""
    path, rig = rigged
    angles = _random_angles(rig, 12, seed=5)
    out = str(tmp_path / "partial.usda")
    _write_animation(path, out, rig, angles, drop=("ring_pip", "thumb_mp"), extra=True,
                     reverse=True)
    _, prim, rig = _read(out)
    times = pose_times(prim)
    got = read_pose(prim, times, rig)
    expect = angles.copy()
    expect[:, [DOF_NAMES.index("ring_pip_flex"), DOF_NAMES.index("thumb_mp_flex")]] = 0.0
    assert np.abs(got - expect).max() <= 1e-4
    assert np.abs(got - _old_skel_animation_angles(prim, rig, times)).max() <= 3e-5

    # a rest pose that bends the omitted ring PIP by 20 degrees about its flexion axis
    stage = Usd.Stage.Open(out)
    prim = _mesh_prim(stage)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(
        UsdSkel.BindingAPI(prim).GetSkeletonRel().GetTargets()[0]))
    joints = [str(j) for j in skel.GetJointsAttr().Get()]
    k = [i for i, j in enumerate(joints) if j.split("/")[-1] == "ring_pip"][0]
    bind = np.array(skel.GetBindTransformsAttr().Get())
    rest = np.array(skel.GetRestTransformsAttr().Get())
    j = rig.joint_names.index("ring_pip")
    bend = np.eye(4)
    bend[:3, :3] = Gf.Matrix3d(Gf.Rotation(Gf.Vec3d(*rig.axes.flex[j]), 20.0)).GetTranspose()
    # world_k = bend(about the joint, rest-world axes) x bind_k: local = that x parent^-1
    pivot = np.eye(4)
    pivot[3, :3] = bind[k, 3, :3]
    rest[k] = bind[k] @ np.linalg.inv(pivot) @ bend.T @ pivot @ np.linalg.inv(
        bind[joints.index(joints[k].rpartition("/")[0])])
    skel.GetRestTransformsAttr().Set(Vt.Matrix4dArray.FromNumpy(rest))
    got = read_pose(prim, times, rig)
    expect[:, DOF_NAMES.index("ring_pip_flex")] = 20.0
    assert np.abs(got - expect).max() <= 1e-4
    assert np.abs(got - _old_skel_animation_angles(prim, rig, times)).max() <= 3e-5


def test_geom_bind_transform_rotates_the_mesh_away_from_the_skeleton(tmp_path):
    """A mesh authored in another space than its skeleton (a rotated, moved, scaled
    geomBindTransform): the rig lives in the mesh's space, the animation in the
    skeleton's, and the angles still come back; the bake poses the mesh as the angles do."""
    asset = usdhand.make_sample_hand(2000)
    n = len(asset.points)  # skin weights, without which UsdSkel binds nothing (all: wrist)
    asset.skin_indices, asset.skin_weights = np.zeros((n, 1), int), np.ones((n, 1))
    src = str(tmp_path / "hand.usda")
    usdhand.write_sample(asset, src)
    stage = Usd.Stage.Open(src)
    mesh = UsdGeom.Mesh(_mesh_prim(stage))
    geom = Gf.Matrix4d().SetScale(1.5) * \
        Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d(1, 2, 3), 40.0)) * \
        Gf.Matrix4d().SetTranslate(Gf.Vec3d(3.0, -2.0, 1.0))
    g = np.array(geom)
    bound = np.array(mesh.GetPointsAttr().Get(), dtype=np.float64)
    authored = (np.c_[bound, np.ones(len(bound))] @ np.linalg.inv(g))[:, :3]
    mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(authored.astype(np.float32)))
    mesh.GetNormalsAttr().Clear()
    UsdSkel.BindingAPI(mesh).GetGeomBindTransformAttr().Set(geom)
    stage.GetRootLayer().Save()
    rigged = str(tmp_path / "rigged.usda")
    rig = usdhand.rig_file(src, rigged).rig
    angles = _random_angles(rig, 10, seed=21)
    out = str(tmp_path / "anim.usda")
    _write_animation(rigged, out, rig, angles)
    _, prim, rig = _read(out)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # rigid in the skeleton's space
        got = read_pose(prim, pose_times(prim), rig)
    assert np.abs(got - angles).max() <= 1e-4
    usdhand.bake(out, str(tmp_path / "baked.usdc"))
    baked = Usd.Stage.Open(str(tmp_path / "baked.usdc"))
    points = UsdGeom.Mesh(_mesh_prim(baked)).GetPointsAttr()
    expect = deform(rig, angles)
    for f in range(len(angles)):
        assert np.abs(np.array(points.Get(f + 1)) - expect[f]).max() <= 1e-4 * rig.frame.length


def test_non_rigid_translations_and_scales_warn_once(rigged, tmp_path):
    path, rig = rigged
    angles = _random_angles(rig, 6, seed=11)
    out = str(tmp_path / "stretched.usda")
    anim = _write_animation(path, out, rig, angles, stretch={"index_pip": 1.2},
                            scale={"middle_dip": 1.5})
    _, prim, rig = _read(out)
    with pytest.warns(UserWarning) as caught:
        got = read_pose(prim, pose_times(prim), rig)
    ours = [w for w in caught if "ignored" in str(w.message)]
    assert len(ours) == 1
    message = str(ours[0].message)
    assert "\n" not in message and message.startswith(anim)
    assert "translations" in message and "index_pip" in message
    assert "scales" in message and "middle_dip" in message
    assert np.abs(got - angles).max() <= 1e-4  # rotations only: the same pose


def test_bad_animations_are_one_line_errors(rigged, tmp_path):
    path, rig = rigged
    angles = _random_angles(rig, 3, seed=2)
    out = str(tmp_path / "bad.usda")
    anim_path = _write_animation(path, out, rig, angles)
    stage = Usd.Stage.Open(out)
    prim = _mesh_prim(stage)
    anim = UsdSkel.Animation(stage.GetPrimAtPath(anim_path))
    times = pose_times(prim)
    joints = list(anim.GetJointsAttr().Get())

    anim.GetJointsAttr().Set(["elsewhere/" + j for j in joints])
    with pytest.raises(PoseError, match=f"^{re.escape(anim_path)}.joints: none of its"):
        read_pose(prim, times, rig)
    anim.GetJointsAttr().Set(joints[:1] + joints[:1] + joints[2:])
    with pytest.raises(PoseError, match="joint names repeat"):
        read_pose(prim, times, rig)
    anim.GetJointsAttr().Set(joints)

    rot = np.array(anim.GetRotationsAttr().Get(2.0))
    rot[4] = 0.0
    anim.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(rot), 2.0)
    with pytest.raises(PoseError, match=re.escape(f"{anim_path}.rotations: joint {joints[4]} "
                                                  "has a zero or non-finite quaternion at "
                                                  "time 2")):
        read_pose(prim, times, rig)
    rot[4] = (0.0, np.inf, 0.0, 1.0)
    anim.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(rot), 2.0)
    with pytest.raises(PoseError, match="zero or non-finite quaternion at time 2"):
        read_pose(prim, times, rig)
    anim.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(rot[:-1]), 2.0)
    with pytest.raises(PoseError, match=f"{len(joints) - 1} rotations at time 2, expected "
                                        f"{len(joints)}"):
        read_pose(prim, times, rig)

    # the rig names a skeleton joint the skeleton no longer has
    src = list(prim.GetAttribute("hand:sourceJoints").Get())
    i = rig.joint_names.index("index_pip")
    prim.GetAttribute("hand:sourceJoints").Set(
        src[:i] + [src[i] + "_renamed"] + src[i + 1:])
    with pytest.raises(PoseError, match=re.escape(f"hand:sourceJoints: joint "
                                                  f"'{src[i]}_renamed' (rig joint index_pip) "
                                                  "is not a joint of")):
        read_pose(prim, times, rig)


def test_bad_animation_exits_2_on_one_line(rigged, tmp_path, capsys):
    from usdhand.cli import main

    path, rig = rigged
    out = str(tmp_path / "zero.usda")
    anim_path = _write_animation(path, out, rig, _random_angles(rig, 2))
    stage = Usd.Stage.Open(out)
    anim = UsdSkel.Animation(stage.GetPrimAtPath(anim_path))
    anim.GetRotationsAttr().Set(Vt.QuatfArray.FromNumpy(
        np.zeros((len(anim.GetJointsAttr().Get()), 4), dtype=np.float32)), 1.0)
    stage.GetRootLayer().Save()
    before = open(out, "rb").read()
    assert main(["bake", out, "-o", str(tmp_path / "never.usdc")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "zero or non-finite quaternion at time 1" in err[0]
    assert not (tmp_path / "never.usdc").exists()
    assert open(out, "rb").read() == before


def test_skel_animation_bake_matches_the_pose_angles_bake(rigged, tmp_path):
    """The same angles through a SkelAnimation and through hand:pose:angles bake the same
    points: float32 storage (quaternions, angles) moves them by < 1e-6 of the hand."""
    path, rig = rigged
    angles = _random_angles(rig, 8, seed=13)
    skel_in = str(tmp_path / "skel.usda")
    _write_animation(path, skel_in, rig, angles)
    layer = Sdf.Layer.CreateNew(str(tmp_path / "angles.usda"))
    layer.subLayerPaths.append(path)
    stage = Usd.Stage.Open(layer)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(len(angles))
    write_pose(_mesh_prim(stage), angles, np.arange(1.0, len(angles) + 1))
    layer.Save()
    baked = {}
    for name, src in (("skel", skel_in), ("angles", str(tmp_path / "angles.usda"))):
        usdhand.bake(src, str(tmp_path / f"{name}.usdc"))
        out = Usd.Stage.Open(str(tmp_path / f"{name}.usdc"))
        mesh = UsdGeom.Mesh(_mesh_prim(out))
        baked[name] = np.array([mesh.GetPointsAttr().Get(f) for f in range(1, 9)])
    moved = np.abs(baked["skel"] - baked["angles"]).max()
    assert moved <= 1e-6 * rig.frame.length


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
    expect = deform(rig, angles)
    for f in range(len(angles)):
        got = np.array(mesh.GetPointsAttr().Get(f + 1))
        assert np.abs(got - expect[f]).max() <= 1e-4 * rig.frame.length
    # the baked points are final: UsdSkel must not skin them again
    assert not UsdSkel.BindingAPI(mesh.GetPrim()).GetSkeletonRel().GetTargets()
