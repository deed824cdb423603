"""Control sweeps: the (t, theta, d, h) binding and its reconstruction, eq. (1).

A sweep is a position curve T(t) (cubic B-spline through the keys, section 2.2) and an
orientation curve R(t) (slerp between key frames). A vertex V bound at parameter t has the
local offset l = R(t)^T (V - T(t)) = (d cos theta, d sin theta, h). The paper's eq. (1) is the
planar case h = 0; the key frames follow the bones, not the curve tangent, so we store the
along-axis residual h too and reconstruction is exact at rest (notes/sweep-lessons.md, 4):

    V = R(t) [d cos theta, d sin theta, h]^T + T(t)                  (eq. 1, with h)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdhand.geometry.bspline import interpolation_operator
from usdhand.geometry.rotations import rodrigues, rotvecs, slerp_matrices


def orientation_segments(params: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Key segment index and in-segment fraction of each t on the degree-1 orientation curve."""
    seg = np.clip(np.searchsorted(params, t, side="right") - 1, 0, len(params) - 2)
    s = (t - params[seg]) / (params[seg + 1] - params[seg])
    return seg, np.clip(s, 0.0, 1.0)


def orientation_at(key_frames: np.ndarray, params: np.ndarray, t: np.ndarray) -> np.ndarray:
    """R(t): slerp of the key frames (K, 3, 3) at parameters t -> (n, 3, 3)."""
    seg, s = orientation_segments(params, t)
    return slerp_matrices(key_frames[seg], key_frames[seg + 1], s)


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
