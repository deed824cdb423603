"""Per-frame numpy -> Vt array conversion at memory speed, for the bake's time samples.

``Vt.Vec3fArray.FromNumpy`` converts element by element (measured: 0.09 ms for 7,500
float32 points, 0.43 ms for 30,000, a copy at 0.3-1 GB/s), which made it the largest single
cost of writing a bake. A new ``Vt.Vec3fArray(n)`` owns its storage alone (VtArray shares
storage only between copies of one array), so copying the values straight into it is safe
and gives the same array: 0.015 / 0.045 ms.
"""
from __future__ import annotations

import ctypes

import numpy as np
from pxr import Vt


def vec3f_array(values: np.ndarray) -> Vt.Vec3fArray:
    """A new ``Vt.Vec3fArray`` holding ``values`` ((N, 3) float32, C-contiguous; anything
    else goes through ``FromNumpy``)."""
    if (values.dtype != np.float32 or values.ndim != 2 or values.shape[1] != 3
            or not values.flags.c_contiguous or len(values) == 0):
        return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(values, dtype=np.float32))
    out = Vt.Vec3fArray(len(values))
    # the storage of the new array, read through its (read-only) buffer: nothing shares it yet
    ctypes.memmove(np.frombuffer(out, np.float32).ctypes.data, values.ctypes.data,
                   values.nbytes)
    return out
