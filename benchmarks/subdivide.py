"""Flat k-split subdivision of a skinned hand asset, for benchmarks at a chosen vertex count.

Each triangle is split into k^2 by a lattice on its three edges; corner, edge and interior
lattice points are shared between the triangles that share them (seam duplicates stay
duplicates, as in the input). New points lie on the input's triangles (no smoothing: the
benchmarks measure cost, not looks); their skin weights are the barycentric blend of the
corners' weights, kept to the input's number of influences and renormalized, and their
normals (when the input has them) the corners' normals blended and normalized.
"""
from __future__ import annotations

import dataclasses

import numpy as np


def split_count(asset, k: int) -> int:
    """Vertices of :func:`subdivide` at ``k`` (without building it)."""
    tris = asset.triangles
    edges = np.unique(np.sort(tris[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    return len(asset.points) + len(edges) * (k - 1) + len(tris) * (k - 1) * (k - 2) // 2


def split_for(asset, target: int) -> int:
    """The k whose vertex count is nearest ``target`` (at least 1)."""
    return min(range(1, 33), key=lambda k: abs(split_count(asset, k) - target))


def subdivide(asset, k: int):
    """The asset with every triangle split into k^2 (a new HandAsset; UVs dropped: the rig
    does not need them)."""
    tris = np.asarray(asset.triangles, dtype=np.int64)
    n = len(asset.points)
    # lattice points (i, j) of a triangle (a, b, c): barycentric (k - i - j, i, j) / k
    lattice = [(i, j) for i in range(k + 1) for j in range(k + 1 - i)]
    edge_ids: dict[tuple[int, int, int], int] = {}
    bary_rows, corner_rows = [], []  # per new point: weights and corner ids (3)
    next_id = n
    ids = np.empty((len(tris), len(lattice)), dtype=np.int64)
    for t, (a, b, c) in enumerate(tris):
        corners = (a, b, c)
        for slot, (i, j) in enumerate(lattice):
            w = (k - i - j, i, j)
            nonzero = [m for m in range(3) if w[m]]
            if len(nonzero) == 1:  # a corner
                ids[t, slot] = corners[nonzero[0]]
                continue
            if len(nonzero) == 2:  # on an edge: shared with the neighbour, keyed canonically
                p, q = (corners[m] for m in nonzero)
                wp = w[nonzero[0]]
                key = (p, q, wp) if p < q else (q, p, k - wp)
                if key in edge_ids:
                    ids[t, slot] = edge_ids[key]
                    continue
                edge_ids[key] = next_id
            ids[t, slot] = next_id
            bary_rows.append(np.array(w, dtype=np.float64) / k)
            corner_rows.append(corners)
            next_id += 1
    bary, corner = np.array(bary_rows), np.array(corner_rows, dtype=np.int64)
    points = np.concatenate([asset.points, np.einsum("pk,pkd->pd", bary, asset.points[corner])])
    index = {ij: s for s, ij in enumerate(lattice)}
    faces = []
    for i in range(k):
        for j in range(k - i):
            faces.append((index[(i, j)], index[(i + 1, j)], index[(i, j + 1)]))
            if i + j < k - 1:
                faces.append((index[(i + 1, j)], index[(i + 1, j + 1)], index[(i, j + 1)]))
    new_tris = ids[:, np.array(faces)].reshape(-1, 3)
    normals = None
    if asset.normals is not None:
        blend = np.einsum("pk,pkd->pd", bary, asset.normals[corner])
        blend /= np.maximum(np.linalg.norm(blend, axis=1, keepdims=True), 1e-12)
        normals = np.concatenate([asset.normals, blend])
    changes = {"points": points, "face_counts": np.full(len(new_tris), 3, dtype=np.int64),
               "face_indices": new_tris.reshape(-1), "normals": normals, "uvs": None}
    if asset.skin_indices is not None:
        changes["skin_indices"], changes["skin_weights"] = _blend_skin(
            asset.skin_indices, asset.skin_weights, bary, corner)
    return dataclasses.replace(asset, **changes)


def _blend_skin(indices: np.ndarray, weights: np.ndarray, bary: np.ndarray,
                corner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Skin influences of the input points followed by the new points' blends (dense over
    the joints, the K largest kept, renormalized)."""
    n, per = indices.shape
    joints = int(indices.max()) + 1
    dense = np.zeros((n, joints))
    np.add.at(dense, (np.repeat(np.arange(n), per), indices.reshape(-1)), weights.reshape(-1))
    blend = np.einsum("pk,pkj->pj", bary, dense[corner])
    top = np.argsort(-blend, axis=1)[:, :per]
    w = np.take_along_axis(blend, top, axis=1)
    w /= w.sum(axis=1, keepdims=True)
    return (np.concatenate([indices, top]).astype(indices.dtype),
            np.concatenate([weights, w]).astype(weights.dtype))
