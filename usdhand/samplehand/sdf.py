"""Signed distance primitives of the sample hand: ``p`` is (M, 3) float64; each returns
(d, g), the signed distance (negative inside) and its gradient (M, 3). Gradients are analytic
(one-sided at creases of min/max)."""
from __future__ import annotations

import numpy as np


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def round_cone(p: np.ndarray, a: np.ndarray, b: np.ndarray, r1: float, r2: float):
    """Exact distance to the convex hull of the spheres (a, r1) and (b, r2)."""
    ba = b - a
    l2 = float(ba @ ba)
    L = np.sqrt(l2)
    rr = r1 - r2
    a2 = l2 - rr * rr
    pa = p - a
    y = pa @ ba
    z = y - l2
    perp = pa - (y / l2)[:, None] * ba             # component of pa normal to the axis
    q2 = dot(perp, perp)                          # |perp|^2 (x2 = q2 l2^2 in iq's notation)
    x2 = q2 * l2 * l2
    k = np.sign(rr) * rr * rr * x2
    in_b = np.sign(z) * a2 * z * z * l2 > k
    in_a = ~in_b & (np.sign(y) * a2 * y * y * l2 < k)
    q = np.sqrt(q2)
    d = q * np.sqrt(a2) / L + y * rr / l2 - r1
    er = perp / np.where(q > 0, q, 1.0)[:, None]
    g = er * (np.sqrt(a2) / L) + ba * (rr / l2)
    pb = p - b
    nb = np.linalg.norm(pb, axis=1)
    na = np.linalg.norm(pa, axis=1)
    d = np.where(in_b, nb - r2, np.where(in_a, na - r1, d))
    g = np.where(in_b[:, None], pb / np.maximum(nb, 1e-300)[:, None],
                 np.where(in_a[:, None], pa / np.maximum(na, 1e-300)[:, None], g))
    return d, g


def ellipsoid(p: np.ndarray, centre: np.ndarray, axes: np.ndarray, radii: np.ndarray):
    """Approximate distance to an oriented ellipsoid (axes: rows are the unit local axes)."""
    q = (p - centre) @ axes.T
    u, w = q / radii, q / (radii * radii)
    k0 = np.maximum(np.linalg.norm(u, axis=1), 1e-12)
    k1 = np.maximum(np.linalg.norm(w, axis=1), 1e-12)
    d = k0 * (k0 - 1.0) / k1
    dk0 = (q / (radii * radii)) / k0[:, None]
    dk1 = (q / radii ** 4) / k1[:, None]
    gq = ((2.0 * k0 - 1.0) / k1)[:, None] * dk0 - (k0 * (k0 - 1.0) / (k1 * k1))[:, None] * dk1
    return d, gq @ axes


def rounded_box(p: np.ndarray, centre: np.ndarray, half: np.ndarray, r: float):
    """Box of outer half extents ``half`` with edges rounded by ``r``."""
    s = p - centre
    q = np.abs(s) - (half - r)
    mq = np.maximum(q, 0.0)
    out = np.linalg.norm(mq, axis=1)
    qmax = q.max(axis=1)
    d = out + np.minimum(qmax, 0.0) - r
    inner = np.zeros_like(q)
    inner[np.arange(len(q)), q.argmax(axis=1)] = 1.0
    gl = np.where((out > 0)[:, None], mq / np.maximum(out, 1e-300)[:, None], inner)
    return d, gl * np.where(s < 0, -1.0, 1.0)


_CULL = 2.5  # primitives are evaluated exactly only within this distance of their bounds


def culled(p: np.ndarray, centre: np.ndarray, radius: float, fn):
    """Evaluate a primitive exactly near its bounding sphere; farther away use the distance
    to that sphere (a lower bound). Beyond _CULL the primitive no longer changes the hand's
    SDF anywhere within 0.7 cm of the surface (checked against the unculled SDF), so the
    zero set, normals and the near-surface values used by the polygoniser are exact."""
    v = p - centre
    r = np.sqrt(dot(v, v))
    d = r - radius
    g = v / np.maximum(r, 1e-300)[:, None]
    near = np.nonzero(d < _CULL)[0]
    if len(near) == len(p):
        return fn(p)
    if len(near):
        dn, gn = fn(p[near])
        d[near] = dn
        g[near] = gn
    return d, g


def smin(a, b, k: float):
    """Polynomial smooth minimum (blend radius k) of (d, g) pairs; min(a, b) when |a-b| >= k."""
    (da, ga), (db, gb) = a, b
    h = np.clip(0.5 + 0.5 * (db - da) / k, 0.0, 1.0)
    d = db + (da - db) * h - k * h * (1.0 - h)
    return d, gb + (ga - gb) * h[:, None]


def smoothstep(e0: float, e1: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smoothstep and its derivative."""
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t), 6.0 * t * (1.0 - t) / (e1 - e0)


def convex_polygon_sdf(x: np.ndarray, y: np.ndarray, poly: np.ndarray):
    """Signed distance to a convex counter-clockwise polygon in the plane, and its gradient."""
    best = np.full(x.shape, np.inf)
    gx = np.zeros(x.shape)
    gy = np.zeros(x.shape)
    inside = np.ones(x.shape, dtype=bool)
    for i in range(len(poly)):
        v0, v1 = poly[i], poly[(i + 1) % len(poly)]
        ex, ey = v1 - v0
        wx, wy = x - v0[0], y - v0[1]
        t = np.clip((wx * ex + wy * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        dx, dy = wx - t * ex, wy - t * ey
        d2 = dx * dx + dy * dy
        closer = d2 < best
        best = np.where(closer, d2, best)
        gx = np.where(closer, dx, gx)
        gy = np.where(closer, dy, gy)
        inside &= (ex * wy - ey * wx) >= 0.0
    d = np.sqrt(best)
    sgn = np.where(inside, -1.0, 1.0)
    inv = sgn / np.maximum(d, 1e-300)
    return sgn * d, gx * inv, gy * inv


def direction(in_plane_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit direction: angle from +Y toward +X in the palm plane, then toward +Z (palm side)."""
    a, e = np.radians(in_plane_deg), np.radians(elevation_deg)
    return np.array([np.cos(e) * np.sin(a), np.cos(e) * np.cos(a), np.sin(e)])


def axis_frame(axis: np.ndarray) -> np.ndarray:
    """Rows: axis, a lateral unit vector in the XY plane, and their cross product."""
    e1 = axis / np.linalg.norm(axis)
    e2 = np.cross([0.0, 0.0, 1.0], e1)
    e2 /= np.linalg.norm(e2)
    return np.stack([e1, e2, np.cross(e1, e2)])
