"""Remeshing the polygonised hand (closed, oriented triangle meshes): shortest-edge
collapses to the requested vertex count, edge flips, relaxation and re-projection."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from usdhand.samplehand.sdf import dot
from usdhand.samplehand.shape import HandModel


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


def unit_rows(v: np.ndarray) -> np.ndarray:
    n = np.sqrt(dot(v, v))[:, None]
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
        cs = dot(u1, u2) / np.maximum(np.sqrt(dot(u1, u1) * dot(u2, u2)), 1e-300)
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


class Remesher:
    def __init__(self, model: HandModel, verts: np.ndarray, tris: np.ndarray) -> None:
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
        length = np.sqrt(dot(dv, dv))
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
        newp = mid - (f / np.maximum(dot(g, g), 1e-12))[:, None] * g
        gn = unit_rows(g)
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
        on, nn = np.sqrt(dot(old, old)), np.sqrt(dot(new, new))
        # a triangle may turn by at most 60 degrees (unless it was degenerate: its normal
        # then means nothing) and must stay within 70 degrees of the surface normal
        turned = (dot(old, new) < 0.5 * on * nn) & (on > 1e-4 * thr * thr)
        folded = dot(new, gn[r]) < 0.34 * nn
        e2 = np.maximum.reduce([dot(q1 - q0, q1 - q0), dot(q2 - q1, q2 - q1),
                                dot(q0 - q2, q0 - q2)])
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
        n0 = unit_rows(_cross(pb - pa, pc - pa))
        n1 = unit_rows(_cross(pa - pb, pd - pb))
        m0 = unit_rows(_cross(pd - pa, pc - pa))
        m1 = unit_rows(_cross(pb - pd, pc - pd))
        flat = dot(n0, n1) > np.cos(np.radians(25.0))
        navg = n0 + n1
        agree = (dot(m0, navg) > 0.9) & (dot(m1, navg) > 0.9)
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
            area = np.sqrt(dot(fn, fn))
            cen = p[t].mean(axis=1)
            target = (vt @ (cen * area[:, None])) / np.maximum(vt @ area, 1e-300)[:, None]
            _, g = model.sdf_grad(p)
            nrm = unit_rows(g)
            delta = target - p
            delta -= dot(delta, nrm)[:, None] * nrm
            q = model.project(p + lam * delta, steps=1)
            # reference: the smooth surface normal over each triangle
            ref = unit_rows(nrm[t[:, 0]] + nrm[t[:, 1]] + nrm[t[:, 2]])
            tiny = 1e-3 * area.mean()
            for _ in range(10):
                nq = _tri_normals(q, t)
                aq = np.sqrt(dot(nq, nq))
                bad = (dot(nq, ref) < 0.34 * aq) | ((aq < tiny) & (aq < area))
                if not bad.any():
                    break
                verts = np.unique(t[bad])
                q[verts] = p[verts]
            else:
                q = p
            self.p = q


def target_spacing(area: float, nverts: int) -> float:
    """Edge length of an equilateral mesh with nverts vertices (2 nverts faces) on area."""
    return float(np.sqrt(4.0 * area / (np.sqrt(3.0) * 2.0 * nverts)))


def surface_area(p: np.ndarray, t: np.ndarray) -> float:
    return float(0.5 * np.linalg.norm(_tri_normals(p, t), axis=1).sum())


def largest_component(p: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
