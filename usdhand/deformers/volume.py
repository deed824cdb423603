"""The ``volume`` stage: each fold region keeps its rest volume (beyond the paper).

Rigid cross-sections swung through a bend overlap on the inside of the bend, and the
self-intersection rule flattens that overlap onto the joint plane: a bent finger loses volume
at its joints (sweep-lessons 5; Hyun et al. 2005 keep a limb's volume constant with a volume
integral of its sweep). Per frame and per fold joint (:mod:`usdhand.deformers.joints`):

1. the region's volume is measured as the gate-weighted sum of the cones from the posed joint
   centre to the region's triangles, V = sum_t g_t det(a - c, b - c, d - c) / 6. Both bones
   move rigidly about the joint centre, so V changes only where the skin deforms (overlap,
   flattening, stretch), and it is the figure the rest pose fixes;
2. the region's cross-sections are widened in the joint plane: each vertex moves by
   beta g (l r_y y + h(r_x) x), r the offset from its sweep axis, x and y the joint frame's
   palmar and lateral axes (both in the joint plane, so the self-intersection rule's depths
   do not change), l = :data:`LATERAL`, h keeping only the palmar side so the back of the
   hand and the knuckles do not swell;
3. beta is the root of the cubic V(beta) = V_rest (each vertex is affine in beta, so the cone
   volumes are cubic in it), found by a few Newton steps per frame and bounded by
   :data:`SCALE_LIMITS`.

Joints are solved one after another (neighbouring regions overlap along a phalanx).
"""
from __future__ import annotations

import numpy as np

from usdhand.deformers.base import Deformer, FrameBatch, frames_last
from usdhand.deformers.joints import FoldJoints
from usdhand.deformers.sweep import SweepBlend
from usdhand.geometry.falloff import smoothstep

SCALE_LIMITS = (-0.25, 0.6)
"""Bounds of beta: a fold region's cross-sections shrink by at most 25% or widen by 60%."""
LATERAL = 0.5
"""The lateral widening's share against the palmar one: fingers touch their neighbours
sideways in a fist, so widening them sideways adds contact (measured: half as much lateral
widening keeps the fist within 1% of the rest volume with 15 mm less finger contact)."""
PALMAR_RAMP = 0.25
"""The palmar widening h(r_x) = r_x smoothstep(r_x / (PALMAR_RAMP radius)) (0 on the back)."""
NEWTON_STEPS = 6


def cone_volume_terms(p: np.ndarray, y: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Coefficients (4, F) of 6 V(beta) = sum_t w_t det(p_t + beta y_t) over triangles,
    for corner offsets ``p`` and moves ``y`` shaped (3 corners, T, 3, F)."""
    def det(a, b, c):
        return np.einsum("t,tif,tif->f", weights, a, np.cross(b, c, axis=1))

    a, b, c = p
    da, db, dc = y
    return np.stack([det(a, b, c),
                     det(da, b, c) + det(a, db, c) + det(a, b, dc),
                     det(da, db, c) + det(da, b, dc) + det(a, db, dc),
                     det(da, db, dc)])


def solve_cubic(coef: np.ndarray, target: float, bounds: tuple[float, float]) -> np.ndarray:
    """beta (F,) with coef[0] + coef[1] beta + coef[2] beta^2 + coef[3] beta^3 = target,
    by Newton steps from 0, kept within ``bounds``."""
    beta = np.zeros(coef.shape[1])
    for _ in range(NEWTON_STEPS):
        f = coef[0] + beta * (coef[1] + beta * (coef[2] + beta * coef[3])) - target
        df = coef[1] + beta * (2 * coef[2] + 3 * beta * coef[3])
        step = np.divide(f, df, out=np.zeros_like(f), where=np.abs(df) > 1e-30)
        beta = np.clip(beta - step, *bounds)
    return beta


class _Region:
    """One fold joint's region: its vertices, triangles and rest volume."""

    def __init__(self, gate: np.ndarray, triangles: np.ndarray, rest: np.ndarray,
                 center: np.ndarray) -> None:
        touched = np.any(gate[triangles] > 0, axis=1)
        tris = triangles[touched]
        self.vertices, local = np.unique(tris, return_inverse=True)
        self.corners = local.reshape(-1, 3).T  # (3, T) into self.vertices
        self.gate = gate[self.vertices]
        self.tri_weight = gate[tris].mean(axis=1)
        p = (rest[tris] - center).transpose(1, 0, 2)[..., None]  # (3, T, 3, 1)
        self.rest_volume = float(cone_volume_terms(p, np.zeros_like(p), self.tri_weight)[0, 0]
                                 / 6.0)


class VolumeDeformer(Deformer):
    """Volume-keeping widening of the fold regions (beyond the paper; Hyun et al. 2005)."""

    name = "volume"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        if rig.triangles is None:
            raise ValueError("the volume stage needs the mesh's faces; this rig has none")
        self.joints = FoldJoints(rig)
        self.regions = [_Region(j.gate(rig), rig.triangles, rig.rest_points, j.center)
                        for j in self.joints.joints]
        self.moved = np.unique(np.concatenate([r.vertices for r in self.regions]))
        self.slot = np.full(rig.n_points, -1)
        self.slot[self.moved] = np.arange(len(self.moved))
        zeros = np.zeros((len(self.moved),) + rig.bind_tdh.shape[1:])
        self.axis = SweepBlend(rig.sweeps, rig.parents, rig.bind_t[self.moved], zeros,
                               rig.weights[self.moved], dtype=np.float32)

    def deform(self, batch: FrameBatch) -> np.ndarray:
        out = frames_last(batch.points, reuse=True)
        origins, frames = self.joints.posed(batch)
        axis = self.axis(batch.rotations, batch.translations).transpose(1, 2, 0)
        for joint, region, c, f in zip(self.joints.joints, self.regions, origins, frames):
            if region.rest_volume <= 0:
                continue
            v = region.vertices
            r = out[v] - axis[self.slot[v]]  # offsets from the sweep axis (m, 3, F)
            x, y = f[:, 0], f[:, 1]  # (3, F)
            rx = np.einsum("mif,if->mf", r, x)
            ry = np.einsum("mif,if->mf", r, y)
            palmar = rx * smoothstep(rx / (PALMAR_RAMP * joint.radius))
            move = region.gate[:, None, None] * (LATERAL * ry[:, None] * y + palmar[:, None] * x)
            p = out[v][region.corners] - c  # (3, T, 3, F)
            coef = cone_volume_terms(p.astype(np.float64), move[region.corners],
                                     region.tri_weight)
            beta = solve_cubic(coef, 6.0 * region.rest_volume, SCALE_LIMITS)
            out[v] += (beta.astype(out.dtype) * move).astype(out.dtype)
        return out.transpose(2, 0, 1)
