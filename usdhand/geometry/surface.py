"""The palm control surface: a cubic B-spline surface interpolating a grid of points
(paper 3.1), its evaluation as linear operators (section 5), and foot-point projection (eq. 2).

Rows of the grid are interpolated by cubic B-spline curves over chord-length parameters; a
cubic B-spline surface then interpolates those curves (the tensor-product interpolant, Piegl &
Tiller 9.2.5). With the parameters and knots fixed at binding time, a surface point is a
fixed linear combination of the grid points:

    S(u, v) = sum_rc Wv_r(v) Wu_c(u) X_rc

where Wu, Wv are :func:`~usdhand.geometry.bspline.interpolation_operator` rows (the
collocation inverse composed with the B-spline basis). Derivatives use the same operators with
``nu`` > 0, so S, S_u and S_v at every bound (u, v) are three precomputed matrices.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.spatial import cKDTree

from usdhand.geometry.bspline import chord_length_params, interpolation_operator

DEGREE = 3
BACKTRACK = (1.0, 0.5, 0.25, 0.125, 0.0625)
"""Newton step scales tried in turn until one brings the point closer."""


def grid_params(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Averaged chord-length parameters of a (R, C, 3) grid: u along rows, v along columns."""
    u = np.mean([chord_length_params(row) for row in grid], axis=0)
    v = np.mean([chord_length_params(col) for col in np.swapaxes(grid, 0, 1)], axis=0)
    return u, v


def interpolation_knots(params: np.ndarray, k: int = DEGREE) -> np.ndarray:
    """The knot vector scipy's not-a-knot interpolant uses for ``params``."""
    return make_interp_spline(params, np.zeros(len(params)), k=k).t


@dataclass
class SplineSurface:
    """A tensor-product interpolating B-spline surface over a fixed (R, C) parameter grid."""

    u_params: np.ndarray
    v_params: np.ndarray
    u_knots: np.ndarray
    v_knots: np.ndarray
    degree: int = DEGREE

    @classmethod
    def through(cls, grid: np.ndarray, degree: int = DEGREE) -> SplineSurface:
        u, v = grid_params(grid)
        return cls(u, v, interpolation_knots(u, degree), interpolation_knots(v, degree), degree)

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.v_params), len(self.u_params)

    def operator(self, u: np.ndarray, v: np.ndarray, du: int = 0, dv: int = 0) -> np.ndarray:
        """Dense (n, R*C) matrix mapping the grid points (row-major) to d^(du+dv) S /
        du^du dv^dv at each (u, v)."""
        wu = interpolation_operator(self.u_params, np.clip(u, 0.0, 1.0), self.degree, du,
                                    self.u_knots)
        wv = interpolation_operator(self.v_params, np.clip(v, 0.0, 1.0), self.degree, dv,
                                    self.v_knots)
        return (wv[:, :, None] * wu[:, None, :]).reshape(len(u), -1)

    def evaluate(self, grid: np.ndarray, u: np.ndarray, v: np.ndarray, du: int = 0,
                 dv: int = 0) -> np.ndarray:
        """Surface points (or derivatives) (n, 3) for grid points (R*C, 3)."""
        return self.operator(u, v, du, dv) @ grid.reshape(-1, 3)


def _unit(v: np.ndarray, axis: int) -> np.ndarray:
    return v / np.linalg.norm(v, axis=axis, keepdims=True)


def unit_normals(su: np.ndarray, sv: np.ndarray, sign: float) -> np.ndarray:
    """N = sign * (S_u x S_v) / |S_u x S_v| (eq. 3's unit normal), vectors (..., 3)."""
    return sign * _unit(np.cross(su, sv), -1)


def surface_frames(su: np.ndarray, sv: np.ndarray, sign: float) -> np.ndarray:
    """Orthonormal frames (..., 3, 3) with columns (S_u direction, N x that, N)."""
    n = unit_normals(su, sv, sign)
    e1 = _unit(su, -1)
    return np.stack([e1, np.cross(n, e1), n], axis=-1)


