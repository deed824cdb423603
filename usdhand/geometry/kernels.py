"""Optional compiled kernels (numba), each with a numpy twin that gives the same results.

numba is an optional extra (``pip install 'usdhand[fast]'``) and opt-in: the kernels run only
with ``USDHAND_NUMBA=1`` in the environment. A fresh process pays ~0.4 s to import numba and
load the cached kernel, more than the kernel saves on a bake below ~40 million
vertex-frames, so the numpy path is the default. :func:`backend` says which one runs (the
benchmarks print it).
"""
from __future__ import annotations

import importlib.util
import os
from collections.abc import Callable
from functools import cache

import numpy as np


@cache
def installed() -> bool:
    """Whether numba can be imported."""
    return importlib.util.find_spec("numba") is not None


def available() -> bool:
    """Whether the numba kernels run: installed, and asked for with ``USDHAND_NUMBA=1``."""
    return os.environ.get("USDHAND_NUMBA", "") not in ("", "0") and installed()


def backend() -> str:
    """``"numba"`` when the compiled kernels run, else ``"numpy"``."""
    return "numba" if available() else "numpy"


@cache
def vertex_normals_kernel() -> Callable[[np.ndarray, np.ndarray, np.ndarray, int], np.ndarray]:
    """The compiled vertex-normal loop (compiled once, cached on disk by numba).

    ``kernel(points (N, 3, F), triangles (T, 3), group (N,), n_groups)`` -> unit normals
    (N, 3, F): face cross products summed per ``group`` (welded vertex), normalised per
    vertex; the same sums as :meth:`usdhand.geometry.mesh.VertexNormals.numpy`.
    """
    from numba import njit

    @njit(cache=True, nogil=True)
    def kernel(points, triangles, group, n_groups):  # pragma: no cover - compiled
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
        for i in range(n):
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

    return kernel
