"""Optional compiled kernels (numba), each with a numpy twin that gives the same results.

numba is an optional extra (``pip install usdhand[fast]``); without it, or with
``USDHAND_NUMPY=1`` in the environment, :data:`NUMBA` is False and callers use their numpy
path. :func:`backend` says which one runs (the benchmarks print it).
"""
from __future__ import annotations

import os

import numpy as np

try:  # pragma: no cover - depends on the environment
    if os.environ.get("USDHAND_NUMPY"):
        raise ImportError("USDHAND_NUMPY is set")
    from numba import njit, prange
    NUMBA = True
except ImportError:  # pragma: no cover
    NUMBA = False


def backend() -> str:
    """``"numba"`` when the compiled kernels run, else ``"numpy"``."""
    return "numba" if NUMBA else "numpy"


if NUMBA:
    @njit(cache=True, nogil=True, parallel=False)
    def vertex_normals_kernel(points: np.ndarray, triangles: np.ndarray, group: np.ndarray,
                              n_groups: int) -> np.ndarray:  # pragma: no cover - compiled
        """Unit area-weighted vertex normals (N, 3, F) of points (N, 3, F): face cross
        products summed per ``group`` (welded vertex), then normalised per vertex."""
        n, _, frames = points.shape
        acc = np.zeros((n_groups, 3, frames), dtype=points.dtype)
        face = np.empty((3, frames), dtype=points.dtype)
        for t in range(triangles.shape[0]):
            pa, pb, pc = points[triangles[t, 0]], points[triangles[t, 1]], points[triangles[t, 2]]
            for f in range(frames):
                e1x = pb[0, f] - pa[0, f]
                e1y = pb[1, f] - pa[1, f]
                e1z = pb[2, f] - pa[2, f]
                e2x = pc[0, f] - pa[0, f]
                e2y = pc[1, f] - pa[1, f]
                e2z = pc[2, f] - pa[2, f]
                face[0, f] = e1y * e2z - e1z * e2y
                face[1, f] = e1z * e2x - e1x * e2z
                face[2, f] = e1x * e2y - e1y * e2x
            for k in range(3):
                acc[group[triangles[t, k]]] += face
        out = np.empty_like(points)
        for i in prange(n):
            g = group[i]
            for f in range(frames):
                x, y, z = acc[g, 0, f], acc[g, 1, f], acc[g, 2, f]
                norm = np.sqrt(x * x + y * y + z * z)
                if norm == 0:
                    norm = 1.0
                out[i, 0, f] = x / norm
                out[i, 1, f] = y / norm
                out[i, 2, f] = z / norm
        return out
