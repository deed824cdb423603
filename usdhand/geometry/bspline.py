"""Cubic interpolating B-spline curves as linear operators.

The paper's position curve (section 2.2) interpolates the sweep keys with a cubic B-spline
over chord-length parameters. Because the parameters stay fixed as the keys move (every key
distance is preserved by the joint rotations), the curve point at a bound parameter t is a
fixed linear combination of the keys: T(t) = W(t) @ keys. :func:`interpolation_operator`
returns W, so posing a curve is one matrix product (paper section 5, the Splipy style).

The splines are evaluated here, in numpy (de Boor's recurrence, as scipy.interpolate's
``BSpline`` does, with its not-a-knot end conditions, knot checks and derivatives): importing
scipy.interpolate costs about 0.6 s of CPU (it imports scipy.optimize, scipy.special and
scipy.linalg), more than a whole UsdSkel bake of 1,200 frames at 7,500 vertices, and every
``usdhand bake`` used to pay it before its first frame.
"""
from __future__ import annotations

import numpy as np


def chord_length_params(points: np.ndarray) -> np.ndarray:
    """Chord-length parameters in [0, 1] for points (n, d) (paper 2.2 / 3.1)."""
    p = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    if np.any(seg <= 0):
        raise ValueError("interpolation points must be distinct (zero chord length)")
    u = np.concatenate([[0.0], np.cumsum(seg)])
    return u / u[-1]


class Spline:
    """A B-spline curve of degree ``k``: knots ``t`` (n + k + 1), coefficients ``c`` (n, ...).

    Calling it evaluates the curve at parameters x (extrapolating with the end pieces
    outside [t[k], t[n]]), as scipy's ``BSpline(t, c, k)(x)`` does; :meth:`derivative` is
    the derivative spline (degree k - nu)."""

    def __init__(self, t: np.ndarray, c: np.ndarray, k: int) -> None:
        self.t, self.c, self.k = np.asarray(t, dtype=np.float64), np.asarray(c), int(k)

    def basis(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For parameters x (m,): each one's knot interval ell (m,), k <= ell < n, and the values
        of the k + 1 basis functions B_{l-k} ... B_l there (m, k + 1) (de Boor, Cox)."""
        t, k = self.t, self.k
        n = len(t) - k - 1
        x = np.asarray(x, dtype=np.float64).ravel()
        ell = np.clip(np.searchsorted(t, x, side="right") - 1, k, n - 1)
        h = np.zeros((len(x), k + 1))
        h[:, 0] = 1.0
        for j in range(1, k + 1):
            hh = h[:, :j].copy()
            h[:, 0] = 0.0
            for m in range(1, j + 1):
                xb, xa = t[ell + m], t[ell + m - j]
                same = xb == xa
                w = hh[:, m - 1] / np.where(same, 1.0, xb - xa)
                h[:, m - 1] += np.where(same, 0.0, w * (xb - x))
                h[:, m] = np.where(same, 0.0, w * (x - xa))
        return ell, h

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        ell, h = self.basis(x)
        c = self.c.reshape(len(self.c), -1)
        out = np.zeros((len(ell), c.shape[1]))
        for a in range(self.k + 1):
            out += h[:, a:a + 1] * c[ell + a - self.k]
        return out.reshape(x.shape + self.c.shape[1:])

    def derivative(self, nu: int = 1) -> Spline:
        """The spline of the ``nu``-th derivative."""
        t, c, k = self.t, self.c, self.k
        for _ in range(nu):
            if k == 0:
                raise ValueError("a degree-0 spline has no derivative")
            n = len(t) - k - 1
            dt = (t[k + 1:k + n] - t[1:n]).reshape((-1,) + (1,) * (c.ndim - 1))
            if np.any(dt == 0):
                raise ValueError("the spline has internal repeated knots: not differentiable")
            c = k * (c[1:n] - c[:n - 1]) / dt
            t, k = t[1:-1], k - 1
        return Spline(t, c, k)


def not_a_knot_knots(x: np.ndarray, k: int) -> np.ndarray:
    """The knot vector of the not-a-knot interpolant of degree k at parameters x (scipy's
    ``make_interp_spline`` default; de Boor XIII(12), even k at the Greville sites)."""
    x = np.asarray(x, dtype=np.float64)
    if k % 2 == 1:
        k2, inner = (k + 1) // 2, x.copy()
    else:
        k2, inner = k // 2, (x[1:] + x[:-1]) / 2
    inner = inner[k2:-k2] if k2 else inner
    return np.r_[(x[0],) * (k + 1), inner, (x[-1],) * (k + 1)]


def interpolating_spline(params: np.ndarray, values: np.ndarray, k: int = 3,
                         knots: np.ndarray | None = None) -> Spline:
    """The degree-k B-spline through ``values`` at ``params`` (not-a-knot ends unless
    ``knots`` are given), as scipy's ``make_interp_spline``: ValueError for parameters that
    do not increase strictly or knots that do not fit them, LinAlgError for knots that break
    the Schoenberg-Whitney conditions."""
    x = np.asarray(params, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("array must not contain infs or NaNs")
    if x.ndim != 1 or x.size != y.shape[0]:
        raise ValueError(f"shapes of the parameters {x.shape} and values {y.shape} differ")
    if np.any(x[1:] <= x[:-1]):
        raise ValueError("expected strictly increasing parameters")
    if k < 0:
        raise ValueError("expected a non-negative degree")
    if k == 0 and knots is None:
        return Spline(np.r_[x, x[-1]], y.copy(), 0)
    if k == 1 and knots is None:
        return Spline(np.r_[x[0], x, x[-1]], y.copy(), 1)
    t = not_a_knot_knots(x, k) if knots is None else np.asarray(knots, dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise ValueError("array must not contain infs or NaNs")
    if t.ndim != 1 or np.any(t[1:] < t[:-1]):
        raise ValueError("expected a sorted 1-D knot vector")
    if t.size < x.size + k + 1:
        raise ValueError(f"got {t.size} knots, need at least {x.size + k + 1}")
    if x[0] < t[k] or x[-1] > t[-k]:
        raise ValueError(f"parameters out of the knots' bounds: {x}")
    nt = t.size - k - 1
    if nt != x.size:
        raise ValueError(f"{t.size} knots give {nt} coefficients for {x.size} values")
    ell, h = Spline(t, np.zeros(nt), k).basis(x)
    colloc = np.zeros((x.size, nt))
    np.put_along_axis(colloc, ell[:, None] - k + np.arange(k + 1), h, axis=1)
    c = np.linalg.solve(colloc, y.reshape(x.size, -1))
    return Spline(t, c.reshape((nt,) + y.shape[1:]), k)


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


def project_to_curve(points: np.ndarray, spline: Spline, samples: int = 4096,
                     iterations: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Closest-point parameters of points on a curve in [0, 1] (vectorised foot points).

    Seeds from a dense sampling with a KD-tree, then Newton iterations on
    f(t) = <T(t) - V, T'(t)> = 0, keeping a step only where it brings the point closer.
    Returns ``(t, distance)``.
    """
    v = np.asarray(points, dtype=np.float64)
    grid = np.linspace(0.0, 1.0, samples)
    from scipy.spatial import cKDTree  # imported when used: ~0.4 s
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
