"""The embedded sample hand: a procedural adult right (or left) hand mesh with its skeleton.

No file, download or pxr is needed: :func:`make_sample_hand` builds the hand from a signed
distance function (SDF), polygonises it and returns a :class:`~usdhand.io.asset.HandAsset`.

Conventions
-----------
* Units are centimetres (``meters_per_unit = 0.01``), up axis ``Y``.
* The wrist joint is at the origin and the fingers point along **+Y**.
* ``side="right"``: the palm faces **+Z** and the thumb is on the **+X** side, i.e. a right
  hand held palm toward a viewer on the +Z axis, fingers up, has its thumb on the viewer's
  right. The back of the hand faces -Z, the little finger is at -X.
* ``side="left"`` is the exact mirror image of the right hand across the plane x = 0: x of
  points, normals and joints is negated and the triangle winding is reversed (so normals stay
  outward). UVs are kept as they are (a mirrored texture). Nothing else differs.

Anatomy (right hand, rest pose)
-------------------------------
A forearm stub and a rounded, slightly domed palm slab (8.5 cm wide, 2.7 cm thick, thinning
to ~1.6 cm at the finger webs), thenar and hypothenar eminences, four fingers of three
phalanges each (middle: 4.5, 2.8 and 1.6 cm joint to joint, plus the 0.7 cm rounded tip) and
a thumb with a metacarpal and two phalanges, all made of round cones (tapered capsules,
finger radii 0.9 -> 0.57 cm). The knuckles are spread by +7, +1, -5 and -11 degrees (index
to little) and every finger joint is flexed 4-5 degrees toward the palm; the joints lie on
the (piecewise straight) centre lines. The thumb metacarpal leaves the palm 37 degrees from
the index metacarpal in the palm plane and 38 degrees out of it toward the palm side. Parts
are joined with a polynomial smooth minimum, so junctions are filleted; adjacent fingers
are joined with a small blend only: the webs sit at about 0.37 of the proximal phalanx and
beyond them the fingers are 3-9 mm apart. The middle fingertip joint is 18.4 cm from the
wrist, the skin of the fingertip 19 cm. Volume about 327 cm^3, surface about 447 cm^2.

Joints (``JOINT_NAMES``): ``wrist`` at the centre of the wrist end of the palm (origin);
``<finger>_cmc`` at the base of each metacarpal 1.8-2.2 cm distal of the wrist, and
``thumb_cmc`` on the radial, palm side of the palm near the wrist; ``_mp``, ``_pip``,
``_dip`` (thumb: ``_mp``, ``_ip``) at the joint centres; ``_tip`` at the end of the distal
phalanx, one fingertip radius (0.57-0.78 cm) inside the rounded tip.

Method
------
1. The SDF is sampled on a regular grid, spacing h = min(0.25 cm, the spacing giving about
   twice the requested vertex count), in a narrow band: exact values near the surface,
   coarse signed values farther away. The grid is offset so no flat face lies on a grid
   plane, and values are nudged away from zero.
2. Marching tetrahedra (every cube split into the 6 Kuhn tetrahedra along its main
   diagonal, consistently across cubes) gives the piecewise linear zero set: a closed,
   consistently oriented 2-manifold by construction (genus 0 here). Vertices on grid edges
   are shared by edge key.
3. That mesh is decimated to exactly the requested vertex count by rounds of shortest-edge
   collapses in disjoint stars, each checked for the link condition (so topology is kept:
   genus 0, one component), for turned or folded triangles and for overlong edges, with the
   new vertex projected onto the zero set.
4. Quality is improved by edge flips (max-min angle, nearly planar pairs only), tangential
   relaxation toward the area-weighted star centroid and re-projection onto the zero level
   set (Newton steps along the SDF gradient), with rollback of any vertex whose move would
   fold a triangle. Measured from 1,000 to 200,000 vertices, every triangle ends with a
   minimum angle above 30 degrees (median about 51).

Normals are the normalised SDF gradient at the vertices (smoother than mesh normals). UVs are
a planar projection onto the XY plane split into palm and back: with ``s`` the normalised x
(0 at the little-finger side, 1 at the thumb side of the bounding box) and ``t`` the
normalised y, palm-facing vertices (normal z >= 0 on the right hand) get ``u = s / 2`` and
back-facing ones ``u = 1 - s / 2``; ``v = t``. The two halves meet continuously along the
thumb side; the seam is on the little-finger side.

The output is deterministic (no randomness): the same arguments give bit-identical arrays.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from usdhand.anatomy import FINGERS, JOINT_NAMES, chain
from usdhand.errors import UserError
from usdhand.io.asset import HandAsset

__all__ = ["make_sample_hand", "MIN_VERTICES", "MAX_VERTICES"]

MIN_VERTICES = 1000
MAX_VERTICES = 200000

# --------------------------------------------------------------------------------------------
# SDF primitives: p is (M, 3) float64; each returns (d, g), the signed distance (negative
# inside) and its gradient (M, 3). Gradients are analytic (one-sided at creases of min/max).
# --------------------------------------------------------------------------------------------


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def _round_cone(p: np.ndarray, a: np.ndarray, b: np.ndarray, r1: float, r2: float):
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
    q2 = _dot(perp, perp)                          # |perp|^2 (x2 = q2 l2^2 in iq's notation)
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


def _ellipsoid(p: np.ndarray, centre: np.ndarray, axes: np.ndarray, radii: np.ndarray):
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


def _rounded_box(p: np.ndarray, centre: np.ndarray, half: np.ndarray, r: float):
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


def _culled(p: np.ndarray, centre: np.ndarray, radius: float, fn):
    """Evaluate a primitive exactly near its bounding sphere; farther away use the distance
    to that sphere (a lower bound). Beyond _CULL the primitive no longer changes the hand's
    SDF anywhere within 0.7 cm of the surface (checked against the unculled SDF), so the
    zero set, normals and the near-surface values used by the polygoniser are exact."""
    v = p - centre
    r = np.sqrt(_dot(v, v))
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


def _smin(a, b, k: float):
    """Polynomial smooth minimum (blend radius k) of (d, g) pairs; min(a, b) when |a-b| >= k."""
    (da, ga), (db, gb) = a, b
    h = np.clip(0.5 + 0.5 * (db - da) / k, 0.0, 1.0)
    d = db + (da - db) * h - k * h * (1.0 - h)
    return d, gb + (ga - gb) * h[:, None]


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smoothstep and its derivative."""
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t), 6.0 * t * (1.0 - t) / (e1 - e0)


