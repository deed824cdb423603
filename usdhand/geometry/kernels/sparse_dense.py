"""The sparse-dense product of the sweep stage's blend (paper section 2.4: every bound point a
fixed combination of the sampled sweep motions): the numpy (scipy) and numba bodies behind
:func:`sparse_dense`.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from usdhand.geometry.kernels.backend import available, jit


def sparse_dense(operator: sp.csr_matrix, x: np.ndarray, block: int = 1) -> np.ndarray:
    """``operator @ x`` for a CSR matrix (M, K) and a dense (K, C) of its dtype: the
    compiled loop when the kernels run (:mod:`.backend`), else scipy's
    product. ``block=8`` says that every row's stored entries come in groups of 8 (the sweep
    blend's (point, sweep) pairs): the compiled loop then sums a group before it adds it to
    the output row (docs/performance.md)."""
    if not available():
        return numpy_body(operator, x)
    if block not in (1, 8):
        raise ValueError(f"sparse_dense: block must be 1 or 8, not {block}")
    out = np.empty((operator.shape[0], x.shape[1]), dtype=np.result_type(operator.dtype, x))
    body = numba_body if block == 1 else numba_body8
    body(operator.indptr, operator.indices, operator.data, np.ascontiguousarray(x), out)
    return out


def numpy_body(operator: sp.csr_matrix, x: np.ndarray) -> np.ndarray:
    """:func:`sparse_dense` in scipy."""
    return operator @ x


@jit(cache=True, nogil=True, fastmath=True)
def numba_body(indptr, indices, data, x, out):  # pragma: no cover - compiled
    """out (M, C) = the CSR matrix (``indptr``, ``indices``, ``data``) times x (K, C)."""
    cols = x.shape[1]
    for i in range(indptr.shape[0] - 1):
        row = out[i]
        row[:] = 0
        for k in range(indptr[i], indptr[i + 1]):
            v, xr = data[k], x[indices[k]]
            for j in range(cols):
                row[j] += v * xr[j]


@jit(cache=True, nogil=True, fastmath=True)
def numba_body8(indptr, indices, data, x, out):  # pragma: no cover - compiled
    """:func:`numba_body` for rows whose entries come in groups of 8."""
    cols = x.shape[1]
    for i in range(indptr.shape[0] - 1):
        row = out[i]
        row[:] = 0
        for g in range(indptr[i], indptr[i + 1], 8):
            v0, v1, v2, v3 = data[g], data[g + 1], data[g + 2], data[g + 3]
            v4, v5, v6, v7 = data[g + 4], data[g + 5], data[g + 6], data[g + 7]
            x0, x1, x2, x3 = x[indices[g]], x[indices[g + 1]], x[indices[g + 2]], x[
                indices[g + 3]]
            x4, x5, x6, x7 = x[indices[g + 4]], x[indices[g + 5]], x[indices[g + 6]], x[
                indices[g + 7]]
            for j in range(cols):
                row[j] += (v0 * x0[j] + v1 * x1[j] + v2 * x2[j] + v3 * x3[j]
                           + v4 * x4[j] + v5 * x5[j] + v6 * x6[j] + v7 * x7[j])
