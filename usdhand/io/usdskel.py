"""UsdSkel hand importer: a ``UsdGeom.Mesh`` bound to a ``UsdSkel.Skeleton`` -> HandAsset.

:func:`read_usdskel` reads ``.usd``/``.usda``/``.usdc``/``.usdz``; :func:`read_usd_mesh` reads a
mesh that has no skeleton, with rest joints given from elsewhere (``usdhand rig --joints``).

Conventions
-----------
* **Which mesh.** The mesh bound to a Skeleton (a skinning target of a ``SkelRoot``, found with
  ``UsdSkel.Cache``; or a mesh whose ``skel:skeleton`` binding resolves outside a SkelRoot), or
  ``prim_path``. With no binding anywhere, the only mesh of a stage that holds exactly one
  Skeleton is used (no skin weights). Several candidates without ``prim_path`` is an error.
* **Space.** UsdSkel defines ``bindTransforms`` as the joints' world-space matrices at bind time
  and ``primvars:skel:geomBindTransform`` as the mesh's world-space transform at bind time
  (identity when unauthored). The asset is returned in that bind space: points are
  ``p @ geomBindTransform`` (row vectors) and joints are the bindTransforms, so points and
  joints agree whatever the mesh's own xform is (UsdSkel ignores a skinned mesh's transform
  as well). A bound mesh without joint influences is taken to world space with its
  local-to-world transform instead. Normals follow (inverse transpose); a mirroring transform
  or ``orientation = leftHanded`` reverses the winding so faces are always right-handed.
* **Joints.** Joint tokens are matched to the canonical joints with
  :func:`usdhand.io.jointmap.match_joints` on their last path component (``joint_map``
  overrides it). Missing fingertips whose DIP/IP joint exists are extrapolated (with a warning)
  along the parent bone to the farthest vertex weighted mostly to that bone, or to 0.8 x the
  parent bone's length; their ``source_joint_names`` entry is ``""``. Any other missing joint
  is an error naming the Skeleton prim.
* **Skin.** ``UsdSkel.SkinningQuery`` influences (through ``skel:joints`` when authored) are
  moved to canonical joints; weight on joints that are not hand joints goes to the nearest
  mapped ancestor joint, else the wrist (with a warning). Renormalized, heaviest first,
  ``(N, K)`` with K the largest count of non-zero influences of a vertex.
* **Side.** ``customData["usdhand:side"]`` on the mesh (written by
  :func:`usdhand.usd.assetio.write_asset`), else side tags in joint/prim names, else the file
  name, else None.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from usdhand.anatomy import FINGERS, JOINT_NAMES, chain
from usdhand.errors import UsdhandError
from usdhand.io.asset import HandAsset, check_transform
from usdhand.io.jointmap import detect_side, load_joint_map, match_joints, missing_joints
from usdhand.io.mesh_rules import index_range_problem
from usdhand.io.skinweights import compact_weights, dense_weights, nearest_hand_joints, normalize

__all__ = ["find_hand_mesh", "find_plain_mesh", "read_usd_mesh", "read_usdskel"]

_TIPS = {chain(f)[-1]: chain(f)[-2] for f in FINGERS}  # tip -> its DIP/IP


def _pxr():
    from pxr import Sdf, Usd, UsdGeom, UsdSkel  # lazy: start-up time

    return Sdf, Usd, UsdGeom, UsdSkel


def _value(attr, Usd):
    if not attr or not attr.HasValue():
        return None
    v = attr.Get(Usd.TimeCode.Default())
    if v is None:
        v = attr.Get(Usd.TimeCode.EarliestTime())
    return v


def _joint_parents(tokens: list[str]) -> np.ndarray:
    where = {t.strip("/"): i for i, t in enumerate(tokens)}
    parents = np.full(len(tokens), -1, dtype=np.int64)
    for i, t in enumerate(tokens):
        p = t.strip("/").rpartition("/")[0]
        while p:
            if p in where:
                parents[i] = where[p]
                break
            p = p.rpartition("/")[0]
    return parents


def _find_bound_meshes(stage, Usd, UsdGeom, UsdSkel):
    """{mesh path: (Skeleton, SkinningQuery | None)} for meshes bound to a skeleton."""
    found: dict = {}
    cache = UsdSkel.Cache()
    pred = Usd.TraverseInstanceProxies()
    for prim in Usd.PrimRange.Stage(stage, pred):
        if prim.IsA(UsdSkel.Root):
            root = UsdSkel.Root(prim)
            cache.Populate(root, pred)
            for binding in cache.ComputeSkelBindings(root, pred):
                skel = binding.GetSkeleton()
                for q in binding.GetSkinningTargets():
                    if q.GetPrim().IsA(UsdGeom.Mesh):
                        found[q.GetPrim().GetPath()] = (skel, q)
    for prim in Usd.PrimRange.Stage(stage, pred):
        if prim.IsA(UsdGeom.Mesh) and prim.GetPath() not in found \
                and prim.HasAPI(UsdSkel.BindingAPI):
            skel = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
            if skel:
                found[prim.GetPath()] = (skel, None)
    return found, cache


def _per_vertex(values: np.ndarray, interp: str, counts: np.ndarray, indices: np.ndarray,
                n: int, average: bool):
    """Primvar values -> per-vertex array, or None when faceVarying values disagree."""
    if interp in ("vertex", "varying"):
        return values if len(values) == n else None
    if interp == "constant":
        return np.repeat(values[:1], n, axis=0)
    if interp == "uniform":
        if len(values) != len(counts):
            return None
        values = np.repeat(values, counts, axis=0)
        interp = "faceVarying"
    if interp == "faceVarying":
        if len(values) != len(indices):
            return None
        acc = np.zeros((n, values.shape[1]))
        np.add.at(acc, indices, values)
        hits = np.bincount(indices, minlength=n)
        if average:
            return acc
        mean = acc / np.maximum(hits, 1)[:, None]
        if np.abs(values - mean[indices]).max(initial=0.0) > 1e-6 or np.any(hits == 0):
            return None
        return mean
    return None


def _select(stage, prim_path, path):
    """(mesh prim, Skeleton, SkinningQuery | None) the importer reads; ``path`` for messages."""
    _, Usd, UsdGeom, UsdSkel = _pxr()
    bound, _cache = _find_bound_meshes(stage, Usd, UsdGeom, UsdSkel)
    if prim_path is not None:
        prim = stage.GetPrimAtPath(str(prim_path))
        if not prim:
            raise UsdhandError(f"{path}: no prim at {prim_path}")
        if not prim.IsA(UsdGeom.Mesh):
            raise UsdhandError(f"{path}: {prim_path} is a {prim.GetTypeName() or 'typeless prim'}"
                            ", not a UsdGeom.Mesh")
        mesh_prim = prim
    else:
        if len(bound) > 1:
            raise UsdhandError(f"{path}: several skinned meshes "
                            f"{sorted(str(p) for p in bound)}; choose one with --prim")
        if bound:
            mesh_prim = stage.GetPrimAtPath(next(iter(bound)))
        else:
            meshes = [p for p in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies())
                      if p.IsA(UsdGeom.Mesh) and UsdGeom.Imageable(p).ComputePurpose()
                      != UsdGeom.Tokens.guide]  # not a rig guide (usdhand's palm surface)
            if not meshes:
                raise UsdhandError(f"{path}: no UsdGeom.Mesh found")
            if len(meshes) > 1:
                raise UsdhandError(f"{path}: no mesh is bound to a Skeleton and there are several "
                                f"meshes {[str(p.GetPath()) for p in meshes]}; choose one "
                                "with --prim")
            mesh_prim = meshes[0]
    mesh_path = mesh_prim.GetPath()
    skel, query = bound.get(mesh_path, (None, None))
    if skel is None:
        skel = (UsdSkel.BindingAPI(mesh_prim).GetInheritedSkeleton()
                if mesh_prim.HasAPI(UsdSkel.BindingAPI) else None)
    if not skel:
        skels = [p for p in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies())
                 if p.IsA(UsdSkel.Skeleton)]
        if len(skels) != 1:
            raise UsdhandError(f"{path}: mesh {mesh_path} is not bound to a Skeleton and the "
                            f"stage has {len(skels)} Skeleton prims "
                            f"{[str(p.GetPath()) for p in skels]}; bind it (skel:skeleton)")
        skel = UsdSkel.Skeleton(skels[0])
    return mesh_prim, skel, query


def find_hand_mesh(stage, prim_path: str | None = None):
    """The ``UsdGeom.Mesh`` prim :func:`read_usdskel` imports from ``stage`` (same rules and
    errors), e.g. to author a rig over it in a layer that sublayers the input."""
    return _select(stage, prim_path, stage.GetRootLayer().identifier)[0]


def read_usdskel(path, prim_path: str | None = None,
                 joint_map: dict | str | Path | None = None,
                 side: str | None = None) -> HandAsset:
    """Import a skinned hand mesh from a USD file (see the module doc for conventions).

    Parameters
    ----------
    path : ``.usd``/``.usda``/``.usdc``/``.usdz`` file.
    prim_path : the mesh prim to read, when the stage has several candidates.
    joint_map : overrides of the joint matching: ``{canonical: joint name or path}`` or a
        joint-map JSON file (:func:`usdhand.io.jointmap.load_joint_map`).
    side : ``"left"``/``"right"`` to pick one hand of a two-handed skeleton.
    """
    _, Usd, UsdGeom, _ = _pxr()
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    overrides = load_joint_map(joint_map) if isinstance(joint_map, (str, Path)) else joint_map
    stage = _open(path, Usd)
    mesh_prim, skel, query = _select(stage, prim_path, path)
    origin = f"{path}: Skeleton {skel.GetPrim().GetPath()}"
    mesh = UsdGeom.Mesh(mesh_prim)
    points, counts, indices = _topology(mesh, path)
    normals = _normals(mesh, counts, indices, len(points))
    st = _uvs(mesh, counts, indices, len(points), path)

    tokens = [str(t) for t in (_value(skel.GetJointsAttr(), Usd) or [])]
    if not tokens:
        raise UsdhandError(f"{origin} has no joints")
    sparents = _joint_parents(tokens)
    bind = _bind_transforms(skel, tokens, sparents, origin)
    if side is None:
        side = _declared_side(mesh_prim, skel, tokens, path)
    mapping = match_joints(tokens, side=side, overrides=overrides, origin=origin)
    missing = missing_joints(mapping)
    fixable = [c for c in missing if c in _TIPS and _TIPS[c] in mapping]
    fatal = [c for c in missing if c not in fixable]
    if fatal:
        raise UsdhandError(f"{origin} is not a complete hand: missing canonical joint(s) "
                        f"{', '.join(fatal)} (joints: {[t.rpartition('/')[2] for t in tokens]});"
                        " pass a joint map to name them")

    influences, geom_bind = _influences(mesh_prim, query, skel.GetPrim().GetPath(), path)
    dense = None
    if influences is not None:
        dense = _canonical_weights(influences, tokens, sparents, mapping, len(points), path,
                                   mesh_prim.GetPath(), origin)
    points, indices, normals = _to_bind_space(points, counts, indices, normals, geom_bind,
                                              mesh)
    joint_m, source_names = _joint_matrices(mapping, bind, tokens, points, origin)
    for tip in fixable:
        _extrapolate_tip(joint_m, tip, dense, points, origin)

    skin_indices = skin_weights = None
    if dense is not None:
        skin_indices, skin_weights = compact_weights(dense)

    return HandAsset(
        points=points,
        face_counts=counts.astype(np.int32),
        face_indices=indices.astype(np.int32),
        joint_positions=joint_m[:, 3, :3].copy(),
        normals=normals,
        uvs=st,
        joint_matrices=joint_m,
        skin_indices=skin_indices,
        skin_weights=skin_weights,
        side=side,
        meters_per_unit=float(UsdGeom.GetStageMetersPerUnit(stage)),
        up_axis=str(UsdGeom.GetStageUpAxis(stage)),
        source_joint_names=source_names,
        name=mesh_prim.GetName(),
        source=str(path),
    )


def find_plain_mesh(stage, prim_path: str | None = None):
    """The mesh prim of a hand without a skeleton: ``prim_path``, else the stage's only mesh
    that is no rig guide; a mesh bound to a Skeleton is refused (it has its own joints)."""
    _, Usd, UsdGeom, UsdSkel = _pxr()
    path = stage.GetRootLayer().identifier
    if prim_path is not None:
        prim = stage.GetPrimAtPath(str(prim_path))
        if not prim or not prim.IsA(UsdGeom.Mesh):
            raise UsdhandError(f"{path}: no UsdGeom.Mesh at {prim_path}")
    else:
        meshes = [p for p in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies())
                  if p.IsA(UsdGeom.Mesh) and UsdGeom.Imageable(p).ComputePurpose()
                  != UsdGeom.Tokens.guide]
        if len(meshes) != 1:
            raise UsdhandError(f"{path}: {len(meshes)} meshes "
                               f"{[str(p.GetPath()) for p in meshes]}; choose one with --prim")
        prim = meshes[0]
    rel = UsdSkel.BindingAPI(prim).GetSkeletonRel() if prim.HasAPI(UsdSkel.BindingAPI) \
        else None
    if rel and rel.GetTargets():
        raise UsdhandError(f"{path}: mesh {prim.GetPath()} is bound to a Skeleton "
                           f"{rel.GetTargets()[0]}; rig it without --joints")
    return prim


def read_usd_mesh(path, joint_positions_m: np.ndarray, side: str,
                  prim_path: str | None = None) -> HandAsset:
    """A hand mesh without a skeleton (``prim_path``, else the stage's only mesh that is no
    rig guide) as a HandAsset whose rest joints are ``joint_positions_m`` ((25, 3) metres, in
    the mesh's own point space): the points as authored, no skin weights."""
    _, Usd, UsdGeom, _ = _pxr()
    path = Path(path)
    stage = _open(path, Usd)
    prim = find_plain_mesh(stage, prim_path)
    mesh = UsdGeom.Mesh(prim)
    points, counts, indices = _topology(mesh, path)
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    return HandAsset(
        points=points, face_counts=counts.astype(np.int32),
        face_indices=indices.astype(np.int32),
        joint_positions=np.asarray(joint_positions_m, dtype=np.float64) / mpu,
        normals=_normals(mesh, counts, indices, len(points)),
        uvs=_uvs(mesh, counts, indices, len(points), path), side=side,
        meters_per_unit=mpu, up_axis=str(UsdGeom.GetStageUpAxis(stage)),
        name=prim.GetName(), source=str(path))


def _open(path: Path, Usd):
    """The stage of ``path``, or a UsdhandError naming the file."""
    from pxr import Tf  # lazy: start-up time

    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as exc:
        raise UsdhandError(f"{path}: cannot open as a USD stage ({str(exc).strip()})") from None
    if stage is None:
        raise UsdhandError(f"{path}: cannot open as a USD stage")
    return stage


def _topology(mesh, path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (N, 3) float64, face counts, face indices), checked against each other."""
    _, Usd, _, _ = _pxr()
    mesh_path = mesh.GetPrim().GetPath()
    pts = _value(mesh.GetPointsAttr(), Usd)
    counts = _value(mesh.GetFaceVertexCountsAttr(), Usd)
    indices = _value(mesh.GetFaceVertexIndicesAttr(), Usd)
    if pts is None or counts is None or indices is None:
        raise UsdhandError(f"{path}: mesh {mesh_path} lacks points or topology")
    points = np.array(pts, dtype=np.float64).reshape(-1, 3)
    counts = np.array(counts, dtype=np.int64)
    indices = np.array(indices, dtype=np.int64)
    n = len(points)
    if counts.sum() != len(indices) or (len(indices) and (indices.min() < 0 or indices.max() >= n)):
        raise UsdhandError(f"{path}: mesh {mesh_path} has inconsistent topology "
                        f"({counts.sum()} face-vertices, {len(indices)} indices, {n} points)")
    return points, counts, indices


def _normals(mesh, counts: np.ndarray, indices: np.ndarray, n: int) -> np.ndarray | None:
    """Per-vertex normals of the ``n`` points (the ``normals`` primvar, else the attribute),
    or None."""
    _, Usd, UsdGeom, _ = _pxr()
    pv = UsdGeom.PrimvarsAPI(mesh.GetPrim()).GetPrimvar("normals")
    if pv and pv.HasAuthoredValue():
        raw, interp = pv.ComputeFlattened(), pv.GetInterpolation()
    else:
        raw, interp = _value(mesh.GetNormalsAttr(), Usd), mesh.GetNormalsInterpolation()
    if raw is not None and len(raw):
        return _per_vertex(np.array(raw, dtype=np.float64).reshape(-1, 3), str(interp),
                           counts, indices, n, average=True)
    return None


def _uvs(mesh, counts: np.ndarray, indices: np.ndarray, n: int,
         path: Path) -> np.ndarray | None:
    """Per-vertex texture coordinates of the ``n`` points (``st``, else the first TexCoord2f
    primvar), or None (with a warning when they are split at seams)."""
    Sdf, _, UsdGeom, _ = _pxr()
    primvars = UsdGeom.PrimvarsAPI(mesh.GetPrim())
    st = None
    st_pv = primvars.GetPrimvar("st")
    if not (st_pv and st_pv.HasAuthoredValue()):
        cands = sorted((p for p in primvars.GetPrimvarsWithAuthoredValues()
                        if p.GetTypeName() == Sdf.ValueTypeNames.TexCoord2fArray),
                       key=lambda p: str(p.GetPrimvarName()))
        st_pv = cands[0] if cands else None
    if st_pv:
        raw = st_pv.ComputeFlattened()
        if raw is not None and len(raw):
            st = _per_vertex(np.array(raw, dtype=np.float64).reshape(-1, 2),
                             str(st_pv.GetInterpolation()), counts, indices, n, average=False)
            if st is None:
                warnings.warn(f"{path}: {mesh.GetPrim().GetPath()} primvar "
                              f"{st_pv.GetPrimvarName()} is split at seams (faceVarying); uvs "
                              "dropped (weld-free import keeps one value per vertex)",
                              stacklevel=3)
    return st


def _bind_transforms(skel, tokens: list[str], sparents: np.ndarray, origin: str) -> np.ndarray:
    """(J, 4, 4) world bind transforms of the skeleton's joints; from the rest pose (with a
    warning) when bindTransforms are missing."""
    _, Usd, _, _ = _pxr()
    bind = _value(skel.GetBindTransformsAttr(), Usd)
    if bind is not None and len(bind) == len(tokens):
        return np.array(bind, dtype=np.float64).reshape(-1, 4, 4)
    rest = _value(skel.GetRestTransformsAttr(), Usd)
    if rest is None or len(rest) != len(tokens):
        raise UsdhandError(f"{origin} has neither bindTransforms nor restTransforms for its "
                        f"{len(tokens)} joints")
    warnings.warn(f"{origin} has no valid bindTransforms; using the rest pose", stacklevel=3)
    rest = np.array(rest, dtype=np.float64).reshape(-1, 4, 4)
    bind = np.full_like(rest, np.nan)
    done = np.zeros(len(tokens), bool)
    for i in range(len(tokens)):  # iteratively, parents first: linear, no recursion
        up, j = [], i
        while j >= 0 and not done[j]:
            up.append(j)
            j = int(sparents[j])
        for k in reversed(up):
            p = int(sparents[k])
            bind[k] = rest[k] if p < 0 else rest[k] @ bind[p]
            done[k] = True
    return bind


def _declared_side(mesh_prim, skel, tokens: list[str], path: Path) -> str | None:
    """The mesh's ``usdhand:side`` custom data, else side tags in joint, prim or file names."""
    declared = mesh_prim.GetCustomDataByKey("usdhand:side")
    return (declared if declared in ("left", "right") else None) \
        or detect_side(tokens) \
        or detect_side([mesh_prim.GetName(), skel.GetPrim().GetName()]
                       + [str(a.name) for a in mesh_prim.GetPath().GetPrefixes()]) \
        or detect_side([path.name])