def cross_components(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for vectors stored components-first, (3, ...): each component is a contiguous
    plane, so this is six plane products (np.cross would move an axis and copy)."""
    out = np.empty_like(a)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def unit_components(v: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """scale * v / |v| for vectors stored components-first, (3, ...)."""
    return v * (scale / np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]))


def offset_from_surface(s: np.ndarray, su: np.ndarray, sv: np.ndarray, offsets: np.ndarray,
                        sign: float, tangential: np.ndarray | None = None) -> np.ndarray:
    """Eq. (3) with the tangential residual, S + a e1 + b e2 + d N, for components-first
    arrays s, su, sv (3, n, F) and per-point offsets (n, 3) = (a, b, d) in the
    :func:`surface_frames` basis. ``tangential`` (indices) limits the (a, b) terms to the
    points that have them (a converged foot point has none)."""
    n = unit_components(cross_components(su, sv), sign)
    out = s + offsets[None, :, 2, None].astype(s.dtype) * n
    t = np.arange(s.shape[1]) if tangential is None else tangential
    if len(t):
        e1 = unit_components(su[:, t])
        e2 = cross_components(n[:, t], e1)
        a, b = (offsets[None, t, i, None].astype(s.dtype) for i in range(2))
        out[:, t] += a * e1 + b * e2
    return out


@dataclass
class FootPoints:
    """Foot points of eq. (2): parameters, signed normal distance, and which converged."""

    u: np.ndarray
    v: np.ndarray
    d: np.ndarray
    converged: np.ndarray


def foot_points(surface: SplineSurface, grid: np.ndarray, points: np.ndarray, sign: float,
                samples: int = 96, iterations: int = 20, tol: float = 1e-7) -> FootPoints:
    """Project points onto S: solve <V - S, S_u> = <V - S, S_v> = 0 (eq. 2).

    Vectorised Newton iterations seeded from the nearest of ``samples`` x ``samples`` surface
    samples (KD-tree), with steps clamped to the domain [0, 1]^2 and accepted only when they
    bring the point closer. A point converges when its residual, relative to |S_u|, |S_v| and
    the distance, is below ``tol`` (or it stands still on the domain border with the residual
    pointing outward). The caller decides what to do with the rest (the palm blends them out).
    """
    v_pts = np.asarray(points, dtype=np.float64)
    g = np.linspace(0.0, 1.0, samples)
    gu, gv = (a.ravel() for a in np.meshgrid(g, g))
    _, seed = cKDTree(surface.evaluate(grid, gu, gv)).query(v_pts)
    u, v = gu[seed], gv[seed]

    def distance(u, v):
        return np.linalg.norm(v_pts - surface.evaluate(grid, u, v), axis=1)

    def residual(u, v):
        s = surface.evaluate(grid, u, v)
        su, sv = surface.evaluate(grid, u, v, 1, 0), surface.evaluate(grid, u, v, 0, 1)
        r = v_pts - s
        f = np.stack([np.einsum("ij,ij->i", r, su), np.einsum("ij,ij->i", r, sv)], axis=1)
        size = np.linalg.norm(su, axis=1) + np.linalg.norm(sv, axis=1)
        scale = size * (np.linalg.norm(r, axis=1) + 1e-9 * size)
        interior = (u > 0) & (u < 1) & (v > 0) & (v < 1)
        return r, su, sv, f, interior & (np.abs(f).max(axis=1) <= tol * scale)

    best = distance(u, v)
    # a step within the evaluation's rounding of the distance still counts as closer: near
    # the foot point the gain of the last Newton step is of that order, and refusing it would
    # leave points off by ~1e-10 in (u, v) that the relative residual test rightly rejects
    slack = 16 * np.finfo(np.float64).eps * (np.abs(grid).max() + np.abs(v_pts).max(axis=1))
    for _ in range(iterations):
        r, su, sv, f, done = residual(u, v)
        if done.all():
            break
        suu, svv = surface.evaluate(grid, u, v, 2, 0), surface.evaluate(grid, u, v, 0, 2)
        suv = surface.evaluate(grid, u, v, 1, 1)
        a11 = -np.einsum("ij,ij->i", su, su) + np.einsum("ij,ij->i", r, suu)
        a12 = -np.einsum("ij,ij->i", su, sv) + np.einsum("ij,ij->i", r, suv)
        a22 = -np.einsum("ij,ij->i", sv, sv) + np.einsum("ij,ij->i", r, svv)
        det = a11 * a22 - a12 * a12
        ok = np.abs(det) > 1e-300
        det = np.where(ok, det, 1.0)
        du = np.where(ok, (a22 * f[:, 0] - a12 * f[:, 1]) / det, 0.0)
        dv = np.where(ok, (a11 * f[:, 1] - a12 * f[:, 0]) / det, 0.0)
        moved = np.zeros(len(u), dtype=bool)
        for scale in BACKTRACK:  # damped Newton: the largest step that brings V closer
            cu = np.clip(u - scale * du, 0.0, 1.0)
            cv = np.clip(v - scale * dv, 0.0, 1.0)
            dist = distance(cu, cv)
            better = (dist <= best + slack) & ~done & ~moved
            u, v = np.where(better, cu, u), np.where(better, cv, v)
            best = np.where(better, dist, best)
            moved |= better
    r, su, sv, _, converged = residual(u, v)
    d = np.einsum("ij,ij->i", r, unit_normals(su, sv, sign))
    return FootPoints(u, v, d, converged)
