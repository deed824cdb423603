"""Cubic interpolating B-spline curves as linear operators (scipy.interpolate).

The paper's position curve (section 2.2) interpolates the sweep keys with a cubic B-spline
over chord-length parameters. Because the parameters stay fixed as the keys move (every key
distance is preserved by the joint rotations), the curve point at a bound parameter t is a
fixed linear combination of the keys: T(t) = W(t) @ keys. :func:`interpolation_operator`
returns W, so posing a curve is one matrix product (paper section 5, the Splipy style).
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline
from scipy.spatial import cKDTree


def chord_length_params(points: np.ndarray) -> np.ndarray:
    """Chord-length parameters in [0, 1] for points (n, d) (paper 2.2 / 3.1)."""
    p = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    if np.any(seg <= 0):
        raise ValueError("interpolation points must be distinct (zero chord length)")
    u = np.concatenate([[0.0], np.cumsum(seg)])
    return u / u[-1]


def interpolating_spline(params: np.ndarray, values: np.ndarray, k: int = 3,
                         knots: np.ndarray | None = None) -> BSpline:
    """The degree-k B-spline through ``values`` at ``params`` (not-a-knot ends unless
    ``knots`` are given)."""
    return make_interp_spline(np.asarray(params, dtype=np.float64),
                              np.asarray(values, dtype=np.float64), k=k, t=knots)


def interpolation_operator(params: np.ndarray, t: np.ndarray, k: int = 3, nu: int = 0,
                           knots: np.ndarray | None = None) -> np.ndarray:
    """Dense (len(t), n) matrix W with ``spline(t) == W @ values`` for any values at params.

    Built by interpolating the identity, so it is exactly the composition of the collocation
    inverse and the basis (design matrix) at t; ``nu`` gives derivative operators.
    """
    n = len(params)
    spline = interpolating_spline(params, np.eye(n), k=k, knots=knots)
    if nu:
        spline = spline.derivative(nu)
    return np.asarray(spline(np.asarray(t, dtype=np.float64)))


def project_to_curve(points: np.ndarray, spline: BSpline, samples: int = 4096,
                     iterations: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Closest-point parameters of points on a curve in [0, 1] (vectorised foot points).

    Seeds from a dense sampling with a KD-tree, then Newton iterations on
    f(t) = <T(t) - V, T'(t)> = 0, keeping a step only where it brings the point closer.
    Returns ``(t, distance)``.
    """
    v = np.asarray(points, dtype=np.float64)
    grid = np.linspace(0.0, 1.0, samples)
    _, nearest = cKDTree(spline(grid)).query(v)
    t = grid[nearest]
    d1, d2 = spline.derivative(1), spline.derivative(2)
    best = np.linalg.norm(spline(t) - v, axis=1)
    for _ in range(iterations):
        diff = spline(t) - v
        tan = d1(t)
        f = np.einsum("ij,ij->i", diff, tan)
        fp = np.einsum("ij,ij->i", tan, tan) + np.einsum("ij,ij->i", diff, d2(t))
        step = np.where(fp > 0, f / np.where(fp > 0, fp, 1.0), 0.0)
        cand = np.clip(t - step, 0.0, 1.0)
        dist = np.linalg.norm(spline(cand) - v, axis=1)
        better = dist < best
        t = np.where(better, cand, t)
        best = np.where(better, dist, best)
    return t, best
