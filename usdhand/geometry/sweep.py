"""Control sweeps: the (t, theta, d, h) binding and its reconstruction, eq. (1).

A sweep is a position curve T(t) (cubic B-spline through the keys, section 2.2) and an
orientation curve R(t) (slerp between key frames). A vertex V bound at parameter t has the
local offset l = R(t)^T (V - T(t)) = (d cos theta, d sin theta, h). The paper's eq. (1) is the
planar case h = 0; the key frames follow the bones, not the curve tangent, so we store the
along-axis residual h too and reconstruction is exact at rest:

    V = R(t) [d cos theta, d sin theta, h]^T + T(t)                  (eq. 1, with h)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from usdhand.geometry.bspline import interpolating_spline, interpolation_operator
from usdhand.geometry.kernels.posing import slerp_basis
from usdhand.geometry.kernels.sampled_rotations import sampled_rotations
from usdhand.geometry.rotations import axis_angle, rodrigues, rotvecs


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (n, 3) arrays (np.cross's arithmetic, without its
    generic-axis overhead)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def orientation_segments(params: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Key segment index and in-segment fraction of each t on the degree-1 orientation curve."""
    seg = np.clip(np.searchsorted(params, t, side="right") - 1, 0, len(params) - 2)
    s = (t - params[seg]) / (params[seg + 1] - params[seg])
    return seg, np.clip(s, 0.0, 1.0)


def orientation_at(key_frames: np.ndarray, params: np.ndarray, t: np.ndarray) -> np.ndarray:
    """R(t): slerp of the key frames (K, 3, 3) at parameters t -> (n, 3, 3)."""
    seg, s = orientation_segments(params, t)
    left, a1, a2, angle = slerp_basis(key_frames, np.arange(len(params) - 1))
    phi = angle[seg] * s
    return (left[seg] + np.sin(phi)[:, None, None] * a1[seg]
            + (1.0 - np.cos(phi))[:, None, None] * a2[seg])


def local_offsets(tdh: np.ndarray) -> np.ndarray:
    """(theta, d, h) -> cross-section offsets (d cos theta, d sin theta, h)."""
    theta, d, h = tdh[:, 0], tdh[:, 1], tdh[:, 2]
    return np.stack([d * np.cos(theta), d * np.sin(theta), h], axis=1)


@dataclass
class BoundSweep:
    """Everything about one sweep's bound points that does not change per frame.

    ``position_operator`` (n, K) maps key positions to T(t) at every bound t; ``segment`` and
    ``fraction`` place each t on the orientation curve; ``offsets`` are the local offsets.
    """

    position_operator: np.ndarray
    segment: np.ndarray
    fraction: np.ndarray
    offsets: np.ndarray

    @classmethod
    def build(cls, params: np.ndarray, t: np.ndarray, tdh: np.ndarray) -> "BoundSweep":
        seg, s = orientation_segments(params, t)
        return cls(interpolation_operator(params, t), seg, s, local_offsets(tdh))

    def reconstruct(self, key_positions: np.ndarray, key_frames: np.ndarray) -> np.ndarray:
        """Eq. (1) for a batch of posed sweeps.

        key_positions (F, K, 3) and key_frames (F, K, 3, 3) -> points (F, n, 3).
        """
        rel = rotvecs(np.swapaxes(key_frames[:, :-1], -1, -2) @ key_frames[:, 1:])
        twist = rel[:, self.segment] * self.fraction[None, :, None]
        rotated = rodrigues(twist, self.offsets[None])
        world = np.einsum("fnij,fnj->fni", key_frames[:, self.segment], rotated)
        return world + np.einsum("nk,fkc->fnc", self.position_operator, key_positions)


