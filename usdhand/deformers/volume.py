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

The joints at one place along the digits (all MPs; all PIPs and the thumb's IP; all DIPs)
are solved together in one vectorized pass, the three places one after another (a region
overlaps its neighbours along the phalanx).
"""
from __future__ import annotations

import numpy as np

from usdhand.deformers.joints import FoldJoints
from usdhand.deformers.sweep_stage import SweepBlend
from usdhand.errors import UserError
from usdhand.geometry import kernels
from usdhand.geometry.falloff import smoothstep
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
NEWTON_STEPS = 6
EDGE_BLOCK = 8192
"""Edges per block of the numpy cone sums (bounded temporaries at any mesh size)."""


def _cross(b, c) -> tuple:
    """Cross products of vectors given as their three component arrays."""
    return (b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2], b[0] * c[1] - b[1] * c[0])


def _dot(a, b) -> np.ndarray:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def solve_cubic(coef: np.ndarray, target: np.ndarray, bounds: tuple[float, float]
                ) -> np.ndarray:
    """beta with coef[0] + coef[1] beta + coef[2] beta^2 + coef[3] beta^3 = target (each
    coefficient and the target broadcast to beta's shape), by Newton steps from 0, kept
    within ``bounds``."""
    beta = np.zeros(coef.shape[1:])
    for _ in range(NEWTON_STEPS):
        f = coef[0] + beta * (coef[1] + beta * (coef[2] + beta * coef[3])) - target
        df = coef[1] + beta * (2 * coef[2] + 3 * beta * coef[3])
        step = np.divide(f, df, out=np.zeros_like(f), where=np.abs(df) > 1e-30)
        beta = np.clip(beta - step, *bounds)
    return beta


class _Level:
    """Fold regions solved together (the joints at one place along the digits: all MPs, all
    PIPs and the thumb IP, all DIPs); each (joint, vertex) pair and triangle is tagged with
    its joint, and per-joint sums are sparse products."""

    def __init__(self, joints: list, gates: list[np.ndarray], triangles: np.ndarray,
                 incidence, rest: np.ndarray, ids: list[int]) -> None:
        self.ids = np.array(ids)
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
        self.vertex, self.joint = np.concatenate(pv), np.concatenate(pj)
        self.gate, self.ramp = np.concatenate(pg), np.concatenate(pr)
        self.corners = np.concatenate(corners).T  # (3, T) into the pairs
        self.tri_joint, self.tri_weight = np.concatenate(tj), np.concatenate(tw)
        self.rest_terms = np.array(rest_volume)[:, None]  # 6 V_rest per joint
        self.moved = np.unique(self.vertex)
        self.bounds = np.searchsorted(self.joint, np.arange(len(self.ids) + 1))
        """Each joint's pairs: ``bounds[j]:bounds[j + 1]`` (pairs come joint by joint)."""
        self._typed: dict = {}

    def typed(self, dtype, numpy: bool = False) -> tuple:
        """The per-frame constants in the batch's dtype (cached): for the compiled kernel
        the gates, ramps, triangle corners and weights; with ``numpy``, the numpy path's
        per-vertex scatter (sparse), the gate and ramp columns and :meth:`_edges`."""
        key = (np.dtype(dtype), numpy)
        if key not in self._typed:
            if numpy:
                import scipy.sparse as sp

                n_pairs = len(self.vertex)
                row = np.searchsorted(self.moved, self.vertex)
                scatter = sp.csr_matrix((np.ones(n_pairs), (row, np.arange(n_pairs))),
                                        shape=(len(self.moved), n_pairs))
                self._typed[key] = (scatter.astype(dtype), self.gate[:, None].astype(dtype),
                                    self.ramp[:, None].astype(dtype), *self._edges(dtype))
            else:
                self._typed[key] = (self.gate.astype(dtype), self.ramp.astype(dtype),
                                    np.ascontiguousarray(self.corners.T),
                                    self.tri_weight.astype(dtype))
        return self._typed[key]

    def apply(self, out: np.ndarray, axis: np.ndarray, axis_row: np.ndarray,
              origins: np.ndarray, frames: np.ndarray) -> None:
        """Widen this level's regions of frames-last ``out`` (N, 3, F) in place, for the
        posed sweep axis points ``axis[axis_row]`` (Q, 3, F) of the pairs and the joints'
        posed ``origins`` (J, 3, F) and ``frames`` (J, 3, 3, F)."""
        if kernels.available():
            dt = out.dtype
            gate, ramp, corners, tri_weight = self.typed(dt)
            kernels.volume_level_kernel()(
                out, axis, axis_row, self.vertex, self.joint, self.ids, origins.astype(dt),
                frames.astype(dt), gate, ramp, LATERAL, corners, self.tri_joint,
                tri_weight, self.rest_terms[:, 0], *SCALE_LIMITS, NEWTON_STEPS)
            return
        self.numpy(out, axis[axis_row], origins, frames)

    def _edges(self, dtype) -> tuple:
        """The regions' edges as pairs of pair indices (2, E), i < j; the cone sums as sparse
        (Q, E) blocks of :data:`EDGE_BLOCK` edges (entry +-w_t where pair v is the corner of
        triangle t opposite the edge, the sign the edge's orientation in t); the per-joint
        sum over the pairs (J, Q)."""
        import scipy.sparse as sp

        n_pairs, c = len(self.vertex), self.corners
        at = c.ravel()  # corner slot (k, t): the pair at corner k of t, opposite (tail, head)
        tail, head = np.roll(c, -1, axis=0).ravel(), np.roll(c, -2, axis=0).ravel()
        lo, hi = np.minimum(tail, head), np.maximum(tail, head)
        edges, edge_of = np.unique(lo.astype(np.int64) * n_pairs + hi, return_inverse=True)
        weight = np.tile(self.tri_weight, 3) * np.where(tail < head, 1.0, -1.0)
        cones = sp.csr_matrix((weight, (at, edge_of.ravel())),
                              shape=(n_pairs, len(edges))).astype(dtype).tocsc()
        blocks = [cones[:, start:start + EDGE_BLOCK].tocsr()
                  for start in range(0, len(edges), EDGE_BLOCK)]
        joints = sp.csr_matrix((np.ones(n_pairs), (self.joint, np.arange(n_pairs))),
                               shape=(len(self.ids), n_pairs)).astype(dtype)
        return np.stack([edges // n_pairs, edges % n_pairs]), blocks, joints

    def numpy(self, out: np.ndarray, axis: np.ndarray, origins: np.ndarray,
              frames: np.ndarray) -> None:
        """The numpy path of :meth:`apply`, for the pairs' axis points ``axis`` (Q, 3, F).

        The cone volumes are summed in each joint's frame (x, y, z = x cross y): the moves
        lie in the joint plane (x, y), so with corners A = (a_xy + beta m_a, a_z) the
        determinant is sum over the corners (cyclic) of a_z cross2(B_xy, C_xy), quadratic in
        beta (the cubic term is 0), and cross2 of an edge's two ends is computed once per
        edge and summed onto the opposite corners by one sparse product per block of edges
        (a triangle's three edges are shared with its neighbours)."""
        scatter, gate, ramp, ends, blocks, joint_sums = self.typed(out.dtype, numpy=True)
        dt = out.dtype
        n_pairs, n_frames = len(self.vertex), out.shape[2]
        here = out[self.vertex]  # (Q, 3, F)
        axes = frames[self.ids].astype(dt)  # the joints' frames (J, 3, 3, F): x, y columns
        centre = origins[self.ids].astype(dt)  # (J, 3, F)
        move = np.empty_like(here)
        comps = np.empty((n_pairs, 4, n_frames), dtype=dt)  # p's x and y, the move's x and y
        pz = np.empty((n_pairs, n_frames), dtype=dt)
        for j, (start, stop) in enumerate(zip(self.bounds[:-1], self.bounds[1:])):
            # the pairs of joint j (contiguous), against its axes broadcast over them
            x, y = axes[j, :, 0], axes[j, :, 1]  # (3, F)
            z = np.stack(_cross(x, y))
            h, a = here[start:stop].transpose(1, 0, 2), axis[start:stop].transpose(1, 0, 2)
            hx, hy = _dot(h, x), _dot(h, y)
            rx, ry = hx - _dot(a, x), hy - _dot(a, y)
            g = gate[start:stop]
            palmar = rx * smoothstep(rx / ramp[start:stop])
            lateral = LATERAL * ry
            move[start:stop] = g[:, :, None] * (lateral[:, None] * y + palmar[:, None] * x)
            comps[start:stop, 0] = hx - _dot(centre[j], x)
            comps[start:stop, 1] = hy - _dot(centre[j], y)
            comps[start:stop, 2] = g * palmar
            comps[start:stop, 3] = g * lateral
            pz[start:stop] = _dot(h, z) - _dot(centre[j], z)
        corner = np.zeros((n_pairs, 3 * n_frames), dtype=dt)
        for k, cones in enumerate(blocks):
            sl = slice(k * EDGE_BLOCK, k * EDGE_BLOCK + cones.shape[1])
            a, b = comps[ends[0, sl]], comps[ends[1, sl]]  # the edges' two ends
            e = np.empty((cones.shape[1], 3, n_frames), dtype=dt)
            e[:, ::2] = a[:, ::2] * b[:, 1::2] - a[:, 1::2] * b[:, ::2]  # cross2 of p; of m
            e[:, 1] = a[:, 2] * b[:, 1] - a[:, 3] * b[:, 0] + a[:, 0] * b[:, 3] - a[:, 1] * b[:, 2]
            corner += cones @ e.reshape(len(e), 3 * n_frames)
        terms = corner.reshape(n_pairs, 3, n_frames) * pz[:, None]
        coef = np.zeros((4, len(self.ids), n_frames))  # the cubic's: 0 (moves in-plane)
        coef[:3] = (joint_sums @ terms.reshape(n_pairs, -1)).reshape(
            len(self.ids), 3, n_frames).transpose(1, 0, 2)
        beta = solve_cubic(coef, self.rest_terms, SCALE_LIMITS)
        move *= beta.astype(dt)[self.joint][:, None]  # (Q, 3, F)
        summed = scatter @ move.reshape(n_pairs, 3 * n_frames)
        out[self.moved] += np.asarray(summed).reshape(len(self.moved), 3, n_frames)


class VolumeDeformer(Deformer):
    """Volume-keeping widening of the fold regions (beyond the paper; Hyun et al. 2005)."""

    name = "volume"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        if rig.triangles is None:
            raise UserError("the volume stage needs the mesh's faces; this rig has none")
        self.joints = FoldJoints(rig)
        gates = [j.gate(rig) for j in self.joints.joints]
        incidence = vertex_face_matrix(rig.triangles, rig.n_points)
        self.levels = []
        for level in sorted({j.level for j in self.joints.joints}):
            ids = [i for i, j in enumerate(self.joints.joints) if j.level == level]
            self.levels.append(_Level([self.joints.joints[i] for i in ids],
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
            level.apply(out, axis, rows, origins, frames)
        return out.transpose(2, 0, 1)
