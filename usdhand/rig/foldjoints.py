"""The finger joints a hand folds at, in rest terms: which sweep keys they are and the ring of
skin bound around each (no deformers here; the ``selfIntersection`` and ``volume`` stages
build on it in :mod:`usdhand.deformers.joints`, and rig validation checks it, so a rig
whose bindings leave a joint without skin is refused when it is read, not when it deforms).

Every joint a sweep bends through is one: MP, PIP and DIP of the fingers, MP and IP of the
thumb; not the CMC and not the tip.
"""
from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from usdhand.anatomy import chain

RADIUS_SPAN = 0.25
"""A joint's radius is the median rest distance from the joint of the vertices bound mostly
to its sweep within this fraction of the way to the neighbouring joints (in t)."""
STRONG = 0.5
"""A vertex is bound mostly to a sweep when its weight for it is at least this."""


def fold_joint_keys(keys) -> Iterator[tuple[int, int, float, float, float]]:
    """(level, key index, t_prev, t_joint, t_next) of each fold joint of one sweep
    (:class:`~usdhand.rig.keys.SweepKeys`): level 0 at the MP, 1 at the PIP (thumb: IP), 2 at
    the DIP; its key is the joint key nearest the joint's curve parameter."""
    for i in range(2, len(keys.joint_params) - 1):
        k = int(np.argmin(np.abs(keys.params - keys.joint_params[i])))
        tp, tj, tn = (float(x) for x in keys.joint_params[i - 1:i + 2])
        yield i - 2, k, tp, tj, tn


def fold_joint_name(sweep: str, level: int) -> str:
    """The canonical name of a sweep's fold joint at ``level`` (e.g. index, 1 -> index_pip)."""
    names = chain(sweep)
    return names[level + 1] if level + 1 < len(names) else f"{sweep} joint {level}"


def joint_ring(t: np.ndarray, weight: np.ndarray, t_joint: float, t_prev: float,
               t_next: float) -> np.ndarray:
    """Which vertices (bound t and weight for one sweep) ring the joint at ``t_joint``:
    bound mostly to the sweep within :data:`RADIUS_SPAN` of the way to its neighbours."""
    reach = RADIUS_SPAN * min(t_joint - t_prev, t_next - t_joint)
    return (weight >= STRONG) & (np.abs(t - t_joint) < reach)


def unbound_fold_joints(rig) -> list[tuple[str, str, float]]:
    """(sweep name, joint name, t) of every fold joint of ``rig`` with no vertex in its ring
    (:func:`joint_ring`): the fold stages cannot measure the skin there."""
    missing = []
    for s, keys in enumerate(rig.sweeps):
        t, w = rig.bind_t[:, s], rig.weights[:, s]
        for level, _, tp, tj, tn in fold_joint_keys(keys):
            if not np.any(joint_ring(t, w, tj, tp, tn)):
                missing.append((keys.name, fold_joint_name(keys.name, level), tj))
    return missing
