"""Joint angles -> posed skeleton -> posed sweep keys (paper section 2.6), batched over frames."""
from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from usdhand.errors import UsdhandError
from usdhand.geometry.kernels.posing import Bones, Keys, Skeleton, posed_bones, posed_keys
from usdhand.rig.keys import SweepKeys
from usdhand.rig.skeleton import DOF_KINDS, DOF_NAMES, DofTable

CLAMP_SILENT = 1e-3
"""Degrees beyond a limit that are clamped without a warning."""


class PoseError(UsdhandError):
    """A pose that cannot be used (unknown DOF names, wrong lengths, non-finite angles)."""


def angles_array(dofs: Sequence[str], values, where: str = "pose",
                 times: Sequence[float] | None = None) -> np.ndarray:
    """Reorder angles given for ``dofs`` (F, len(dofs)) into the full DOF order (F, 25).

    Missing DOFs are 0; unknown names, values that are not numbers, a wrong shape and
    non-finite values are :class:`PoseError` naming ``where``, the DOF and the frame (its
    time when ``times`` are given). The one check of every pose read: the API's
    arrays and dicts (:func:`pose_angles`) and the files the CLI reads
    (:func:`usdhand.usd.poseio.read_pose`).
    """
    dofs = list(dofs)
    unknown = [str(d) for d in dofs if d not in DOF_NAMES]
    if unknown:
        raise PoseError(f"{where}: unknown DOF name(s) {', '.join(unknown)}")
    if len(set(dofs)) != len(dofs):
        raise PoseError(f"{where}: DOF names repeat")
    values = _numeric(values, where, len(dofs))
    if values.ndim == 1:
        values = values[None]
    if values.ndim != 2 or values.shape[1] != len(dofs):
        got = f"{values.shape[1]} angles" if values.ndim == 2 else f"shape {values.shape}"
        raise PoseError(f"{where}: {got} for {len(dofs)} DOFs; expected (frames, "
                        f"{len(dofs)}), one angle per DOF in order ({', '.join(dofs[:2])}, ...)")
    bad = ~np.isfinite(values)
    if np.any(bad):
        f, d = (int(i[0]) for i in np.nonzero(bad))
        when = f"time {times[f]:g}" if times is not None else f"frame index {f}"
        raise PoseError(f"{where}: {dofs[d]} is {values[f, d]} at {when} (angles must be "
                        "finite degrees)")
    out = np.zeros((len(values), len(DOF_NAMES)))
    out[:, [DOF_NAMES.index(d) for d in dofs]] = values
    return out


def _numeric(values, where: str, width: int) -> np.ndarray:
    """``values`` as a float64 array, or a :class:`PoseError` saying why they are not
    numbers (None, strings, objects, ragged rows)."""
    if values is None:
        raise PoseError(f"{where}: no angles (None); expected (frames, {width}) degrees")
    try:
        a = np.asarray(values)
    except ValueError as exc:  # ragged nested sequences
        raise PoseError(f"{where}: angles are not a (frames, {width}) array ({exc})") from None
    if a.dtype.kind not in "iuf":
        kind = _KINDS.get(a.dtype.kind, str(a.dtype))
        raise PoseError(f"{where}: angles must be numbers (degrees), (frames, {width}); got "
                        f"an array of {kind} (e.g. {_first(a)!r})")
    return a.astype(np.float64, copy=False)


_KINDS = {"O": "objects", "U": "strings", "S": "bytes", "b": "booleans",
          "c": "complex numbers", "M": "datetimes", "m": "time deltas", "V": "records"}


def _first(a: np.ndarray):
    """The first element of ``a`` that is not a real number (else the first), for messages."""
    first = a.flat[0] if a.size else None
    for v in a.flat:
        if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, bool):
            first = v
            break
    return first.item() if isinstance(first, np.generic) else first


def angles_from_mapping(pose: Mapping[str, float], where: str = "pose") -> np.ndarray:
    """A {dof: degrees} dict -> (1, 25)."""
    for dof, v in pose.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise PoseError(f"{where}: {dof} = {v!r} is not a number (degrees)")
    return angles_array(list(pose), np.array([list(pose.values())], dtype=np.float64), where)