def _convex_polygon_sdf(x: np.ndarray, y: np.ndarray, poly: np.ndarray):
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


def _dir(in_plane_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit direction: angle from +Y toward +X in the palm plane, then toward +Z (palm side)."""
    a, e = np.radians(in_plane_deg), np.radians(elevation_deg)
    return np.array([np.cos(e) * np.sin(a), np.cos(e) * np.cos(a), np.sin(e)])


def _frame(axis: np.ndarray) -> np.ndarray:
    """Rows: axis, a lateral unit vector in the XY plane, and their cross product."""
    e1 = axis / np.linalg.norm(axis)
    e2 = np.cross([0.0, 0.0, 1.0], e1)
    e2 /= np.linalg.norm(e2)
    return np.stack([e1, e2, np.cross(e1, e2)])


# --------------------------------------------------------------------------------------------
# The hand model (right hand, centimetres)
# --------------------------------------------------------------------------------------------

# finger: MP joint (x, y), spread (deg, toward +X), phalanx lengths (proximal, middle, distal
# to the tip joint), radii at MP, PIP, DIP, tip, metacarpal base (x, y)
_FINGER_TABLE = {
    "index": ((2.95, 9.25), 7.0, (4.0, 2.4, 1.45), (0.88, 0.80, 0.73, 0.67), (1.65, 2.0)),
    "middle": ((0.90, 9.55), 1.0, (4.5, 2.8, 1.60), (0.90, 0.82, 0.75, 0.69), (0.45, 2.2)),
    "ring": ((-1.10, 9.25), -5.0, (4.2, 2.65, 1.50), (0.85, 0.78, 0.71, 0.65), (-0.75, 2.0)),
    "little": ((-3.00, 8.55), -11.0, (3.5, 2.1, 1.35), (0.76, 0.68, 0.62, 0.57), (-1.85, 1.8)),
}
_FINGER_Z = -0.05               # finger centre lines at the MP joints
_FINGER_FLEX = (4.0, 5.0, 4.0)  # rest flexion at MP, PIP, DIP (degrees, toward the palm)

_THUMB_CMC = np.array([2.3, 1.4, 0.45])
_THUMB_DIRS = ((47.0, 38.0), (30.0, 12.0), (20.0, 2.0))  # metacarpal, proximal, distal
_THUMB_LENGTHS = (4.6, 3.2, 1.9)
_THUMB_RADII = (1.05, 0.98, 0.88, 0.78)

_PALM_POLY = np.array([  # inner outline (counter-clockwise); the palm is this offset by 0.9
    (-1.9, 0.6), (2.0, 0.6), (3.35, 4.0), (3.3, 8.7), (1.95, 9.85), (-0.1, 9.85),
    (-2.05, 9.3), (-3.0, 8.4), (-3.3, 4.0)])
_PALM_CORNER = 0.9   # outline corner radius
_PALM_EDGE = 0.6     # rounding of the palm's rim
_PALM_ZC = 0.15      # mid plane of the palm

_K_FINGER_SEG = 0.2      # blends between phalanges of one finger
_K_THUMB_SEG = 0.5       # and of the thumb (its MP joint is bent more)
_K_FINGER_FINGER = 0.4   # blend between adjacent fingers (small: keeps the gaps open)
_K_PALM_FINGER = 0.6
_K_THUMB = 0.9


class _HandModel:
    """SDF and joints of the right sample hand."""

    def __init__(self) -> None:
        self.joints: dict[str, np.ndarray] = {"wrist": np.zeros(3)}
        self.fingers: list[list[tuple[np.ndarray, np.ndarray, float, float]]] = []
        for name in FINGERS[1:]:
            (mx, my), spread, lengths, radii, (cx, cy) = _FINGER_TABLE[name]
            mp = np.array([mx, my, _FINGER_Z])
            d0 = _dir(spread, 0.0)
            pts = [mp]
            flex = 0.0
            for length, f in zip(lengths, _FINGER_FLEX):
                flex += np.radians(f)
                d = np.cos(flex) * d0 + np.sin(flex) * np.array([0.0, 0.0, 1.0])
                pts.append(pts[-1] + length * d)
            cmc = np.array([cx, cy, _FINGER_Z])
            for jn, pos in zip(chain(name), [cmc] + pts):
                self.joints[jn] = pos
            self.fingers.append([(pts[i], pts[i + 1], radii[i], radii[i + 1]) for i in range(3)])
        pts = [_THUMB_CMC]
        for (a, e), length in zip(_THUMB_DIRS, _THUMB_LENGTHS):
            pts.append(pts[-1] + length * _dir(a, e))
        for jn, pos in zip(chain("thumb"), pts):
            self.joints[jn] = pos
        self.thumb = [(pts[i], pts[i + 1], _THUMB_RADII[i], _THUMB_RADII[i + 1]) for i in range(3)]
        mc = pts[1] - pts[0]
        self.thenar = (pts[0] + 0.45 * mc + np.array([-0.2, 0.3, -0.55]), _frame(mc),
                       np.array([2.6, 1.6, 1.05]))
        self.hypothenar = (np.array([-2.9, 4.0, 0.55]), np.eye(3), np.array([1.2, 3.0, 0.95]))
        self.wrist = (np.array([0.0, -1.2, 0.1]), np.array([2.8, 2.0, 1.75]), 1.6)

    # -- the SDF ------------------------------------------------------------------------------

    def _palm(self, p: np.ndarray):
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        d2, g2x, g2y = _convex_polygon_sdf(x, y, _PALM_POLY)
        d2 = d2 - _PALM_CORNER
        # half thickness: 1.35 over the palm, thinning toward the webs and toward the rim
        sy, dsy = _smoothstep(5.0, 10.8, y)
        base, dbase = 1.35 - 0.55 * sy, -0.55 * dsy
        sr, dsr = _smoothstep(0.0, 2.5, -d2)
        dome = 0.8 + 0.2 * sr
        half = base * dome
        dh_dy = dbase * dome
        dh_dd2 = -base * 0.2 * dsr
        re = _PALM_EDGE
        wx = d2 + re
        wy = np.abs(z - _PALM_ZC) - half + re
        gwx = np.stack([g2x, g2y, np.zeros_like(x)], axis=1)
        gwy = np.stack([-dh_dd2 * g2x, -dh_dy - dh_dd2 * g2y, np.sign(z - _PALM_ZC)], axis=1)
        mx, my = np.maximum(wx, 0.0), np.maximum(wy, 0.0)
        out = np.hypot(mx, my)
        d = np.minimum(np.maximum(wx, wy), 0.0) + out - re
        g_in = np.where((wx > wy)[:, None], gwx, gwy)
        g_out = (mx[:, None] * gwx + my[:, None] * gwy) / np.maximum(out, 1e-300)[:, None]
        return d, np.where((out > 0)[:, None], g_out, g_in)

    @staticmethod
    def _digit(p: np.ndarray, segments, k: float):
        d = None
        for a, b, r1, r2 in segments:
            s = _culled(p, 0.5 * (a + b), 0.5 * np.linalg.norm(b - a) + max(r1, r2),
                        lambda q, a=a, b=b, r1=r1, r2=r2: _round_cone(q, a, b, r1, r2))
            d = s if d is None else _smin(d, s, k)
        return d

    def _eval(self, p: np.ndarray):
        core = _smin(self._palm(p), _rounded_box(p, *self.wrist), 1.5)
        for c, axes, radii in (self.hypothenar, self.thenar):
            e = _culled(p, c, float(radii.max()),
                        lambda q, c=c, axes=axes, radii=radii: _ellipsoid(q, c, axes, radii))
            core = _smin(core, e, 1.0)
        fingers = None
        for seg in self.fingers:
            d = self._digit(p, seg, _K_FINGER_SEG)
            fingers = d if fingers is None else _smin(fingers, d, _K_FINGER_FINGER)
        hand = _smin(core, fingers, _K_PALM_FINGER)
        return _smin(hand, self._digit(p, self.thumb, _K_THUMB_SEG), _K_THUMB)

    def sdf_grad(self, p: np.ndarray, chunk: int = 131072) -> tuple[np.ndarray, np.ndarray]:
        """SDF values (M,) and gradients (M, 3) at points (M, 3)."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        if len(p) <= chunk:
            return self._eval(p)
        parts = [self._eval(p[i:i + chunk]) for i in range(0, len(p), chunk)]
        return np.concatenate([d for d, _ in parts]), np.concatenate([g for _, g in parts])

    def sdf(self, p: np.ndarray) -> np.ndarray:
        return self.sdf_grad(p)[0]

    def project(self, p: np.ndarray, steps: int = 2) -> np.ndarray:
        """Newton steps onto the zero level set along the SDF gradient."""
        p = np.array(p, dtype=np.float64)
        for _ in range(steps):
            f, g = self.sdf_grad(p)
            g2 = np.maximum(_dot(g, g), 1e-12)
            p -= (f / g2)[:, None] * g
        return p

    def bounds(self, pad: float) -> tuple[np.ndarray, np.ndarray]:
        centres, radii = [], []
        for seg in self.fingers + [self.thumb]:
            for a, b, r1, r2 in seg:
                centres += [a, b]
                radii += [r1, r2]
        for c, _, r in (self.thenar, self.hypothenar):
            centres.append(c)
            radii.append(r.max())
        c, half, _ = self.wrist
        centres += [c - half, c + half]
        radii += [0.0, 0.0]
        poly = np.concatenate([_PALM_POLY, np.full((len(_PALM_POLY), 1), _PALM_ZC)], axis=1)
        centres += list(poly)
        radii += [_PALM_CORNER + 1.35] * len(poly)
        c = np.array(centres)
        r = np.array(radii)[:, None]
        return (c - r).min(axis=0) - pad, (c + r).max(axis=0) + pad


# --------------------------------------------------------------------------------------------
# Grid sampling and marching tetrahedra
# --------------------------------------------------------------------------------------------

_BLOCK = 4


def _sample_grid(model: _HandModel, h: float) -> tuple[np.ndarray, np.ndarray]:
    """SDF on a regular grid of spacing h (exact near the surface, signed far away)."""
    lo, hi = model.bounds(pad=3.0 * h)
    lo = lo - np.array([0.137, 0.291, 0.419]) * h   # keep flat faces off the grid planes
    B = _BLOCK
    nb = np.ceil((hi - lo) / (B * h)).astype(int) + 1
    # block centres (coarse samples)
    ax = [lo[i] + (np.arange(nb[i]) * B + 0.5 * (B - 1)) * h for i in range(3)]
    cg = np.stack(np.meshgrid(*ax, indexing="ij"), axis=-1).reshape(-1, 3)
    fc = model.sdf(cg).reshape(nb)
    # a block is near when its centre is closer than its half diagonal (x1.5 for the
    # approximate parts of the SDF) plus one cell
    near = np.abs(fc) < 1.5 * (0.5 * np.sqrt(3.0) * (B - 1) * h) + h
    f = np.repeat(np.repeat(np.repeat(fc, B, 0), B, 1), B, 2)
    bi = np.argwhere(near)
    loc = np.stack(np.meshgrid(np.arange(B), np.arange(B), np.arange(B), indexing="ij"),
                   axis=-1).reshape(-1, 3)
    idx = (bi[:, None, :] * B + loc[None, :, :]).reshape(-1, 3)
    f[idx[:, 0], idx[:, 1], idx[:, 2]] = model.sdf(lo + idx * h)
    # no exact zeros (and no values so small that two crossings could coincide)
    tiny = 1e-6 * h
    f = np.where(np.abs(f) < tiny, np.where(f < 0, -tiny, tiny), f)
    return f, lo


def _kuhn_tets() -> list[tuple[int, int, int, int]]:
    """The 6 positively oriented tetrahedra of a cube along its 0-7 diagonal (corner ids
    c = dx + 2 dy + 4 dz)."""
    tets = []
    perms = [(0, 1, 2, 1), (0, 2, 1, -1), (1, 0, 2, -1), (1, 2, 0, 1), (2, 0, 1, 1), (2, 1, 0, -1)]
    for a, b, _, sign in perms:
        v1 = 1 << a
        v2 = v1 | (1 << b)
        tets.append((0, v1, v2, 7) if sign > 0 else (0, v2, v1, 7))
    return tets


_EVEN = {(0, 1, 2, 3), (1, 0, 3, 2), (2, 3, 0, 1), (3, 2, 1, 0), (0, 2, 3, 1), (0, 3, 1, 2),
         (1, 2, 0, 3), (1, 3, 2, 0), (2, 0, 1, 3), (2, 1, 3, 0), (3, 0, 2, 1), (3, 1, 0, 2)}


def _case_tables() -> tuple[dict[int, list], dict[int, tuple]]:
    """Triangles per inside-mask of a positive tetrahedron, as local edges (i, j).

    Single triangles are oriented with the normal pointing from the inside vertices to the
    outside ones. 2-2 cases return (ik, il, jl, jk): the outward quad, split later."""
    single: dict[int, list] = {}
    quads: dict[int, tuple] = {}
    for mask in range(1, 15):
        ins = [i for i in range(4) if mask >> i & 1]
        outs = [i for i in range(4) if not mask >> i & 1]
        if len(ins) in (1, 3):
            lone = ins[0] if len(ins) == 1 else outs[0]
            perm = next(q for q in sorted(_EVEN) if q[0] == lone)
            tri = [(lone, perm[1]), (lone, perm[2]), (lone, perm[3])]
            if len(ins) == 3:
                tri = tri[::-1]
            single[mask] = tri
        else:
            i, j = ins
            k, m = outs
            if (i, j, k, m) not in _EVEN:
                k, m = m, k
            quads[mask] = ((i, k), (i, m), (j, m), (j, k))
    return single, quads


def _marching_tets(f: np.ndarray, lo: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero set of the grid values f (no zeros; positive on the border) as (vertices,
    outward triangles): one vertex per sign-changing Kuhn edge, linear interpolation."""
    nx, ny, nz = f.shape
    ntot = nx * ny * nz
    inside = f < 0
    corners = [(c & 1, c >> 1 & 1, c >> 2 & 1) for c in range(8)]
    sl = [inside[dx:nx - 1 + dx, dy:ny - 1 + dy, dz:nz - 1 + dz] for dx, dy, dz in corners]
    any_in = np.logical_or.reduce(sl)
    all_in = np.logical_and.reduce(sl)
    ci, cj, ck = np.nonzero(any_in & ~all_in)
    base = (ci * ny + cj) * nz + ck
    off = np.array([(dx * ny + dy) * nz + dz for dx, dy, dz in corners])
    fl = f.reshape(-1)
    single, quads = _case_tables()
    keys = []

    def edge_key(ga, gb):
        return np.minimum(ga, gb) * ntot + np.maximum(ga, gb)

    def position(g):
        k = g % nz
        j = (g // nz) % ny
        i = g // (ny * nz)
        return lo + np.stack([i, j, k], axis=-1) * h

    for tet in _kuhn_tets():
        gid = base[:, None] + off[list(tet)][None, :]      # (M, 4) grid ids
        vals = fl[gid]
        mask = ((vals < 0) * (1 << np.arange(4))).sum(axis=1)
        for m, tri in single.items():
            rows = np.nonzero(mask == m)[0]
            if rows.size:
                g = gid[rows]
                keys.append(np.stack([edge_key(g[:, a], g[:, b]) for a, b in tri], axis=1))
        for m, quad in quads.items():
            rows = np.nonzero(mask == m)[0]
            if not rows.size:
                continue
            g = gid[rows]
            v = vals[rows]
            ek = [edge_key(g[:, a], g[:, b]) for a, b in quad]
            # crossing points, to split the quad along its shorter diagonal
            pts = []
            for a, b in quad:
                t = v[:, a] / (v[:, a] - v[:, b])
                pa, pb = position(g[:, a]), position(g[:, b])
                pts.append(pa + t[:, None] * (pb - pa))
            d02 = np.einsum("ij,ij->i", pts[0] - pts[2], pts[0] - pts[2])
            d13 = np.einsum("ij,ij->i", pts[1] - pts[3], pts[1] - pts[3])
            use02 = (d02 <= d13)[:, None]
            # outward quad (e0, e1, e2, e3): split along e0-e2 or along e1-e3
            t1 = np.where(use02, np.stack([ek[0], ek[1], ek[2]], 1),
                          np.stack([ek[0], ek[1], ek[3]], 1))
            t2 = np.where(use02, np.stack([ek[0], ek[2], ek[3]], 1),
                          np.stack([ek[1], ek[2], ek[3]], 1))
            keys += [t1, t2]
    tri_keys = np.concatenate(keys)
    ukeys, inverse = np.unique(tri_keys.reshape(-1), return_inverse=True)
    tris = inverse.reshape(-1, 3).astype(np.int64)
    ga, gb = ukeys // ntot, ukeys % ntot
    fa, fb = fl[ga], fl[gb]
    t = fa / (fa - fb)
    pa, pb = position(ga), position(gb)
    verts = pa + t[:, None] * (pb - pa)
    return verts, tris


# --------------------------------------------------------------------------------------------
# Mesh processing (closed, oriented triangle meshes)
# --------------------------------------------------------------------------------------------


class _Topo:
    """Half-edge pairing and vertex stars of a closed manifold triangle mesh."""

    def __init__(self, tris: np.ndarray, n: int) -> None:
        self.n = n
        self.tris = tris
        src = tris.reshape(-1)                      # half-edge 3t+j: tris[t,j] -> tris[t,j+1]
        dst = tris[:, [1, 2, 0]].reshape(-1)
        opp = tris[:, [2, 0, 1]].reshape(-1)
        key = np.minimum(src, dst) * n + np.maximum(src, dst)
        order = np.argsort(key, kind="stable")
        h0, h1 = order[0::2], order[1::2]
        if len(order) % 2 or not np.array_equal(key[h0], key[h1]):
            raise RuntimeError("mesh is not a closed manifold")
        self.a, self.b = src[h0], dst[h0]           # edge a->b as in triangle t0
        self.c, self.d = opp[h0], opp[h1]           # opposite vertices in t0, t1
        self.t0, self.t1 = h0 // 3, h1 // 3
        self.keys = key[h0]                         # sorted
        # stars: the half-edges leaving each vertex (one per neighbour and per triangle)
        by_src = np.argsort(src, kind="stable")
        self.ptr = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n))])
        self.nbr = dst[by_src]                      # neighbours, grouped by vertex
        self.star = by_src // 3                     # incident triangles, grouped by vertex
        self.valence = np.diff(self.ptr)

    def gather(self, verts: np.ndarray, table: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(owner, item) pairs: table entries (nbr or star) of each of verts."""
        deg = self.valence[verts]
        owner = np.repeat(np.arange(len(verts)), deg)
        start = np.repeat(self.ptr[verts] - np.cumsum(deg) + deg, deg)
        return owner, table[start + np.arange(len(owner))]

    def has_edge(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        k = np.minimum(u, v) * self.n + np.maximum(u, v)
        i = np.clip(np.searchsorted(self.keys, k), 0, len(self.keys) - 1)
        return self.keys[i] == k


def _unit_rows(v: np.ndarray) -> np.ndarray:
    n = np.sqrt(_dot(v, v))[:, None]
    return v / np.where(n > 0, n, 1.0)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                     a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _tri_normals(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    a = p[t[:, 0]]
    return _cross(p[t[:, 1]] - a, p[t[:, 2]] - a)


def _corner_min_angle(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Smallest interior angle (radians) of triangles with corners x, y, z (rows)."""
    m = None
    for q0, q1, q2 in ((x, y, z), (y, z, x), (z, x, y)):
        u1, u2 = q1 - q0, q2 - q0
        cs = _dot(u1, u2) / np.maximum(np.sqrt(_dot(u1, u1) * _dot(u2, u2)), 1e-300)
        ang = np.arccos(np.clip(cs, -1.0, 1.0))
        m = ang if m is None else np.minimum(m, ang)
    return m


def _min_angles(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Smallest interior angle of each triangle (radians)."""
    return _corner_min_angle(p[t[:, 0]], p[t[:, 1]], p[t[:, 2]])


def _group_min(item: np.ndarray, value: np.ndarray, n_items: int) -> np.ndarray:
    """best[i] = min of value over pairs with item i (int64 values >= 0; max int if none)."""
    big = np.iinfo(np.int64).max
    best = np.full(n_items, big, dtype=np.int64)
    if not len(item):
        return best
    span = int(value.max()) + 1
    comb = np.sort(item.astype(np.int64) * span + value)
    it = comb // span
    first = np.concatenate([[True], it[1:] != it[:-1]])
    best[it[first]] = comb[first] % span
    return best


def _independent(row: np.ndarray, item: np.ndarray, prio: np.ndarray, n_items: int,
                 rounds: int = 6) -> np.ndarray:
    """Candidates (lower prio first) whose item sets are pairwise disjoint, chosen greedily in
    parallel rounds. row/item list the (candidate, item) pairs. Returns a boolean mask."""
    ncand = len(prio)
    chosen = np.zeros(ncand, dtype=bool)
    alive = np.ones(ncand, dtype=bool)
    locked = np.zeros(n_items, dtype=bool)
    for _ in range(rounds):
        live = alive[row]
        if not live.any():
            break
        r, it = row[live], item[live]
        best = _group_min(it, prio[r], n_items)
        lose = np.zeros(ncand, dtype=bool)
        lose[r[best[it] != prio[r]]] = True
        win = alive & ~lose
        chosen |= win
        locked[item[win[row]]] = True
        hit = np.zeros(ncand, dtype=bool)
        hit[row[locked[item]]] = True
        alive &= ~hit
    return chosen


class _Remesher:
    def __init__(self, model: _HandModel, verts: np.ndarray, tris: np.ndarray) -> None:
        self.model = model
        self.p = verts
        self.t = tris

    # -- edge collapse -----------------------------------------------------------------------

    def collapse_pass(self, thr: float, max_len: float, budget: int) -> int:
        """Collapse edges shorter than thr (shortest first) to their midpoints, in disjoint
        stars; rejects collapses that break the link condition, turn a triangle by more than
        60 degrees, nearly degenerate one or create an edge longer than max_len."""
        p, t = self.p, self.t
        n = len(p)
        topo = _Topo(t, n)
        ea, eb = topo.a, topo.b
        dv = p[ea] - p[eb]
        length = np.sqrt(_dot(dv, dv))
        cand = np.nonzero(length < thr)[0]
        if not cand.size:
            return 0
        cand = cand[np.argsort(length[cand], kind="stable")][: max(n // 2, 16)]
        u, v = ea[cand], eb[cand]
        # link condition: u and v share exactly the two opposite vertices
        own, w = topo.gather(u, topo.nbr)
        common = np.bincount(own, weights=topo.has_edge(v[own], w), minlength=len(cand))
        ok = common == 2
        cand, u, v = cand[ok], u[ok], v[ok]
        if not cand.size:
            return 0
        # disjoint stars (no triangle touched by two collapses), shortest edges first
        ou, tu = topo.gather(u, topo.star)
        ov, tv_ = topo.gather(v, topo.star)
        row = np.concatenate([ou, ov])
        tri = np.concatenate([tu, tv_])
        chosen = _independent(row, tri, np.arange(len(cand), dtype=np.int64), len(t))
        idx = np.nonzero(chosen)[0]
        cand, u, v = cand[idx], u[idx], v[idx]
        # the new vertex: the edge midpoint, moved onto the zero set by one Newton step
        mid = 0.5 * (p[u] + p[v])
        f, g = self.model.sdf_grad(mid)
        newp = mid - (f / np.maximum(_dot(g, g), 1e-12))[:, None] * g
        gn = _unit_rows(g)
        remap_c = np.full(len(chosen), -1)
        remap_c[idx] = np.arange(len(idx))
        sel = chosen[row]
        row, tri = remap_c[row[sel]], tri[sel]
        keep = (tri != topo.t0[cand][row]) & (tri != topo.t1[cand][row])
        r, tk = row[keep], tri[keep]               # surviving star triangles (one endpoint)
        tvx = t[tk]
        moved = (tvx == u[r][:, None]) | (tvx == v[r][:, None])
        q0, q1, q2 = (np.where(moved[:, j, None], newp[r], p[tvx[:, j]]) for j in range(3))
        p0, p1, p2 = p[tvx[:, 0]], p[tvx[:, 1]], p[tvx[:, 2]]
        old = _cross(p1 - p0, p2 - p0)
        new = _cross(q1 - q0, q2 - q0)
        on, nn = np.sqrt(_dot(old, old)), np.sqrt(_dot(new, new))
        # a triangle may turn by at most 60 degrees (unless it was degenerate: its normal
        # then means nothing) and must stay within 70 degrees of the surface normal
        turned = (_dot(old, new) < 0.5 * on * nn) & (on > 1e-4 * thr * thr)
        folded = _dot(new, gn[r]) < 0.34 * nn
        e2 = np.maximum.reduce([_dot(q1 - q0, q1 - q0), _dot(q2 - q1, q2 - q1),
                                _dot(q0 - q2, q0 - q2)])
        bad_pair = turned | folded | (nn < 1e-6 * thr * thr) | (e2 > max_len * max_len)
        bad = np.zeros(len(cand), dtype=bool)
        bad[r[bad_pair]] = True
        idx = np.nonzero(~bad)[0][:budget]
        if not idx.size:
            return 0
        u, v = u[idx], v[idx]
        pnew = p.copy()
        pnew[v] = newp[idx]
        remap = np.arange(n)
        remap[u] = v
        dead = np.zeros(len(t), dtype=bool)
        dead[topo.t0[cand[idx]]] = True
        dead[topo.t1[cand[idx]]] = True
        t2 = remap[t[~dead]]
        alive = np.ones(n, dtype=bool)
        alive[u] = False
        newid = np.cumsum(alive) - 1
        self.p = pnew[alive]
        self.t = newid[t2]
        return len(idx)

    # -- edge flips ----------------------------------------------------------------------------

    def flip_pass(self) -> int:
        """Flip edges whose flip raises the smaller minimum angle of the two triangles, where
        the two triangles are nearly coplanar (a max-min, i.e. Delaunay-like, improvement)."""
        p, t = self.p, self.t
        n = len(p)
        topo = _Topo(t, n)
        a, b, c, d = topo.a, topo.b, topo.c, topo.d
        pa, pb, pc, pd = p[a], p[b], p[c], p[d]
        before = np.minimum(_corner_min_angle(pa, pb, pc), _corner_min_angle(pb, pa, pd))
        after = np.minimum(_corner_min_angle(pa, pd, pc), _corner_min_angle(pd, pb, pc))
        n0 = _unit_rows(_cross(pb - pa, pc - pa))
        n1 = _unit_rows(_cross(pa - pb, pd - pb))
        m0 = _unit_rows(_cross(pd - pa, pc - pa))
        m1 = _unit_rows(_cross(pb - pd, pc - pd))
        flat = _dot(n0, n1) > np.cos(np.radians(25.0))
        navg = n0 + n1
        agree = (_dot(m0, navg) > 0.9) & (_dot(m1, navg) > 0.9)
        val = topo.valence
        cand = np.nonzero((after > before + 1e-3) & flat & agree
                          & (val[a] > 3) & (val[b] > 3) & (c != d))[0]
        if not cand.size:
            return 0
        cand = cand[~topo.has_edge(c[cand], d[cand])]
        if not cand.size:
            return 0
        cand = cand[np.argsort(before[cand] - after[cand], kind="stable")]
        prio = np.arange(len(cand), dtype=np.int64)
        row = np.repeat(np.arange(len(cand)), 4)
        item = np.stack([a[cand], b[cand], c[cand], d[cand]], 1).reshape(-1)
        # disjoint vertex sets: no shared triangles, no vertex losing two edges, and no two
        # flips creating the same edge
        e = cand[_independent(row, item, prio, n)]
        if not e.size:
            return 0
        t = t.copy()
        t[topo.t0[e]] = np.stack([a[e], d[e], c[e]], 1)
        t[topo.t1[e]] = np.stack([d[e], b[e], c[e]], 1)
        self.t = t
        return len(e)

    # -- tangential relaxation ------------------------------------------------------------------

    def relax(self, iterations: int = 1, lam: float = 0.6) -> None:
        """Move vertices toward the area-weighted centroid of their star, in the tangent plane
        of the SDF, then back onto the zero set (one Newton step); moves that would fold or
        nearly collapse a triangle are rolled back."""
        model = self.model
        t = self.t
        n = len(self.p)
        vt = sp.csr_matrix((np.ones(3 * len(t)), (t.reshape(-1), np.repeat(np.arange(len(t)), 3))),
                           shape=(n, len(t)))
        for _ in range(iterations):
            p = self.p
            fn = _tri_normals(p, t)
            area = np.sqrt(_dot(fn, fn))
            cen = p[t].mean(axis=1)
            target = (vt @ (cen * area[:, None])) / np.maximum(vt @ area, 1e-300)[:, None]
            _, g = model.sdf_grad(p)
            nrm = _unit_rows(g)
            delta = target - p
            delta -= _dot(delta, nrm)[:, None] * nrm
            q = model.project(p + lam * delta, steps=1)
            # reference: the smooth surface normal over each triangle
            ref = _unit_rows(nrm[t[:, 0]] + nrm[t[:, 1]] + nrm[t[:, 2]])
            tiny = 1e-3 * area.mean()
            for _ in range(10):
                nq = _tri_normals(q, t)
                aq = np.sqrt(_dot(nq, nq))
                bad = (_dot(nq, ref) < 0.34 * aq) | ((aq < tiny) & (aq < area))
                if not bad.any():
                    break
                verts = np.unique(t[bad])
                q[verts] = p[verts]
            else:
                q = p
            self.p = q


def _target_spacing(area: float, nverts: int) -> float:
    """Edge length of an equilateral mesh with nverts vertices (2 nverts faces) on area."""
    return float(np.sqrt(4.0 * area / (np.sqrt(3.0) * 2.0 * nverts)))


def _surface_area(p: np.ndarray, t: np.ndarray) -> float:
    return float(0.5 * np.linalg.norm(_tri_normals(p, t), axis=1).sum())


def _largest_component(p: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = len(p)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]]])
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    ncomp, labels = sp.csgraph.connected_components(g, directed=False)
    if ncomp == 1:
        return p, t
    big = np.argmax(np.bincount(labels))
    keep_v = labels == big
    keep_t = keep_v[t[:, 0]]
    newid = np.cumsum(keep_v) - 1
    return p[keep_v], newid[t[keep_t]]


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------

# Grid spacing of the marching-tetrahedra mesh: fine enough to resolve the finger gaps, and
# at least about twice as many vertices as requested (decimation then removes the slivers).
_H_MAX = 0.25
_MT_DENSITY = 4.22     # marching-tetrahedra vertices per h^2 of surface (Kuhn grid, measured)
_AREA_ESTIMATE = 447.0  # cm^2, surface of the sample hand (measured)


def _generate(vertices: int) -> tuple[_HandModel, np.ndarray, np.ndarray]:
    model = _HandModel()
    h = min(_H_MAX, float(np.sqrt(_MT_DENSITY * _AREA_ESTIMATE / (2.0 * vertices))))
    f, lo = _sample_grid(model, h)
    p, t = _marching_tets(f, lo, h)
    p, t = _largest_component(p, t)
    p = model.project(p, steps=1)
    mesh = _Remesher(model, p, t)
    area = _surface_area(mesh.p, mesh.t)
    L = _target_spacing(area, vertices)
    thr = 0.5 * L
    passes = 0
    while len(mesh.p) > vertices:
        excess = len(mesh.p) - vertices
        done = mesh.collapse_pass(thr, max(4.0 / 3.0 * L, 1.6 * thr), excess)
        passes += 1
        if done < 0.01 * len(mesh.p) and done < excess:
            thr *= 1.15
        if passes % 4 == 0:
            mesh.flip_pass()
            mesh.relax(1)
        if passes > 400:
            raise RuntimeError("sample hand decimation did not converge")
    for _ in range(4):
        mesh.flip_pass()
        mesh.relax(1)
    mesh.flip_pass()
    return model, model.project(mesh.p, steps=2), mesh.t


def _uvs(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    lo, hi = points.min(axis=0), points.max(axis=0)
    s = (points[:, 0] - lo[0]) / (hi[0] - lo[0])
    v = (points[:, 1] - lo[1]) / (hi[1] - lo[1])
    u = np.where(normals[:, 2] >= 0.0, 0.5 * s, 1.0 - 0.5 * s)
    return np.clip(np.stack([u, v], axis=1), 0.0, 1.0)


def make_sample_hand(vertices: int = 7500, side: str = "right") -> HandAsset:
    """Generate the sample hand with exactly ``vertices`` vertices (2 vertices - 4 triangles).

    Parameters
    ----------
    vertices : target vertex count, in [1000, 200000] (the paper's hand has 7,524).
    side : ``"right"`` or ``"left"`` (the exact mirror image of the right hand in x).

    Returns
    -------
    HandAsset in centimetres (``meters_per_unit=0.01``), Y up, wrist at the origin, fingers
    along +Y; for the right hand the palm faces +Z and the thumb is at +X. Triangles only, a
    closed 2-manifold of genus 0 with outward orientation; per-vertex SDF normals and UVs;
    the 25 canonical joints; no joint matrices and no skin weights.
    """
    if isinstance(vertices, bool) or not isinstance(vertices, (int, np.integer)):
        raise UserError(f"vertices must be an integer, got {vertices!r}")
    vertices = int(vertices)
    if not MIN_VERTICES <= vertices <= MAX_VERTICES:
        raise UserError(f"vertices must be between {MIN_VERTICES} and {MAX_VERTICES}, "
                        f"got {vertices}")
    if side not in ("right", "left"):
        raise UserError(f"side must be 'right' or 'left', got {side!r}")
    model, points, tris = _generate(vertices)
    _, g = model.sdf_grad(points)
    normals = _unit_rows(g)
    uvs = _uvs(points, normals)
    joints = np.array([model.joints[name] for name in JOINT_NAMES], dtype=np.float64)
    if side == "left":
        flip = np.array([-1.0, 1.0, 1.0])
        points = points * flip
        normals = normals * flip
        joints = joints * flip
        tris = tris[:, [0, 2, 1]]
    tris = np.ascontiguousarray(tris, dtype=np.int64)
    return HandAsset(
        points=np.ascontiguousarray(points, dtype=np.float64),
        face_counts=np.full(len(tris), 3, dtype=np.int64),
        face_indices=tris.reshape(-1),
        joint_positions=joints,
        normals=np.ascontiguousarray(normals, dtype=np.float64),
        uvs=uvs,
        joint_matrices=None,
        skin_indices=None,
        skin_weights=None,
        side=side,
        meters_per_unit=0.01,
        up_axis="Y",
        name="SampleHand",
        source="sample",
    )
