"""Helpers of the importer tests: a dense skin, stage editing, a synthetic asset, asset
comparison (the glTF writer is tests/gltf_writer.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from usdhand.anatomy import JOINT_NAMES, chain, joint_parents
from usdhand.io.asset import HandAsset

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom, UsdSkel, UsdValidation, Vt  # noqa: E402

from usdhand.usd.assetio import new_stage_for  # noqa: E402

IDX = {n: i for i, n in enumerate(JOINT_NAMES)}


# ---------------------------------------------------------------------------------------------
# helpers: dense skin, stage editing (the glTF writer is tests/gltf_writer.py)
# ---------------------------------------------------------------------------------------------
def dense_skin(asset: HandAsset) -> np.ndarray:
    d = np.zeros((len(asset.points), len(JOINT_NAMES)))
    k = asset.skin_indices.shape[1]
    np.add.at(d, (np.repeat(np.arange(len(asset.points)), k), asset.skin_indices.ravel()),
              asset.skin_weights.ravel())
    return d


def validation_errors(stage) -> list[str]:
    ctx = UsdValidation.ValidationContext(
        UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return sorted(f"{e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(stage))


def save(asset: HandAsset, path: Path) -> Path:
    stage = new_stage_for(asset, path)
    stage.GetRootLayer().Save()
    return path


def restrict_skeleton(path: Path, drop: set[str]) -> None:
    """Remove canonical joints ``drop`` from the written Skeleton (and remap influences)."""
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Hand/Skeleton"))
    tokens = list(skel.GetJointsAttr().Get())
    keep = [i for i, t in enumerate(tokens) if t.split("/")[-1] not in drop]
    new_index = np.full(len(tokens), -1)
    new_index[keep] = np.arange(len(keep))
    skel.GetJointsAttr().Set(Vt.TokenArray([tokens[i] for i in keep]))
    skel.GetJointNamesAttr().Set(Vt.TokenArray([tokens[i].split("/")[-1] for i in keep]))
    for attr in (skel.GetBindTransformsAttr(), skel.GetRestTransformsAttr()):
        m = np.array(attr.Get())
        attr.Set(Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(m[keep])))
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh) and prim.HasAPI(UsdSkel.BindingAPI):
            api = UsdSkel.BindingAPI(prim)
            pv = api.GetJointIndicesPrimvar()
            if pv and pv.HasAuthoredValue():
                ji = np.array(pv.Get())
                w = np.array(api.GetJointWeightsPrimvar().Get())
                assert np.all(new_index[ji[w > 0]] >= 0), "dropping weighted joints"
                pv.Set(Vt.IntArray.FromNumpy(np.maximum(new_index[ji], 0).astype(np.int32)))
    stage.GetRootLayer().Save()


def synthetic_asset(skin=False) -> HandAsset:
    """A small made-up hand: a straight-finger skeleton and a box per bone."""
    spread = {"thumb": -0.035, "index": -0.02, "middle": 0.0, "ring": 0.02, "little": 0.04}
    lengths = {"thumb": [0.0, 0.03, 0.035, 0.03, 0.025],
               "index": [0.0, 0.02, 0.06, 0.04, 0.025, 0.02]}
    pos = {"wrist": np.zeros(3)}
    for f, x in spread.items():
        steps = lengths.get(f, lengths["index"])
        y = 0.0
        for j, step in zip(chain(f), steps[1:]):
            y += step
            pos[j] = np.array([x * (1 + y * 5), y, 0.004 * (f == "thumb")])
    joints = np.array([pos[n] for n in JOINT_NAMES])
    pts, faces = [], []
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    owner = []
    for i, par in enumerate(joint_parents()):
        if par < 0:
            continue
        c = 0.5 * (joints[i] + joints[par])
        base = len(pts) * 8
        pts.append(c + cube * 0.004)
        faces += [[base + q for q in quad] for quad in quads]
        owner += [par] * 8
    points = np.concatenate(pts)
    asset = HandAsset(points=points, face_counts=np.full(len(faces), 4, np.int32),
                      face_indices=np.array(faces, np.int32).ravel(), joint_positions=joints,
                      side="left", name="synthetic_hand", source="test")
    if skin:
        asset.skin_indices = np.array(owner, np.int32)[:, None]
        asset.skin_weights = np.ones((len(points), 1))
    return asset



def welded_edge_uses(asset: HandAsset) -> tuple[int, np.ndarray]:
    """(distinct positions, how many triangles use each edge of the mesh welded by position)."""
    from usdhand.geometry.mesh import weld

    welded, rep = weld(asset.points)
    t = welded[asset.triangles]
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    return len(rep), np.unique(e, axis=0, return_counts=True)[1]


def assert_same_asset(a: HandAsset, b: HandAsset, skin=True):
    np.testing.assert_allclose(b.points, a.points, atol=1e-6)
    np.testing.assert_array_equal(b.face_counts, a.face_counts)
    np.testing.assert_array_equal(b.face_indices, a.face_indices)
    np.testing.assert_allclose(b.joint_positions, a.joint_positions, atol=1e-6)
    if skin:
        np.testing.assert_array_equal(b.skin_indices, a.skin_indices)
        np.testing.assert_allclose(b.skin_weights, a.skin_weights, atol=1e-6)
    assert b.meters_per_unit == a.meters_per_unit and b.up_axis == a.up_axis
    assert b.side == a.side