def _influences(mesh_prim, query, skel_path, path: Path):
    """((joint indices, weights, elementSize, rigid, joint order) or None, geomBindTransform):
    from the SkinningQuery, else the mesh's own binding primvars (with a warning when the mesh
    is outside a SkelRoot); an unskinned mesh's local-to-world transform as the bind."""
    _, Usd, UsdGeom, UsdSkel = _pxr()
    geom_bind = np.eye(4)
    influences = None
    if query is not None and query.HasJointInfluences():
        geom_bind = np.array(query.GetGeomBindTransform(Usd.TimeCode.Default()),
                             dtype=np.float64)
        ji, jw = query.ComputeJointInfluences(Usd.TimeCode.Default())
        k = int(query.GetNumInfluencesPerComponent())
        order = query.GetJointOrder()
        influences = (np.array(ji, dtype=np.int64), np.array(jw, dtype=np.float64), k,
                      query.IsRigidlyDeformed(), None if order is None else [str(t) for t in order])
    elif mesh_prim.HasAPI(UsdSkel.BindingAPI):
        api = UsdSkel.BindingAPI(mesh_prim)
        jip, jwp = api.GetJointIndicesPrimvar(), api.GetJointWeightsPrimvar()
        if jip and jwp and jip.HasAuthoredValue() and jwp.HasAuthoredValue():
            gb = _value(api.GetGeomBindTransformAttr(), Usd)
            if gb is not None:
                geom_bind = np.array(gb, dtype=np.float64)
            order = _value(api.GetJointsAttr(), Usd)
            influences = (np.array(jip.ComputeFlattened(), dtype=np.int64),
                          np.array(jwp.ComputeFlattened(), dtype=np.float64),
                          int(jip.GetElementSize()), jip.GetInterpolation() == "constant",
                          None if order is None else [str(t) for t in order])
            if query is None:
                warnings.warn(f"{path}: {mesh_prim.GetPath()} is bound to {skel_path} outside "
                              "a SkelRoot (UsdSkel will not skin it); reading its influences "
                              "anyway", stacklevel=3)
    if influences is None:
        xf = UsdGeom.Xformable(mesh_prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
        geom_bind = np.array(xf, dtype=np.float64)
    return influences, geom_bind


def _canonical_weights(influences, tokens: list[str], sparents: np.ndarray,
                       mapping: dict[str, int], n: int, path: Path, mesh_path,
                       origin: str) -> np.ndarray:
    """The influences on the skeleton's joints -> (N, 25) normalized canonical weights
    (:mod:`usdhand.io.skinweights`); weight on joints that are not hand joints goes to the
    nearest hand ancestor or the wrist, with a warning."""
    ji, jw, k, rigid, order = influences
    if k < 1 or len(ji) != len(jw) or len(ji) % k:
        raise UsdhandError(f"{path}: {mesh_path} joint influences are malformed "
                        f"({len(ji)} indices, {len(jw)} weights, elementSize {k})")
    ji, jw = ji.reshape(-1, k), jw.reshape(-1, k)
    if rigid:
        ji, jw = np.repeat(ji[:1], n, axis=0), np.repeat(jw[:1], n, axis=0)
    if len(ji) != n:
        raise UsdhandError(f"{path}: {mesh_path} has {len(ji)} influence sets for {n} points")
    where = {t.strip("/"): i for i, t in enumerate(tokens)}
    local = (np.arange(len(tokens)) if order is None
             else np.array([where.get(t.strip("/"), -1) for t in order], dtype=np.int64))
    if bad := index_range_problem(ji, len(local), "joints"):
        raise UsdhandError(f"{path}: {mesh_path} jointIndices: {bad}")
    canon_of_skel = np.full(len(tokens), -1, dtype=np.int64)
    for c, i in mapping.items():
        canon_of_skel[i] = JOINT_NAMES.index(c)
    target = nearest_hand_joints(sparents, canon_of_skel)
    folded = [i for i in range(len(tokens)) if canon_of_skel[i] < 0]
    skel_idx = local[ji]
    canon = np.where(skel_idx >= 0, target[np.maximum(skel_idx, 0)], 0)
    jw = np.where(jw > 0, jw, 0.0)
    dense = dense_weights(canon, jw)
    heavy_unmapped = (np.isin(skel_idx, folded) | (skel_idx < 0)) & (jw > 0)
    if heavy_unmapped.any():
        names = sorted({tokens[i].rpartition("/")[2]
                        for i in np.unique(skel_idx[heavy_unmapped]) if i >= 0})
        warnings.warn(f"{origin}: joints {names or ['(not in the skeleton)']} are not hand "
                      "joints; their weight goes to the nearest hand ancestor or the wrist",
                      stacklevel=3)
    return normalize(dense, f"{path}: {{}} vertices of {mesh_path} have no skin weight; bound "
                     "to the wrist", stacklevel=3)


def _to_bind_space(points: np.ndarray, counts: np.ndarray, indices: np.ndarray,
                   normals: np.ndarray | None, geom_bind: np.ndarray, mesh):
    """Points, face indices and normals in bind space (``p @ geomBindTransform``); the winding
    reversed by a mirroring transform or ``orientation = leftHanded``."""
    _, _, UsdGeom, _ = _pxr()
    points = points @ geom_bind[:3, :3] + geom_bind[3, :3]
    flip = np.linalg.det(geom_bind[:3, :3]) < 0
    if mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded:
        flip = not flip
    if flip:
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        pieces = [indices[s:s + c][::-1] for s, c in zip(starts, counts)]
        indices = np.concatenate(pieces) if pieces else indices
    if normals is not None:
        normals = normals @ np.linalg.inv(geom_bind[:3, :3]).T
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        normals = normals / np.where(length > 0, length, 1.0)
    return points, indices, normals


def _joint_matrices(mapping: dict[str, int], bind: np.ndarray, tokens: list[str],
                    points: np.ndarray, origin: str) -> tuple[np.ndarray, list[str]]:
    """(25, 4, 4) rest transforms of the canonical joints (zero for missing ones) and each
    one's source joint name, every transform checked in range."""
    joint_m = np.zeros((len(JOINT_NAMES), 4, 4))
    source_names = [""] * len(JOINT_NAMES)
    size = float(np.linalg.norm(np.ptp(points, axis=0))) if len(points) else 1.0
    for c, i in mapping.items():
        ci = JOINT_NAMES.index(c)
        joint_m[ci] = bind[i]
        source_names[ci] = tokens[i]
        check_transform(bind[i], f"{origin}: joint {tokens[i]} ({c}) rest transform",
                        size or 1.0)
    return joint_m, source_names


def _extrapolate_tip(joint_m: np.ndarray, tip: str, dense: np.ndarray | None,
                     points: np.ndarray, origin: str) -> None:
    """Put a missing fingertip joint along its DIP/IP bone: at the farthest vertex weighted
    mostly to that bone, else 0.8 x the parent bone's length (with a warning)."""
    ci, di = JOINT_NAMES.index(tip), JOINT_NAMES.index(_TIPS[tip])
    pi = JOINT_NAMES.index(chain(tip.split("_")[0])[-3])
    dip, par = joint_m[di, 3, :3], joint_m[pi, 3, :3]
    bone = dip - par
    length = float(np.linalg.norm(bone))
    if length <= 0:
        raise UsdhandError(f"{origin}: cannot extrapolate {tip}: {_TIPS[tip]} coincides with "
                        "its parent")
    d = bone / length
    reach, how = 0.8 * length, "0.8 x the parent bone length"
    if dense is not None:
        mine = dense.argmax(axis=1) == di
        if mine.any():
            proj = (points[mine] - dip) @ d
            if proj.max() > 0:
                reach, how = float(proj.max()), "the farthest vertex of that bone"
    joint_m[ci] = joint_m[di]
    joint_m[ci, 3, :3] = dip + d * reach
    warnings.warn(f"{origin} has no {tip} joint; extrapolated it from {_TIPS[tip]} along "
                  f"the bone ({how}, {reach:.4g} units)", stacklevel=3)
