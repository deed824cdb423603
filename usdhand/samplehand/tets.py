"""Sampling the hand's signed distance on a grid and polygonising its zero set by marching
tetrahedra (Kuhn split of each cube): a closed, consistently oriented 2-manifold."""
from __future__ import annotations

import numpy as np

from usdhand.samplehand.shape import HandModel

_BLOCK = 4


def sample_grid(model: HandModel, h: float) -> tuple[np.ndarray, np.ndarray]:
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


def marching_tets(f: np.ndarray, lo: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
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
