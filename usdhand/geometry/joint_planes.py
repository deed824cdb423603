"""Self-intersection at a bent joint: the joint plane rule of paper section 2.5 (Fig. 9).

At a joint with curve parameter t_j the sweep's cross-section plane separates the two bones
(with the joint key at half the joint's rotation it is the joint's bisector plane). A vertex
bound at t < t_j belongs on its proximal side and one bound at t > t_j on its distal side; a
vertex found on the wrong side has folded through the bend and is put back onto the plane.

Done literally, that projection has two faults this module removes:

* it applies everywhere: a curled fingertip (t > t_MP) lies on the proximal side of the MP
  plane in a fist and would be flattened. Each (vertex, joint) pair carries a *gate* in [0, 1]:
  1 near the joint, falling smoothly to 0 toward the neighbouring joints (in t) and away from
  the joint (at rest, in space), so the rule never switches on or off abruptly;
* it has a kink where the projection starts, and piles every folded vertex onto one flat
  wall. Instead the signed depth u of a vertex past the plane (u > 0: wrong side) is mapped
  by the monotone, C1 function :func:`~usdhand.geometry.kernels.fold_rule.fold_clamp`, which leaves
  u <= -eps alone and takes everything above it asymptotically to the plane (never past it).
  Monotone in u means the order of vertices along the plane normal is kept: a band of folded
  skin stays a band and no triangle turns over. A vertex that lies within the band (or past
  the plane) already at rest gets its rest depth as allowance, so the rule changes nothing at
  rest.

Everything here is pure numpy on frames-last arrays (N, 3, F), the deformer's layout.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from usdhand.geometry.falloff import smoothstep
from usdhand.geometry.kernels import fold_rule

GATE_RADIUS = (1.5, 2.5)
"""The spatial gate is 1 within 1.5 joint radii of the joint (at rest) and 0 beyond 2.5."""
GATE_SPAN = 0.5
"""The parametric gate rises from 0 at a neighbouring joint's t to 1 this fraction of the way
to t_j (so it never reaches the neighbouring joint's own fold)."""
BAND = 0.05
"""The blend band eps as a fraction of the joint radius."""


def joint_gate(rest: np.ndarray, t: np.ndarray, weight: np.ndarray, t_joint: float,
               t_prev: float, t_next: float, center: np.ndarray, radius: float) -> np.ndarray:
    """How much each vertex (N,) belongs to one joint's fold region, in [0, 1].

    ``rest`` (N, 3) rest points, ``t`` (N,) their parameters on the joint's sweep and
    ``weight`` (N,) their weights on it; the joint sits at ``t_joint`` between its neighbours
    ``t_prev`` < ``t_joint`` < ``t_next``, at rest position ``center``, with skin of
    cross-section ``radius``. The gate is the weight times a spatial fall-off
    (:data:`GATE_RADIUS`) times a parametric one (:data:`GATE_SPAN`)."""
    # the gate is exactly 0 where the weight or the parametric fall-off is (t outside
    # (t_prev, t_next)): the rest is evaluated only at the other vertices (a few per joint)
    live = np.nonzero((weight > 0) & (t > t_prev) & (t < t_next))[0]
    tl = t[live]
    span = np.where(tl < t_joint, (tl - t_prev) / (t_joint - t_prev),
                    (t_next - tl) / (t_next - t_joint))
    near = 1.0 - smoothstep((np.linalg.norm(rest[live] - center, axis=1)
                             - GATE_RADIUS[0] * radius)
                            / ((GATE_RADIUS[1] - GATE_RADIUS[0]) * radius))
    gate = np.zeros(len(t))
    gate[live] = weight[live] * near * smoothstep(span / GATE_SPAN)
    return gate


def joint_pairs(rest: np.ndarray, t: np.ndarray, weight: np.ndarray, t_joint: float,
                t_prev: float, t_next: float, center: np.ndarray, normal: np.ndarray,
                radius: float) -> tuple[np.ndarray, ...]:
    """The pairs one joint plane tests: vertices, sides, gates, bands and allowances
    (arguments as for :func:`joint_gate`; the rest plane passes through ``center`` with unit
    distal ``normal``). Only vertices with a non-zero gate are returned."""
    gate = joint_gate(rest, t, weight, t_joint, t_prev, t_next, center, radius)
    keep = np.nonzero(gate > 0)[0]
    side = np.where(t[keep] < t_joint, -1.0, 1.0)
    eps = np.full(len(keep), BAND * radius)
    rest_depth = -side * ((rest[keep] - center) @ normal)
    return keep, side, gate[keep], eps, np.maximum(rest_depth + eps, 0.0)


@dataclass
class JointPlanes:
    """Fixed (vertex, joint plane) pairs of a mesh, built once at rig load.

    ``vertex`` (P,) the mesh vertex of each pair, ``plane`` (P,) which of the J planes it tests,
    ``side`` (P,) +1 when the vertex belongs on the plane's distal side (t > t_j), -1 on its
    proximal side; ``gate`` (P,) how much of the rule applies (its sweep weight times the
    spatial and parametric fall-offs); ``eps`` (P,) the blend band and ``allow`` (P,) the
    depth past the plane a vertex keeps (non-zero only where it lies within the band or past
    the plane at rest), both in mesh units.
    """

    vertex: np.ndarray
    plane: np.ndarray
    side: np.ndarray
    gate: np.ndarray
    eps: np.ndarray
    allow: np.ndarray

    def __post_init__(self) -> None:
        # pairs -> the vertices they move, so summing the pairs' moves is one sparse product
        self.moved, row = np.unique(self.vertex, return_inverse=True)
        self._scatter = sp.csr_matrix(
            (np.ones(len(self.vertex)), (row, np.arange(len(self.vertex)))),
            shape=(len(self.moved), len(self.vertex)))
        self._typed: dict = {}

    @classmethod
    def concatenate(cls, parts: list[tuple[np.ndarray, ...]]) -> JointPlanes:
        """Pairs of several planes: ``parts[j]`` = :func:`joint_pairs` of plane j."""
        plane = [np.full(len(p[0]), j) for j, p in enumerate(parts)]
        cat = [np.concatenate([p[i] for p in parts]) if parts else np.zeros(0)
               for i in range(5)]
        return cls(cat[0].astype(np.int64), np.concatenate(plane).astype(np.int64)
                   if parts else np.zeros(0, np.int64), *cat[1:])

    def pairs(self, dtype) -> fold_rule.FoldPairs:
        """The pairs in ``dtype`` (cached), as the fold rule reads them."""
        if dtype not in self._typed:
            self._typed[dtype] = fold_rule.FoldPairs(
                self.vertex, self.plane, self.moved, self._scatter.astype(dtype), *(
                    a[:, None].astype(dtype) for a in (self.side, self.eps, self.gate, self.allow)))
        return self._typed[dtype]

    def depths(self, points: np.ndarray, origins: np.ndarray, normals: np.ndarray
               ) -> np.ndarray:
        """Signed depth u (P, F) of every pair past its plane (> 0: on the wrong side), for
        frames-last ``points`` (N, 3, F) and planes through ``origins`` (J, 3, F) with unit
        distal ``normals`` (J, 3, F)."""
        return fold_rule.depths(points, origins, normals, self.pairs(points.dtype))

    def apply(self, points: np.ndarray, origins: np.ndarray, normals: np.ndarray) -> None:
        """Apply the fold rule (:mod:`usdhand.geometry.kernels.fold_rule`) to frames-last ``points``
        (N, 3, F) in place (arguments as for :meth:`depths`)."""
        if len(self.vertex):
            fold_rule.fold(points, origins, normals, self.pairs(points.dtype))
