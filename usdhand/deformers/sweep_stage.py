"""The ``sweep`` stage: eq. (1) on every bound sweep, blended by the sweep weights (2.4).

V' = sum_k w_k S'_k(t_k, theta_k, d_k). Everything fixed at bind time is folded into one
sparse operator: each sweep's rest-to-posed motion is evaluated per frame at a fixed grid of
curve parameters (:class:`~usdhand.geometry.sweep.SweepSamples`, a few hundred rigid motions
per frame), and every bound point is a fixed combination of those motions (its sweep weights
times hat functions in t), so a batch of frames is one sparse-dense matrix product.
:meth:`SweepBlend.exact` evaluates eq. (1) directly, as the reference the tests hold it to.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from usdhand.geometry.bspline import interpolating_spline
from usdhand.geometry.kernels.sparse_dense import sparse_dense
from usdhand.geometry.sweep import (
    BoundSweep,
    SweepSamples,
    hat_weights,
    key_pair_rotations,
    orientation_segments,
    rotated_offsets,
)
from usdhand.rig.keys import SweepKeys
from usdhand.rig.pose import concatenated_keys, pose_keys
from usdhand.stages.base import Deformer, FrameBatch

SAMPLES_PER_SEGMENT = 8
"""Orientation/position samples per key segment. The hat interpolation between them is exact
at rest; at a full fist it departs from exact eq. (1) by at most 4.2e-4 of the hand length
(0.08 mm on the 18 cm sample hand), falling 4x per doubling of the samples (held by
``tests/test_speed_paths.py``; figures in docs/performance.md)."""


PAIR_BLOCK = 8192
"""(point, sweep) pairs whose operator entries are computed together: the temporaries stay
small enough to be reused by the allocator (fresh large arrays cost page faults, measured
about half of the construction time with 100,000 pairs in one block)."""


def posed_sweep_keys(sweeps, parents: np.ndarray, rotations: np.ndarray,
                     translations: np.ndarray, batch: FrameBatch | None = None,
                     keys: SweepKeys | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every sweep's keys posed, concatenated in order: positions (F, K, 3), frames
    (F, K, 3, 3) (:func:`pose_keys` of ``keys``, by default :func:`concatenated_keys` of the
    sweeps). With a ``batch``, computed once per batch for every stage that needs them (the
    sweep blends and the fold joints, :meth:`FrameBatch.once`)."""
    def compute() -> tuple[np.ndarray, np.ndarray]:
        cat = keys if keys is not None else concatenated_keys(sweeps)
        return pose_keys(cat, parents, rotations, translations)

    if batch is None:
        return compute()
    return batch.once(("posed sweep keys", tuple(map(id, sweeps))), compute)


