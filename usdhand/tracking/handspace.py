"""From a tracker's reference space to the rig's rest hand space: the tracked joints on the
rig's joints, scaled to the rig's bone lengths and carried onto the rig's rest palm.

The palm is the part of the hand the rig moves only with the wrist: the wrist, the metacarpal
bases and the index and middle knuckles. Its rotation per frame is the best rigid fit of those
joints' rest positions onto the tracked ones (Kabsch: Arun, Huang and Blostein 1987, the SVD
of the cross-covariance); with orientations, the wrist joint's tracked orientation times one
constant offset, the mean over the recording of (wrist orientation)^T (rigid fit): the
orientation carries the frame-to-frame motion (less noisy than a fit to a few close points),
the offset the difference between the tracker's wrist frame and the rig's palm, whatever
convention the runtime's wrist frame follows (a real hand's wrist frame is not the one the
rig's geometry defines). Removing it makes the angles independent of
the tracker's reference space and of the wrist's own motion, which no hand tracker observes
(there is no forearm joint).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from usdhand.errors import TrackingError
from usdhand.tracking.jointnames import RIG_NAMES
from usdhand.tracking.poses import quaternion_matrices
from usdhand.tracking.rigjoints import rest_frames
from usdhand.tracking.sequence import HandSequence

PALM_JOINTS: tuple[str, ...] = ("wrist", "thumb_cmc", "index_cmc", "middle_cmc", "ring_cmc",
                                "little_cmc", "index_mp", "middle_mp")
"""Rig joints that move only with the wrist (no DOF between them and it)."""

_MIRROR = np.diag([-1.0, 1.0, 1.0])


@dataclass
class HandSpace:
    """Tracked joints in the rig's rest hand space.

    ``targets`` (F, 25, 3): rig units, on the rig's joints (``rig.joint_names``), NaN where
    the family has no such joint; ``observed`` (25,) which rig joints the family has;
    ``scale``: rig units per metre of the recording (the rig's bone lengths over the
    tracked ones); ``palm`` (F, 3, 3) and ``origin`` (F, 3): the palm's rotation and
    translation into the (scaled) tracker space, x_tracker * scale = palm @ x + origin;
    ``bones`` (F, 25, 3, 3): with orientations, each tracked joint's bone rotation from the
    rig's rest frame of that joint (:func:`~usdhand.tracking.rigjoints.rest_frames`) in this
    space, NaN where the family has no such joint; None without.
    """

    targets: np.ndarray
    observed: np.ndarray
    scale: float
    palm: np.ndarray
    origin: np.ndarray
    bones: np.ndarray | None = None


def mirrored(seq: HandSequence) -> HandSequence:
    """``seq`` reflected in its X axis: the other hand (orientations M R M, which keeps the
    joint frames right-handed with -Z along the bone and -Y out of the palm)."""
    q = None
    if seq.orientations is not None:
        r = quaternion_matrices(seq.orientations)
        q = Rotation.from_matrix((_MIRROR @ r @ _MIRROR).reshape(-1, 3, 3)).as_quat()
        q = q.reshape(seq.orientations.shape)
    return HandSequence(seq.family, seq.joints, seq.times, seq.positions * [-1.0, 1.0, 1.0],
                        seq.tracked, "left" if seq.handedness == "right" else "right", q,
                        seq.radii, seq.source)


def on_rig(rig, seq: HandSequence) -> tuple[np.ndarray, np.ndarray]:
    """The recording's positions on the rig's joints (F, 25, 3), metres, NaN where the family
    has no such joint, and which rig joints it has (25,)."""
    names = list(rig.joint_names)
    out = np.full((seq.n_frames, len(names), 3), np.nan)
    observed = np.zeros(len(names), dtype=bool)
    for k, n in enumerate(RIG_NAMES[seq.family]):
        if n is not None:
            out[:, names.index(n)] = seq.positions[:, k]
            observed[names.index(n)] = True
    return out, observed


def segments(rig, observed: np.ndarray) -> list[tuple[int, int]]:
    """(ancestor, joint) pairs of rigid length: each observed joint with its nearest observed
    ancestor, when no DOF of an unobserved joint between them bends the segment (MediaPipe's
    wrist-to-ring-knuckle crosses the ring metacarpal's flexion: not rigid)."""
    has_dof = np.zeros(len(rig.parents), dtype=bool)
    has_dof[rig.dofs.joints] = True
    pairs = []
    for j, p in enumerate(rig.parents):
        if not observed[j] or p < 0:
            continue
        bent = False
        while p >= 0 and not observed[p]:
            bent |= bool(has_dof[p])
            p = rig.parents[p]
        if p >= 0 and not bent:
            pairs.append((int(p), j))
    return pairs


def bone_scale(rig, positions: np.ndarray, observed: np.ndarray,
               where: str = "hand sequence") -> float:
    """Rig units per metre: the rig's summed segment lengths over the tracked ones (each the
    median over frames, robust to noise and to a few bad frames)."""
    pairs = segments(rig, observed)
    a, b = np.array(pairs).T
    rest = np.asarray(rig.joint_positions, np.float64)
    rig_len = np.linalg.norm(rest[b] - rest[a], axis=1).sum()
    tracked_len = np.median(np.linalg.norm(positions[:, b] - positions[:, a], axis=2),
                            axis=0).sum()
    if not tracked_len > 0:
        raise TrackingError(f"{where}: the joints all coincide (no bone has a length)")
    return float(rig_len / tracked_len)


def kabsch(rest: np.ndarray, tracked: np.ndarray) -> np.ndarray:
    """Rotations (F, 3, 3) best carrying the centred rest points (K, 3) onto the centred
    tracked points (F, K, 3) (no reflection)."""
    h = np.einsum("ki,fkj->fij", rest - rest.mean(axis=0), tracked
                  - tracked.mean(axis=1, keepdims=True))
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, 1, 2) @ np.swapaxes(u, 1, 2)))
    fix = np.ones((len(h), 3))
    fix[:, 2] = d
    return np.swapaxes(vt, 1, 2) @ (fix[:, :, None] * np.swapaxes(u, 1, 2))