def key_pair_rotations(key_frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each key pair's left frame R_a (P, 3, 3), unit axis n (P, 3) and angle |w| (P,) of
    w = log(R_a^T R_b), the slerp between them (section 2.2), for key frames (K, 3, 3)."""
    left = key_frames[:-1]
    axis, angle = axis_angle(np.swapaxes(left, -1, -2) @ key_frames[1:])
    return left, axis, angle


def rotated_offsets(left: np.ndarray, axis: np.ndarray, angle: np.ndarray, seg: np.ndarray,
                    s: np.ndarray, tdh: np.ndarray) -> np.ndarray:
    """R(t) l of bindings (theta, d, h) at fractions ``s`` of key pairs ``seg``
    (:func:`key_pair_rotations`): R_a exp(phi [n]x) l with phi = s |w|, the rotation applied
    to the offset vector (Rodrigues' formula on vectors, cheaper than forming R(t))."""
    # in place where it can be: fresh large temporaries cost page faults (~40% of the time)
    phi = np.take(angle, seg)
    phi *= s
    cos = np.cos(phi)[:, None]
    n, offsets = np.take(axis, seg, axis=0), local_offsets(tdh)
    rotated = offsets * cos
    turned = _cross(n, offsets)
    turned *= np.sin(phi)[:, None]
    rotated += turned
    along = np.einsum("ni,ni->n", n, offsets)[:, None]
    along *= 1.0 - cos
    n *= along
    rotated += n
    return np.einsum("nij,nj->ni", np.take(left, seg, axis=0), rotated)


def reconstruct_rest(params: np.ndarray, key_positions: np.ndarray, key_frames: np.ndarray,
                     t: np.ndarray, tdh: np.ndarray) -> np.ndarray:
    """Eq. (1) on the rest keys: the rest point R(t) l + T(t) each (t, theta, d, h) binding
    stands for (:func:`rotated_offsets`)."""
    curve = interpolating_spline(params, key_positions)(np.asarray(t, dtype=np.float64))
    seg, s = orientation_segments(params, t)
    return rotated_offsets(*key_pair_rotations(key_frames), seg, s, tdh) + curve


def sample_params(params: np.ndarray, per_segment: int) -> np.ndarray:
    """``per_segment`` equal steps across every key segment of the curve (keys included)."""
    s = np.linspace(0.0, 1.0, per_segment + 1)[:-1]
    inner = params[:-1, None] + s[None] * np.diff(params)[:, None]
    return np.concatenate([inner.reshape(-1), params[-1:]])


def hat_weights(samples: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-linear (hat-function) interpolation at t from the sample grid: the left
    sample index j (t lies in [samples[j], samples[j + 1]]) and the weight of j + 1."""
    j = np.clip(np.searchsorted(samples, t, side="right") - 1, 0, len(samples) - 2)
    lam = (t - samples[j]) / (samples[j + 1] - samples[j])
    return j, np.clip(lam, 0.0, 1.0)


@dataclass
class SweepSamples:
    """The sweeps' posed frames R(u) and curve points T(u) at a fixed grid of parameters u.

    A point V bound to sweep k at t has, for any sample u, the offset
    l_u = R0(u)^T (V - T0(u)) in the sample's rest frame (R0, T0 the rest curves), and
    V' = R(u) l_u + T(u) is where the sweep carries it if it were bound at u; at u = t this is
    eq. (1) exactly. Between two samples the result is interpolated linearly
    (:func:`hat_weights`), so the sweep stage becomes linear blend skinning over the samples
    with fixed weights and offsets, one sparse product per batch. At rest R = R0 and T = T0 at
    every sample, so the rest pose is reproduced exactly whatever the spacing. All sweeps are
    held in one set of arrays (keys concatenated; ``sample_start[k]`` is the first sample of
    sweep k) so that a batch costs a few array operations.
    """

    samples: list[np.ndarray]
    sample_start: np.ndarray
    pair_left: np.ndarray
    pair: np.ndarray
    fraction: np.ndarray
    position_operator: sp.csr_matrix
    rest_rotation: np.ndarray
    rest_position: np.ndarray

    @classmethod
    def build(cls, sweeps, per_segment: int) -> SweepSamples:
        """``sweeps``: (params, key positions, key frames) per sweep."""
        samples, lefts, pairs, fracs, ops, rots, sample_start = ([] for _ in range(7))
        keys = samples_total = pair_total = 0
        for params, _, frames in sweeps:
            u = sample_params(params, per_segment)
            seg, s = orientation_segments(params, u)
            samples.append(u)
            sample_start.append(samples_total)
            lefts.append(keys + np.arange(len(params) - 1))
            pairs.append(pair_total + seg)
            fracs.append(s)
            ops.append(interpolation_operator(params, u))
            rots.append(orientation_at(frames, params, u))
            keys += len(params)
            pair_total += len(params) - 1
            samples_total += len(u)
        op = sp.block_diag(ops, format="csr")
        key_positions = np.concatenate([p for _, p, _ in sweeps])
        return cls(samples, np.array(sample_start), np.concatenate(lefts),
                   np.concatenate(pairs), np.concatenate(fracs), op, np.concatenate(rots),
                   op @ key_positions)

    def __len__(self) -> int:
        return len(self.fraction)

    def offsets(self, q: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Rest offsets l_u = R0(u)^T (V - T0(u)) of points (n, 3) at samples ``q`` (indices
        into all sweeps' samples: ``sample_start[k]`` + the index in ``samples[k]``)."""
        return np.einsum("nji,nj->ni", np.take(self.rest_rotation, q, axis=0),
                         points - np.take(self.rest_position, q, axis=0))

    def motions(self, key_positions: np.ndarray, key_frames: np.ndarray,
                dtype=np.float64) -> np.ndarray:
        """Posed R(u) and T(u) at every sample, laid out for the blend operator: (Q, 4, 3, F)
        with [q, c, :, f] the column c of R(u_q) in frame f (c < 3) and [q, 3, :, f] T(u_q)
        (frames innermost, so each multiply-add runs over whole rows).

        Inputs are every sweep's posed keys, concatenated: positions (F, K, 3), frames
        (F, K, 3, 3). The orientation curve between keys a and b is R_a exp(s w) with
        w = log(R_a^T R_b); its three Rodrigues matrices
        (:func:`~usdhand.geometry.kernels.posing.slerp_basis`) are formed once per key pair and
        frame, so a sample costs two multiply-adds
        (:func:`~usdhand.geometry.kernels.sampled_rotations.sampled_rotations`).
        """
        frames = len(key_frames)
        out = np.empty((len(self), 4, 3, frames), dtype=dtype)
        sampled_rotations(slerp_basis(key_frames, self.pair_left), self.pair, self.fraction, out)
        pos = self.position_operator @ key_positions.transpose(1, 2, 0).reshape(
            key_positions.shape[1], -1)
        out[:, 3] = pos.reshape(len(self), 3, frames)
        return out