def pose_angles(angles, where: str = "pose") -> np.ndarray:
    """The (F, 25) angles of an API pose: a {dof: degrees} dict, or an array (25,) or
    (F, 25) in :data:`DOF_NAMES` order, checked by :func:`angles_array`."""
    if isinstance(angles, Mapping):
        return angles_from_mapping(angles, where)
    return angles_array(DOF_NAMES, angles, where)


def clamp_angles(table: DofTable, angles: np.ndarray,
                 times: Sequence[float] | None = None) -> np.ndarray:
    """Clamp (F, 25) angles to the rig's limits, warning once per DOF with the first time
    (excesses below ``CLAMP_SILENT`` degrees, round-off of converted poses, clamp silently)."""
    clamped = np.clip(angles, table.lower, table.upper)
    excess = np.abs(clamped - angles) > CLAMP_SILENT
    for d in np.nonzero(np.any(excess, axis=0))[0]:
        f = int(np.nonzero(excess[:, d])[0][0])
        when = f"time {times[f]:g}" if times is not None else f"frame index {f}"
        warnings.warn(f"{table.names[d]} = {angles[f, d]:.2f} deg at {when} is outside its "
                      f"limits [{table.lower[d]:.1f}, {table.upper[d]:.1f}]; clamped",
                      stacklevel=2)
    return clamped


def random_angles(table: DofTable, seed: int) -> np.ndarray:
    """(D,) angles drawn uniformly within the rig's limits (every DOF), from ``seed`` (the same
    pose for the same seed and limits: the quality report's and the tests' random poses)."""
    return np.random.default_rng(seed).uniform(table.lower, table.upper)


def joint_angles(rig, angles: np.ndarray) -> dict[str, np.ndarray]:
    """{kind: (F, J) degrees per joint} of DOF angles (F, D) in ``rig.dofs.names`` order, for
    each of :data:`~usdhand.rig.skeleton.DOF_KINDS` (0 where a joint has no such DOF)."""
    frames, nj = len(angles), len(rig.joint_names)
    t = rig.dofs
    out = {}
    for kind in DOF_KINDS:
        a = np.zeros((frames, nj))
        sel = t.of_kind(kind)
        np.add.at(a, (slice(None), t.joints[sel]), angles[:, sel])
        out[kind] = a
    return out


def pose_skeleton(rig, angles: np.ndarray) -> Bones:
    """Forward kinematics for clamped angles (F, D) -> joint rotations, translations
    (:func:`usdhand.geometry.kernels.posing.posed_bones`)."""
    a = joint_angles(rig, angles)
    ax = rig.axes
    return posed_bones(Skeleton(rig.parents, rig.joint_positions, ax.flex, ax.abd, ax.twist),
                       a["flex"], a["abd"], a["rot"])


def concatenated_keys(sweeps: Sequence[SweepKeys]) -> SweepKeys:
    """Every sweep's keys as one :class:`SweepKeys` (in order), so that one
    :func:`pose_keys` call poses them all; ``params`` are each sweep's own, concatenated."""
    cat = [np.concatenate([getattr(k, f) for k in sweeps])
           for f in ("positions", "frames", "joints", "blend", "params", "joint_params")]
    return SweepKeys("+".join(k.name for k in sweeps), *cat)


def pose_keys(keys: SweepKeys, parents: np.ndarray, rot: np.ndarray,
              trans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Posed key positions (F, K, 3) and frames (F, K, 3, 3) of one sweep.

    A key moves with the bone of ``keys.joints``; a joint key's frame takes ``blend`` of that
    joint's own rotation (slerp between the parent bone's and the joint's bone rotation;
    :func:`usdhand.geometry.kernels.posing.posed_keys`).
    """
    return posed_keys(Keys(keys.joints, keys.positions, keys.frames, keys.blend, parents),
                      Bones(rot, trans))