def hand_space(rig, seq: HandSequence, use_orientations: bool = True) -> HandSpace:
    """The tracked joints of ``seq`` in the rig's rest hand space (see the module doc)."""
    pos, observed = on_rig(rig, seq)
    scale = bone_scale(rig, pos, observed, seq.source or "hand sequence")
    pos = pos * scale
    names = list(rig.joint_names)
    palm_ids = [names.index(n) for n in PALM_JOINTS if observed[names.index(n)]]
    rest = np.asarray(rig.joint_positions, np.float64)
    palm = kabsch(rest[palm_ids], pos[:, palm_ids])
    bones = None
    if use_orientations and seq.orientations is not None:
        w = RIG_NAMES[seq.family].index("wrist")
        wrist = quaternion_matrices(seq.orientations[:, w])
        offset = Rotation.from_matrix(np.swapaxes(wrist, 1, 2) @ palm).mean().as_matrix()
        palm = wrist @ offset
        bones = tracked_bones(rig, seq, palm)
    origin = pos[:, palm_ids].mean(axis=1) - palm @ rest[palm_ids].mean(axis=0)
    targets = np.einsum("fba,fjb->fja", palm, pos - origin[:, None])
    return HandSpace(targets, observed, scale, palm, origin, bones)


def tracked_bones(rig, seq: HandSequence, palm: np.ndarray) -> np.ndarray:
    """(F, 25, 3, 3) the bone rotation of each rig joint the recording orients: its tracked
    frame carried into the rig's hand space (palm^T Q) times the rig's rest frame of the
    joint transposed (a posed joint frame is its bone's rotation times its rest frame); NaN
    where the family has no such joint."""
    names = list(rig.joint_names)
    out = np.full((seq.n_frames, len(names), 3, 3), np.nan)
    rest = rest_frames(rig)
    for k, n in enumerate(RIG_NAMES[seq.family]):
        if n is not None:
            j = names.index(n)
            q = quaternion_matrices(seq.orientations[:, k])
            out[:, j] = np.swapaxes(palm, 1, 2) @ q @ rest[j].T
    return out