class SweepBlend:
    """Weighted sweep reconstruction of any set of bound points (mesh vertices, or the palm's
    fixed interpolation points): built once from bindings, then evaluated per batch of poses.

    ``bind_t`` (M, S), ``bind_tdh`` (M, S, 3) and ``weights`` (M, S) over the S sweeps; only
    pairs with a non-zero weight are evaluated. ``dtype`` is the arithmetic of the per-frame
    product (float32 halves its memory traffic; the rest pose stays exact to ~1e-7 relative).
    ``bind_tdh`` None blends the points on the sweeps' axes instead: T(u) interpolated between
    the samples (the position curves' chords), 2 operator entries per pair instead of 8.
    """

    def __init__(self, sweeps, parents: np.ndarray, bind_t: np.ndarray,
                 bind_tdh: np.ndarray | None,
                 weights: np.ndarray, per_segment: int = SAMPLES_PER_SEGMENT,
                 dtype=np.float64) -> None:
        self.sweeps = list(sweeps)
        self.parents = parents
        self.n_points = len(bind_t)
        self.dtype = np.dtype(dtype)
        self._bindings = (bind_t, bind_tdh, weights)
        self._exact_parts = None
        self.keys = concatenated_keys(self.sweeps)
        self.grid = SweepSamples.build([(k.params, k.positions, k.frames) for k in self.sweeps],
                                       per_segment)
        self.n_samples = len(self.grid)
        self.operator = self._operator(bind_t, bind_tdh, weights)
        self.block = 8 if bind_tdh is not None else 1  # the operator's entries per pair
        # what the motions depend on besides the pose: blends of the same sweeps share them
        self.motions_key = ("sweep motions", tuple(map(id, self.sweeps)), per_segment,
                            self.dtype.str)

    def _operator(self, bind_t: np.ndarray, bind_tdh: np.ndarray | None, weights: np.ndarray
                  ) -> sp.csr_matrix:
        """The blend operator (M, 4 Q): 8 entries per (point, sweep) pair with a non-zero
        weight, two hat nodes x (the offset l_u times R(u)'s 3 columns, T(u)), weighted;
        without ``bind_tdh``, 2: the hat nodes' T(u), weighted.

        The pairs are taken in row-major order (by point, then by sweep: the CSR order);
        what depends on the sweep's curve (T(t), the key segment, the hat nodes) is found
        sweep by sweep, the rest :data:`PAIR_BLOCK` pairs at a time, straight into the CSR
        arrays."""
        bound = weights > 0
        flat = np.flatnonzero(bound)  # row-major
        sweep_of = flat % bound.shape[1]
        t = np.take(bind_t.reshape(-1), flat)
        curve = np.empty((len(flat), 3))
        seg, node = np.empty(len(flat), np.int64), np.empty(len(flat), np.int64)
        frac, lam = np.empty(len(flat)), np.empty(len(flat))
        rotations, first_pair = [], 0
        for k, keys in enumerate(self.sweeps):
            at = np.nonzero(sweep_of == k)[0]
            tk = t[at]
            j, lam[at] = hat_weights(self.grid.samples[k], tk)
            node[at] = j + self.grid.sample_start[k]
            if bind_tdh is None:
                continue
            curve[at] = interpolating_spline(keys.params, keys.positions)(tk)
            sk, frac[at] = orientation_segments(keys.params, tk)
            seg[at] = sk + first_pair
            rotations.append(key_pair_rotations(keys.frames))
            first_pair += len(keys.params) - 1
        w = np.take(weights.reshape(-1), flat)
        indptr = np.zeros(self.n_points + 1, dtype=np.int64)
        if bind_tdh is None:  # on the sweep axes: the hat nodes' T(u) only
            data = np.stack([w * (1.0 - lam), w * lam], axis=1).astype(self.dtype)
            cols = (4 * node + 3).astype(np.int32)[:, None] + np.array([0, 4], np.int32)
            np.cumsum(2 * bound.sum(axis=1), out=indptr[1:])
            return sp.csr_matrix((data.reshape(-1), cols.reshape(-1), indptr),
                                 shape=(self.n_points, 4 * self.n_samples))
        tdh = np.take(bind_tdh.reshape(-1, 3), flat, axis=0)
        left, axis, angle = (np.concatenate(x) for x in zip(*rotations))
        data = np.empty((len(flat), 8), dtype=self.dtype)
        for start in range(0, len(flat), PAIR_BLOCK):
            b = slice(start, start + PAIR_BLOCK)
            rest = rotated_offsets(left, axis, angle, seg[b], frac[b], tdh[b]) + curve[b]
            for first, q, h in ((0, node[b], 1.0 - lam[b]), (4, node[b] + 1, lam[b])):
                wh = w[b] * h
                data[b, first:first + 3] = wh[:, None] * self.grid.offsets(q, rest)
                data[b, first + 3] = wh
        cols = (4 * node).astype(np.int32)[:, None] + np.arange(8, dtype=np.int32)  # q, q + 1
        np.cumsum(8 * bound.sum(axis=1), out=indptr[1:])
        return sp.csr_matrix((data.reshape(-1), cols.reshape(-1), indptr),
                             shape=(self.n_points, 4 * self.n_samples))

    def motions(self, rotations: np.ndarray, translations: np.ndarray,
                batch: FrameBatch | None = None) -> np.ndarray:
        """The sampled sweep frames and points, stacked for the operator: (4 Q, 3, F)."""
        pos, key_frames = posed_sweep_keys(self.sweeps, self.parents, rotations, translations,
                                           batch, self.keys)
        x = self.grid.motions(pos, key_frames, self.dtype)
        return x.reshape(4 * self.n_samples, 3, len(rotations))

    def __call__(self, rotations: np.ndarray, translations: np.ndarray,
                 batch: FrameBatch | None = None) -> np.ndarray:
        """Posed points (F, M, 3) for joint rotations (F, J, 3, 3) and translations (F, J, 3)
        (those of ``batch``, when given: then the motions are computed once per batch for
        every blend of the same sweeps, :meth:`FrameBatch.once`).

        The result is a transposed view of a C-contiguous (M, 3, F) array (frames innermost,
        the layout the product yields); ``np.ascontiguousarray(out.transpose(1, 2, 0))``
        recovers it without a copy.
        """
        frames = len(rotations)
        if batch is None:
            x = self.motions(rotations, translations)
        else:
            x = batch.once(self.motions_key,
                           lambda: self.motions(rotations, translations, batch))
        x = x.reshape(4 * self.n_samples, 3 * frames)
        y = sparse_dense(self.operator, x, block=self.block)
        return y.reshape(self.n_points, 3, frames).transpose(2, 0, 1)

    def exact(self, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
        """Eq. (1) evaluated directly at every bound t in float64 (the reference)."""
        bind_t, bind_tdh, weights = self._bindings
        if self._exact_parts is None:
            self._exact_parts = []
            for k, keys in enumerate(self.sweeps):
                idx = np.nonzero(weights[:, k] > 0)[0]
                bound = BoundSweep.build(keys.params, bind_t[idx, k], bind_tdh[idx, k])
                self._exact_parts.append((keys, idx, weights[idx, k][None, :, None], bound))
        out = np.zeros((len(rotations), self.n_points, 3))
        for keys, idx, w, bound in self._exact_parts:
            pos, frames = pose_keys(keys, self.parents, rotations, translations)
            out[:, idx] += w * bound.reconstruct(pos, frames)
        return out


class SweepDeformer(Deformer):
    """Sweep-based skin deformation (paper section 2), in float32."""

    name = "sweep"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        self.blend = SweepBlend(rig.sweeps, rig.parents, rig.bind_t, rig.bind_tdh, rig.weights,
                                dtype=np.float32)

    def deform(self, batch: FrameBatch) -> np.ndarray:
        return self.blend(batch.rotations, batch.translations, batch)
