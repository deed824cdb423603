"""Building a rig from a hand mesh and its skeleton (paper Fig. 1: mesh -> skeleton -> sweeps
-> bound vertices)."""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import FINGERS, JOINT_NAMES, joint_parents
from usdhand.errors import RigError, UsdhandError
from usdhand.io.asset import HandAsset
from usdhand.resources import sample_file
from usdhand.rig.binding import bind_sweep
from usdhand.rig.creases import MP_DOFS, Crease, bind_creases, load_creases
from usdhand.rig.fit import NotAHandError, check_fit
from usdhand.rig.keys import KEY_CAP, KEY_RATIO, sweep_keys
from usdhand.rig.model import DEFAULT_STACK, HandRig
from usdhand.rig.palm import build_palm
from usdhand.rig.rig_rules import check_rig
from usdhand.rig.skeleton import dof_table, hand_frame, joint_axes
from usdhand.rig.weights import funnel_weights, skin_weights

WEIGHT_METHODS = ("funnel", "skin")
DEFAULT_CREASES = sample_file("creases.json")
"""The default crease set: thenar, proximal and distal transverse creases."""


def build_rig(asset: HandAsset, weights: str | None = None, key_ratio: float = KEY_RATIO,
              key_cap: float = KEY_CAP, creases: list[Crease] | None = None,
              crease_mask: np.ndarray | None = None, mask_depth: float | None = None,
              crease_source: str = "") -> HandRig:
    """Rig ``asset``: derive axes and limits, place the keys, bind every vertex, weight it,
    then fit the palm surface and bind the palm vertices and creases to it.

    ``weights`` is ``"funnel"`` (section 2.4), ``"skin"`` (the input's skin weights summed per
    digit) or None: skin when the input carries skin weights (it folds less on a real skinned
    hand), else funnel. ``creases`` are curves in the palm's (u, v) domain
    (None: the default set in ``samples/creases.json``; [] for none); ``crease_mask`` (H, W) is
    a painted mask of that domain with maximum depth ``mask_depth`` (scene units).

    A mesh that is not a hand around its skeleton is refused here, not at bake time: a
    :class:`~usdhand.rig.fit.NotAHandError` (a :class:`RigError`) names the input and the
    finger that failed (:mod:`usdhand.rig.fit`), or says that no palm surface fits it.
    """
    points = np.asarray(asset.points, dtype=np.float64)
    joints = np.asarray(asset.joint_positions, dtype=np.float64)
    where = asset.source or asset.name
    has_skin = asset.skin_indices is not None and asset.skin_weights is not None
    if weights is None:
        weights = "skin" if has_skin else "funnel"
    if weights not in WEIGHT_METHODS:
        raise UsdhandError(f"unknown weight method {weights!r}; choose from {WEIGHT_METHODS}")
    if weights == "skin" and not has_skin:
        raise UsdhandError(f"{where}: --weights skin needs an input with "
                        "skin weights (glTF JOINTS_0/WEIGHTS_0 or UsdSkel jointWeights)")
    triangles = asset.triangles
    try:
        with np.errstate(invalid="ignore", divide="ignore"):  # coincident joints: raised below
            frame = hand_frame(joints, asset.side)
            axes = joint_axes(joints, frame)
        sweeps = [sweep_keys(f, joints, axes, frame.length, key_ratio, key_cap)
                  for f in FINGERS]
    except ValueError as e:  # the skeleton's own geometry (coincident joints, no palm side)
        raise RigError(f"{where}: {e}") from None
    check_fit(points, triangles, joints, frame, where)
    n = len(points)
    bind_t = np.empty((n, len(sweeps)))
    bind_tdh = np.empty((n, len(sweeps), 3))
    for k, s in enumerate(sweeps):
        bind_t[:, k], bind_tdh[:, k] = bind_sweep(points, triangles, s)
    if weights == "skin":
        w = skin_weights(points, joints, asset.skin_indices, asset.skin_weights)
    else:
        w = funnel_weights(points, joints)
    dofs = dof_table(axes)
    try:
        palm = build_palm(points, triangles, joints, frame)
    except ValueError as e:  # every hand has a palm: without one this is no hand's mesh
        raise NotAHandError(f"{where}: not a hand around its skeleton: no palm surface "
                            f"fits it ({e})") from None
    crease_rig = None
    if palm is not None:
        if creases is None:
            creases = load_creases(DEFAULT_CREASES, asset.meters_per_unit)
            crease_source = crease_source or "default"
        if creases or crease_mask is not None:
            mp_max = np.array([dofs.upper[dofs.index(d)] for d in MP_DOFS])
            depth = mask_depth if mask_depth is not None else 0.0
            crease_rig = bind_creases(creases, palm.uv, palm.blend, mp_max, crease_source,
                                      crease_mask, depth)
    stack = [s for s in DEFAULT_STACK if (s != "palm" or palm is not None)
             and (s != "crease" or crease_rig is not None)]
    rig = HandRig(
        rest_points=points, joint_names=JOINT_NAMES, parents=joint_parents(),
        joint_positions=joints, axes=axes, frame=frame, dofs=dofs, sweeps=sweeps,
        bind_t=bind_t, bind_tdh=bind_tdh, weights=w, weight_method=weights,
        deformers=stack, meters_per_unit=asset.meters_per_unit, palm=palm,
        creases=crease_rig, triangles=triangles,
        skin_indices=np.asarray(asset.skin_indices, dtype=np.int32) if has_skin else None,
        skin_weights=np.asarray(asset.skin_weights, dtype=np.float32) if has_skin else None)
    check_rig(rig, where)  # what reading it back would refuse is refused here, at rig time
    return rig
