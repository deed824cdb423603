"""Per-vertex sweep weights (paper section 2.4, Fig. 6-8).

Funnel weights: each sweep's funnel is centred on its digit's axis (the joint chain from the
wrist to the tip) and a vertex's raw weight is inversely proportional to a power of its
distance from that axis, w_k ~ 1 / r_k^p. Near the wrist all axes meet, so the funnel is wide
and weights blend; toward each finger base the exponent p rises smoothly from ``PALM_POWER``
to ``FINGER_POWER``, which narrows the funnel to the finger, so vertices of a finger end with
weight exactly 1 on their own sweep while the webs between fingers stay shared by their two
neighbours. Weights are normalized per vertex and tiny ones snapped to 0.

Skin weights (``--weights skin``): the input's per-joint skin weights summed per digit, the
wrist joint's share spread by the funnel weights.

Joint skin weights from sweep weights (:func:`joint_skin_weights`): for skinning a mesh that
came without any with the ``lbs``/``dqs`` baselines.
"""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import FINGERS, chain
from usdhand.geometry.falloff import smoothstep
from usdhand.rig.skeleton import JOINT_INDEX

PALM_POWER = 2.0
"""Inverse-distance exponent on the palm and back of the hand (wide funnel)."""
FINGER_POWER = 40.0
"""Exponent past a finger's base (narrow funnel: the nearest finger takes everything)."""
RAMP_START = 0.0
RAMP_END = 0.75
"""The exponent ramps between these positions along the proximal phalanx, measured from the
MP joint in units of the phalanx length: from the MP to past the webs."""
SNAP = 1e-4
"""Weights below this are set to 0 before the final normalization."""


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    s = np.clip((points - a) @ ab / ab.dot(ab), 0.0, 1.0)
    return np.linalg.norm(points - (a + s[:, None] * ab), axis=1)


def axis_distances(points: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """(N, 5) distance of each point from each digit's axis polyline (wrist -> tip)."""
    out = np.empty((len(points), len(FINGERS)))
    for k, f in enumerate(FINGERS):
        ids = [JOINT_INDEX["wrist"]] + [JOINT_INDEX[n] for n in chain(f)]
        p = joints[ids]
        out[:, k] = np.min([_segment_distance(points, p[i], p[i + 1])
                            for i in range(len(p) - 1)], axis=0)
    return out


def finger_coordinates(points: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """(N, 5) signed position past each digit's MP joint, in units of its proximal phalanx."""
    out = np.empty((len(points), len(FINGERS)))
    for k, f in enumerate(FINGERS):
        mp = joints[JOINT_INDEX[f"{f}_mp"]]
        nxt = joints[JOINT_INDEX[chain(f)[2]]]
        b = nxt - mp
        out[:, k] = (points - mp) @ b / b.dot(b)
    return out


def finger_radius(joints: np.ndarray) -> float:
    """Half the mean spacing of neighbouring finger MPs: the funnel radius at a finger base."""
    mps = joints[[JOINT_INDEX[f"{f}_mp"] for f in FINGERS[1:]]]
    return 0.5 * float(np.mean(np.linalg.norm(np.diff(mps, axis=0), axis=1)))


def fingerness(points: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """(N,) 0 on the palm, rising to 1 past a finger's base (``RAMP_START`` to ``RAMP_END``)
    within 1.5 finger radii of its axis (fading out by 2.5): where the funnel narrows to the
    finger."""
    r = axis_distances(points, joints)
    x = finger_coordinates(points, joints)
    rho = finger_radius(joints)
    near = smoothstep((2.5 * rho - r) / rho)
    # squared: the exponent stays low across the webs between fingers (which reach about
    # half-way along the proximal phalanges) and reaches FINGER_POWER only past them
    along = smoothstep((x - RAMP_START) / (RAMP_END - RAMP_START)) ** 2
    return np.max(near * along, axis=1)


def funnel_weights(points: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """(N, 5) funnel weights, rows summing to 1 (section 2.4)."""
    r = axis_distances(points, joints)
    power = PALM_POWER + (FINGER_POWER - PALM_POWER) * fingerness(points, joints)
    logw = -power[:, None] * np.log(r + 0.05 * finger_radius(joints))
    w = np.exp(logw - logw.max(axis=1, keepdims=True))
    return snap(w)


def skin_weights(points: np.ndarray, joints: np.ndarray, skin_indices: np.ndarray,
                 skin_weights_: np.ndarray) -> np.ndarray:
    """(N, 5) sweep weights from joint skin weights: per-digit sums, the wrist's share spread
    by the funnel weights, and blended into the funnel weights where the funnel has narrowed
    to a finger (so a finger's vertices weigh 1 on its sweep, as the paper requires, even
    when the input's skinning leaks onto a neighbour finger)."""
    funnel = funnel_weights(points, joints)
    n = len(funnel)
    per_joint = np.zeros((n, JOINT_INDEX["little_tip"] + 1))
    np.add.at(per_joint, (np.repeat(np.arange(n), skin_indices.shape[1]),
                          skin_indices.reshape(-1)), skin_weights_.reshape(-1))
    w = np.stack([per_joint[:, [JOINT_INDEX[j] for j in chain(f)]].sum(axis=1)
                  for f in FINGERS], axis=1)
    w += per_joint[:, [JOINT_INDEX["wrist"]]] * funnel
    w = w / w.sum(axis=1, keepdims=True)
    phi = fingerness(points, joints)[:, None]
    return snap((1.0 - phi) * w + phi * funnel)


def snap(w: np.ndarray) -> np.ndarray:
    """Normalize rows, zero weights below :data:`SNAP`, normalize again."""
    w = w / w.sum(axis=1, keepdims=True)
    w = np.where(w < SNAP, 0.0, w)
    return w / w.sum(axis=1, keepdims=True)


def joint_skin_weights(rig, influences: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Joint skin weights (N, K) derived from a rig's sweep weights, for skinning a mesh that
    came without any (the ``lbs``/``dqs`` baselines, UsdSkel's own bake in the benchmarks):
    each sweep's weight goes to the joint that moves the key nearest the vertex's t on that
    sweep (the forearm key: the wrist); the ``influences`` largest are kept and normalized.
    -> indices (N, K) int32 into ``rig.joint_names``, weights (N, K) float32."""
    joints = np.zeros((rig.n_points, len(rig.sweeps)), dtype=np.int32)
    for k, keys in enumerate(rig.sweeps):
        nearest = np.abs(rig.bind_t[:, k, None] - keys.params[None]).argmin(axis=1)
        joints[:, k] = np.maximum(keys.joints[nearest], 0)
    dense = np.zeros((rig.n_points, len(rig.joint_names)))
    np.add.at(dense, (np.arange(rig.n_points)[:, None], joints), rig.weights)
    order = np.argsort(-dense, axis=1, kind="stable")[:, :influences]
    w = np.take_along_axis(dense, order, axis=1)
    return order.astype(np.int32), (w / w.sum(axis=1, keepdims=True)).astype(np.float32)
