"""Per-frame numpy -> Vt array conversion at memory speed, for the bake's time samples.

``Vt.Vec3fArray.FromNumpy`` copies well below memory speed, which made it the largest single
cost of writing a bake (figures: docs/performance.md, ``benchmarks/bench_vt.py``). A new
``Vt.Vec3fArray(n)`` owns its storage alone (VtArray shares storage only between copies of
one array), so copying the values straight into it is safe and gives the same array. Below
:data:`SMALL` points the fixed cost of that route (a new array, its buffer, the copy) is more
than FromNumpy's, so those go through FromNumpy: a bake writes ~10 small arrays per frame
besides the points.
"""
from __future__ import annotations

import ctypes

import numpy as np
from pxr import Vt

SMALL = 512
"""Arrays of fewer points than this are converted by ``Vt.Vec3fArray.FromNumpy``."""


def vec3f_array(values: np.ndarray) -> Vt.Vec3fArray:
    """A new ``Vt.Vec3fArray`` holding ``values`` ((N, 3); other dtypes and strided frames
    are made C-contiguous float32 first, which with the memmove is still faster than
    FromNumpy on them)."""
    values = np.ascontiguousarray(values, dtype=np.float32)
    if values.ndim != 2 or values.shape[1] != 3 or len(values) < SMALL:
        return Vt.Vec3fArray.FromNumpy(values)  # small, or its own errors for other shapes
    out = Vt.Vec3fArray(len(values))
    # the storage of the new array, read through its (read-only) buffer: nothing shares it yet
    ctypes.memmove(np.frombuffer(out, np.float32).ctypes.data, values.ctypes.data,
                   values.nbytes)
    return out
