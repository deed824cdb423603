"""The ``volume`` stage: each fold region keeps its rest volume (beyond the paper).

Rigid cross-sections swung through a bend overlap on the inside of the bend, and the
self-intersection rule flattens that overlap onto the joint plane: a bent finger loses volume
at its joints (Hyun et al. 2005 keep a limb's volume constant with a volume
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

Steps 1 to 3 and the moves are the kernel :mod:`usdhand.geometry.kernels.volume_level`.

The joints at one place along the digits (all MPs; all PIPs and the thumb's IP; all DIPs)
are solved together in one vectorized pass, the three places one after another (a region
overlaps its neighbours along the phalanx).
"""
from __future__ import annotations

import numpy as np

from usdhand.deformers.joints import FoldJoints
from usdhand.deformers.sweep_stage import SweepBlend
from usdhand.errors import UsdhandError
from usdhand.geometry.kernels.volume_level import Level, LevelBatch, widen
from usdhand.geometry.mesh import vertex_face_matrix
from usdhand.stages.base import Deformer, FrameBatch, frames_last

SCALE_LIMITS = (-0.25, 0.6)
"""Bounds of beta: a fold region's cross-sections shrink by at most 25% or widen by 60%."""
LATERAL = 0.5
"""The lateral widening's share against the palmar one: fingers touch their neighbours
sideways in a fist, so widening them sideways adds contact (measured: half as much lateral
widening keeps the fist within 1% of the rest volume with 15 mm less finger contact)."""
PALMAR_RAMP = 0.25
"""The palmar widening h(r_x) = r_x smoothstep(r_x / (PALMAR_RAMP radius)) (0 on the back)."""


def _level(joints: list, gates: list[np.ndarray], triangles: np.ndarray, incidence,
           rest: np.ndarray, ids: list[int]) -> Level:
    """Fold regions solved together (the joints at one place along the digits: all MPs, all
    PIPs and the thumb IP, all DIPs): each (joint, vertex) pair and triangle tagged with its
    joint, for :func:`usdhand.geometry.kernels.volume_level.widen`."""
    pv, pj, pg, pr, corners, tj, tw, rest_volume = [], [], [], [], [], [], [], []
    offset = 0
    for j, (joint, gate) in enumerate(zip(joints, gates)):
        # the triangles touching the region (``incidence``: vertices x triangles)
        tris = triangles[np.unique(incidence[np.flatnonzero(gate > 0)].indices)]
        used = np.zeros(len(rest), dtype=bool)  # the region's vertices, in vertex order
        used[tris] = True
        verts = np.flatnonzero(used)
        local = (np.cumsum(used) - 1)[tris]
        pv.append(verts)
        pj.append(np.full(len(verts), j))
        pg.append(gate[verts])
        pr.append(np.full(len(verts), PALMAR_RAMP * joint.radius))
        corners.append(local + offset)
        tj.append(np.full(len(tris), j))
        tw.append(gate[tris].mean(axis=1))
        a, b, c = (rest[tris[:, k]] - joint.center for k in range(3))
        rest_volume.append(tw[-1] @ np.einsum("ti,ti->t", a, np.cross(b, c)))  # 6 V
        offset += len(verts)
    vertex, joint_of = np.concatenate(pv), np.concatenate(pj)
    return Level(ids=np.array(ids), vertex=vertex, joint=joint_of, gate=np.concatenate(pg),
                 ramp=np.concatenate(pr), corners=np.concatenate(corners).T,
                 tri_joint=np.concatenate(tj), tri_weight=np.concatenate(tw),
                 rest_terms=np.array(rest_volume)[:, None], moved=np.unique(vertex),
                 bounds=np.searchsorted(joint_of, np.arange(len(ids) + 1)), lateral=LATERAL,
                 limits=SCALE_LIMITS, typed={})


class VolumeDeformer(Deformer):
    """Volume-keeping widening of the fold regions (beyond the paper; Hyun et al. 2005)."""

    name = "volume"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        if rig.triangles is None:
            raise UsdhandError("the volume stage needs the mesh's faces; this rig has none")
        self.joints = FoldJoints(rig)
        gates = [j.gate(rig) for j in self.joints.joints]
        incidence = vertex_face_matrix(rig.triangles, rig.n_points)
        self.levels = []
        for level in sorted({j.level for j in self.joints.joints}):
            ids = [i for i, j in enumerate(self.joints.joints) if j.level == level]
            self.levels.append(_level([self.joints.joints[i] for i in ids],
                                      [gates[i] for i in ids], rig.triangles, incidence,
                                      rig.rest_points, ids))
        self.moved = np.unique(np.concatenate([lv.vertex for lv in self.levels]))
        slot = np.full(rig.n_points, -1)
        slot[self.moved] = np.arange(len(self.moved))
        self.axis_rows = [slot[lv.vertex] for lv in self.levels]  # each pair's axis point
        self.axis = SweepBlend(rig.sweeps, rig.parents, rig.bind_t[self.moved], None,
                               rig.weights[self.moved], dtype=np.float32)

    def deform(self, batch: FrameBatch) -> np.ndarray:
        out = frames_last(batch.points, reuse=True)
        origins, frames = self.joints.posed(batch)
        axis = np.ascontiguousarray(
            self.axis(batch.rotations, batch.translations, batch).transpose(1, 2, 0))
        for level, rows in zip(self.levels, self.axis_rows):
            widen(LevelBatch(out, axis, rows, origins, frames), level)
        return out.transpose(2, 0, 1)
