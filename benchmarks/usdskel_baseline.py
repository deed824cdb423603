"""The UsdSkel side of the benchmarks: a UsdSkel-bound input with a SkelAnimation of a rig's
pose, and ``UsdSkel.BakeSkinning`` of it into a new .usdc.

    .venv/bin/python benchmarks/usdskel_baseline.py INPUT.usdc OUTPUT.usdc

As a script it is the baseline process of ``bench_pipeline.py``: it imports only pxr (no
numpy, no usdhand), opens INPUT, bakes points, normals and extent over the stage's time range
and saves OUTPUT, as a UsdSkel job would. ``bench_bake.py`` imports both functions.
"""
from __future__ import annotations

import sys
from pathlib import Path

from pxr import Gf, Sdf, Usd, UsdSkel


def write_usdskel_input(asset, rig, angles, times, path: Path, own_skin: bool = False) -> None:
    """The asset as a UsdSkel-bound mesh with a SkelAnimation of the rig's pose ``angles``
    (F, 25) at ``times``; LBS weights: the asset's own with ``own_skin``, else the rig's sweep
    weights given to the joint of the key nearest each bound t (4 influences)."""
    import numpy as np
    from pxr import Vt

    from usdhand.rig.pose import pose_skeleton
    from usdhand.rig.weights import joint_skin_weights
    from usdhand.usd.assetio import bone_frames, joint_paths, new_stage_for
    from usdhand.usd.usdskel_skinning import row_matrices

    if not own_skin or asset.skin_indices is None:
        asset.skin_indices, asset.skin_weights = joint_skin_weights(rig)
    stage = new_stage_for(asset, path)
    stage.SetStartTimeCode(float(times[0]))
    stage.SetEndTimeCode(float(times[-1]))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Hand/Skeleton"))
    anim = UsdSkel.Animation.Define(stage, "/Hand/Skeleton/Anim")
    anim.CreateJointsAttr(Vt.TokenArray(joint_paths()))
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets(
        [anim.GetPath()])
    bind = (np.asarray(asset.joint_matrices) if asset.joint_matrices is not None
            else bone_frames(asset.joint_positions, asset.side))
    rot, trans = pose_skeleton(rig, angles)
    for f, t in enumerate(times):
        world = bind @ row_matrices(rot[f], trans[f])
        local = np.array([world[j] if p < 0 else world[j] @ np.linalg.inv(world[p])
                          for j, p in enumerate(rig.parents)])
        anim.SetTransforms(Vt.Matrix4dArray.FromNumpy(local), Usd.TimeCode(float(t)))
    stage.GetRootLayer().Save()


def usdskel_bake(src: Path, out: Path, times=None) -> None:
    """UsdSkel.BakeSkinning of ``src`` (points, normals, extent) into a new .usdc layer over
    it, saved; over ``times[0]..times[-1]``, or the stage's time range when None."""
    if times is None:  # the input's own range (a new layer over it has none)
        source = Sdf.Layer.FindOrOpen(str(src))
        lo, hi = source.startTimeCode, source.endTimeCode
    else:
        lo, hi = float(times[0]), float(times[-1])
    layer = Sdf.Layer.CreateNew(str(out))
    layer.subLayerPaths.append(str(src))
    layer.startTimeCode, layer.endTimeCode = lo, hi
    stage = Usd.Stage.Open(layer)
    stage.SetEditTarget(layer)
    root = UsdSkel.Root(stage.GetPrimAtPath("/Hand"))
    if not UsdSkel.BakeSkinning(root, Gf.Interval(lo, hi)):
        raise RuntimeError("UsdSkel.BakeSkinning failed")
    layer.Save()


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__.splitlines()[2].strip())
    usdskel_bake(Path(sys.argv[1]), Path(sys.argv[2]))
