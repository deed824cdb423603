"""The sweeps' orientation curves sampled at fixed parameters, for a batch of frames (paper
section 2.2): the numpy and numba bodies behind :func:`sampled_rotations`.

Sample q lies at fraction s_q of key pair p_q; its rotation is
R(u_q) = R_a + sin(phi) R_a [n]x + (1 - cos(phi)) R_a [n]x^2 with phi = s_q |w|, from the
slerp basis of the pair (:func:`usdhand.geometry.kernels.posing.slerp_basis`).
"""
from __future__ import annotations

import numpy as np

from usdhand.geometry.kernels.backend import available, jit
from usdhand.geometry.kernels.posing import Basis


def sampled_rotations(basis: Basis, pair: np.ndarray, fraction: np.ndarray,
                      out: np.ndarray) -> None:
    """Fill ``out[:, :3]`` of ``out`` (Q, 4, 3, F) with the rotations of the samples at
    ``fraction`` (Q,) of key pairs ``pair`` (Q,), for the basis of a batch (F, P, ...):
    column c of R(u_q) in frame f at [q, c, :, f] (frames innermost, the layout of the sweep
    stage's operator), in ``out``'s dtype. The compiled body when the kernels run
    (:mod:`.backend`), else the numpy one."""
    if available():
        numba_body(*basis, pair, fraction, out)
    else:
        numpy_body(basis, pair, fraction, out)


def numpy_body(basis: Basis, pair: np.ndarray, fraction: np.ndarray, out: np.ndarray) -> None:
    """:func:`sampled_rotations` in numpy: the basis gathered per sample, then two
    multiply-adds over whole rows of frames."""
    left, a1, a2, angle = basis
    dtype = out.dtype
    b = np.stack([left, a1, a2], axis=1)                # (F, 3, P, i, c)
    b = np.ascontiguousarray(b.transpose(2, 1, 4, 3, 0), dtype=dtype)
    phi = (angle[:, pair] * fraction).T                 # (Q, F)
    sin = np.sin(phi).astype(dtype)[:, None, None, :]
    vers = (1.0 - np.cos(phi)).astype(dtype)[:, None, None, :]
    b = b[pair]                                         # (Q, 3, c, i, F)
    rot = out[:, :3]
    np.multiply(b[:, 1], sin, out=rot)
    rot += b[:, 0]
    b[:, 2] *= vers
    rot += b[:, 2]


@jit(cache=True, nogil=True, fastmath=True)
def numba_body(left, a1, a2, angle, pair, fraction, out):  # pragma: no cover - compiled
    """Fills ``out[:, :3]`` (Q, 4, 3, F) from the basis ``left``, ``a1``, ``a2``
    (F, P, 3, 3) and ``angle`` (F, P), sample by sample."""
    frames = angle.shape[0]
    for q in range(pair.shape[0]):
        p, s = pair[q], fraction[q]
        for f in range(frames):
            phi = angle[f, p] * s
            sin, vers = np.sin(phi), 1.0 - np.cos(phi)
            for c in range(3):
                for i in range(3):
                    out[q, c, i, f] = (left[f, p, i, c] + sin * a1[f, p, i, c]
                                       + vers * a2[f, p, i, c])
