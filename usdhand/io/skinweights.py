"""Skin weights of an imported hand moved onto the 25 canonical joints (no pxr).

The glTF and UsdSkel importers read influences on the file's own joints; weight on a joint
that is not a hand joint goes to its nearest mapped ancestor, else the wrist. The result is
renormalized per vertex and stored compactly, heaviest first: ``(N, K)`` indices into
:data:`usdhand.anatomy.JOINT_NAMES` and weights, K the largest count of non-zero influences
of a vertex.
"""
from __future__ import annotations

import warnings

import numpy as np

from usdhand.anatomy import JOINT_NAMES


def nearest_hand_joints(parents: np.ndarray, canonical: np.ndarray) -> np.ndarray:
    """Canonical joint index of every source joint: its own (``canonical[i] >= 0``), else its
    nearest ancestor's (``parents[i]``, -1 at a root), else the wrist (0). Linear time: each
    joint's chain is walked once."""
    parents = np.asarray(parents, dtype=np.int64)
    canonical = np.asarray(canonical, dtype=np.int64)
    out = np.full(len(parents), -1, dtype=np.int64)
    done = np.zeros(len(parents), dtype=bool)
    for i in range(len(parents)):
        path, a = [], i
        while a != -1 and canonical[a] < 0 and not done[a]:
            path.append(a)
            a = int(parents[a])
        value = 0 if a == -1 else (int(canonical[a]) if canonical[a] >= 0 else int(out[a]))
        for p in path:
            out[p], done[p] = value, True
        if canonical[i] >= 0:
            out[i], done[i] = int(canonical[i]), True
    return out


def dense_weights(indices: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(N, K) canonical joint indices and weights -> (N, 25) summed weights per canonical
    joint (negative weights count as 0)."""
    n, k = indices.shape
    dense = np.zeros((n, len(JOINT_NAMES)))
    w = np.where(weights > 0, weights, 0.0)
    np.add.at(dense, (np.repeat(np.arange(n), k), indices.reshape(-1)), w.reshape(-1))
    return dense


def normalize(dense: np.ndarray, empty_message: str, stacklevel: int = 2) -> np.ndarray:
    """``dense`` (N, 25) with rows summing to 1, in place; rows with no weight are bound to
    the wrist with one warning, ``empty_message.format(count)``."""
    total = dense.sum(axis=1)
    empty = total <= 0
    if empty.any():
        warnings.warn(empty_message.format(int(empty.sum())), stacklevel=stacklevel + 1)
        dense[empty, 0] = 1.0
        total = dense.sum(axis=1)
    dense /= total[:, None]
    return dense


def compact_weights(dense: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, J) weights -> (N, K) indices/weights, heaviest first, K = max non-zero per vertex."""
    k = max(int((dense > 0).sum(axis=1).max(initial=0)), 1)
    order = np.argsort(-dense, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(dense, order, axis=1)
    order = np.where(w > 0, order, 0)
    return order.astype(np.int32), w
