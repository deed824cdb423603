"""UsdSkel's own C++ skinning (``UsdSkel.SkinPoints``) on rig arrays: the reference the
``lbs``/``dqs`` stages are checked and timed against (tests/test_skinning.py,
benchmarks/bench_skinning.py)."""
from __future__ import annotations

import numpy as np
from pxr import Gf, UsdSkel, Vt

METHODS = {"lbs": UsdSkel.Tokens.classicLinear, "dqs": UsdSkel.Tokens.dualQuaternion}
"""usdhand stage name -> UsdSkel skinning method token."""


def row_matrices(rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """Joint transforms x' = R x + t (..., 3, 3) / (..., 3) as USD's row-vector 4x4 matrices
    (rotation transposed, translation in the last row)."""
    m = np.zeros(rotations.shape[:-2] + (4, 4))
    m[..., :3, :3] = np.swapaxes(rotations, -1, -2)
    m[..., 3, :3] = translations
    m[..., 3, 3] = 1.0
    return m


def usdskel_skin_points(method: str, points: np.ndarray, rotations: np.ndarray,
                        translations: np.ndarray, indices: np.ndarray,
                        weights: np.ndarray) -> np.ndarray:
    """``UsdSkel.SkinPoints`` with ``METHODS[method]`` of ``points`` (N, 3) by the joint
    transforms of each frame (F, J, 3, 3) / (F, J, 3), identity geomBindTransform, (N, K)
    influences -> (F, N, 3). RuntimeError when UsdSkel refuses the input."""
    idx = Vt.IntArray.FromNumpy(np.ascontiguousarray(indices, dtype=np.int32).reshape(-1))
    wts = Vt.FloatArray.FromNumpy(np.ascontiguousarray(weights, dtype=np.float32).reshape(-1))
    rest = np.ascontiguousarray(points, dtype=np.float32)
    out = np.empty((len(rotations),) + rest.shape)
    for f, m in enumerate(row_matrices(rotations, translations)):
        pts = Vt.Vec3fArray.FromNumpy(rest)
        if not UsdSkel.SkinPoints(METHODS[method], Gf.Matrix4d(1),
                                  Vt.Matrix4dArray.FromNumpy(m), idx, wts, indices.shape[1],
                                  pts):
            raise RuntimeError(f"UsdSkel.SkinPoints ({method}) refused the input")
        out[f] = np.array(pts, dtype=np.float64)
    return out
