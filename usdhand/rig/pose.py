"""Joint angles -> posed skeleton -> posed sweep keys (paper section 2.6), batched over frames."""
from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from usdhand.errors import UserError
from usdhand.geometry import kernels
from usdhand.geometry.kinematics import forward_kinematics, local_rotations
from usdhand.geometry.rotations import slerp_matrices
from usdhand.rig.keys import SweepKeys
from usdhand.rig.skeleton import DOF_NAMES, DofTable

CLAMP_SILENT = 1e-3
"""Degrees beyond a limit that are clamped without a warning."""


class PoseError(UserError):
    """A pose that cannot be used (unknown DOF names, wrong lengths, non-finite angles)."""


def angles_array(dofs: Sequence[str], values: np.ndarray, where: str = "pose") -> np.ndarray:
    """Reorder angles given for ``dofs`` (F, len(dofs)) into the full DOF order (F, 24).

    Missing DOFs are 0; unknown names and non-finite values are errors (DESIGN.md).
    """
    values = np.atleast_2d(np.asarray(values, dtype=np.float64))
    dofs = list(dofs)
    unknown = [d for d in dofs if d not in DOF_NAMES]
    if unknown:
        raise PoseError(f"{where}: unknown DOF name(s) {', '.join(unknown)}")
    if len(set(dofs)) != len(dofs):
        raise PoseError(f"{where}: DOF names repeat")
    if values.shape[1] != len(dofs):
        raise PoseError(f"{where}: {values.shape[1]} angles for {len(dofs)} DOFs")
    if not np.all(np.isfinite(values)):
        raise PoseError(f"{where}: angles contain NaN or inf")
    out = np.zeros((len(values), len(DOF_NAMES)))
    out[:, [DOF_NAMES.index(d) for d in dofs]] = values
    return out


def angles_from_mapping(pose: Mapping[str, float]) -> np.ndarray:
    """A {dof: degrees} dict -> (1, 24)."""
    return angles_array(list(pose), np.array([list(pose.values())], dtype=np.float64))


def clamp_angles(table: DofTable, angles: np.ndarray,
                 times: Sequence[float] | None = None) -> np.ndarray:
    """Clamp (F, 24) angles to the rig's limits, warning once per DOF with the first time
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


def pose_skeleton(rig, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics for clamped angles (F, 24) -> joint rotations, translations."""
    frames, nj = len(angles), len(rig.joint_names)
    flex = np.zeros((frames, nj))
    abd = np.zeros((frames, nj))
    t = rig.dofs
    np.add.at(flex, (slice(None), t.joints[t.is_flex]), angles[:, t.is_flex])
    np.add.at(abd, (slice(None), t.joints[~t.is_flex]), angles[:, ~t.is_flex])
    if kernels.available():
        rot, trans = np.empty((frames, nj, 3, 3)), np.empty((frames, nj, 3))
        kernels.pose_module().skeleton_kernel(
            np.asarray(rig.parents, np.int64), _f64(rig.joint_positions), _f64(rig.axes.flex),
            _f64(rig.axes.abd), np.radians(flex), np.radians(abd), rot, trans)
        return rot, trans
    local = local_rotations(rig.axes.flex, rig.axes.abd, flex, abd)
    return forward_kinematics(rig.parents, rig.joint_positions, local)


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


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
    joint's own rotation (slerp between the parent bone's and the joint's bone rotation).
    """
    frames = rot.shape[0]
    if kernels.available():
        n = len(keys.joints)
        pos, out = np.empty((frames, n, 3)), np.empty((frames, n, 3, 3))
        kernels.pose_module().keys_kernel(
            _f64(rot), _f64(trans), np.asarray(keys.joints, np.int64),
            np.asarray(parents, np.int64), _f64(keys.positions), _f64(keys.frames),
            _f64(keys.blend), pos, out)
        return pos, out
    eye = np.broadcast_to(np.eye(3), (frames, 1, 3, 3))
    rot_ext = np.concatenate([rot, eye], axis=1)  # index -1 -> identity (forearm)
    trans_ext = np.concatenate([trans, np.zeros((frames, 1, 3))], axis=1)
    r = keys.joints
    rk = rot_ext[:, r]
    pos = np.einsum("fkij,kj->fki", rk, keys.positions) + trans_ext[:, r]
    half = keys.blend != 1.0
    if np.any(half):
        parent = np.where(r[half] >= 0, parents[np.maximum(r[half], 0)], -1)
        rk = rk.copy()
        rk[:, half] = slerp_matrices(rot_ext[:, parent], rk[:, half], keys.blend[half])
    return pos, rk @ keys.frames
