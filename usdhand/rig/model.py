"""The rig: everything the deformers need, as plain arrays (no pxr).

:mod:`usdhand.usd.rigio` stores it as ``hand:`` attributes of ``HandRigAPI`` on the mesh and
reads it back; :func:`usdhand.rig.build.build_rig` makes one from a :class:`HandAsset`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from usdhand.anatomy import FINGERS
from usdhand.rig.creases import CreaseRig
from usdhand.rig.keys import SweepKeys
from usdhand.rig.palm import PalmRig
from usdhand.rig.skeleton import DofTable, HandFrame, JointAxes

SCHEMA_VERSION = 2
"""Version of the ``hand:`` attribute layout this code writes (and the newest it reads);
2 added the palm surface and the creases."""

DEFAULT_STACK: tuple[str, ...] = ("sweep", "palm", "crease", "selfIntersection", "volume")
"""Deformer stages a new rig runs, in order (`hand:deformers`)."""


@dataclass
class HandRig:
    """A bound spline rig of one hand mesh.

    Bindings are dense over the five sweeps: ``bind_t[i, k]`` and ``bind_tdh[i, k]`` =
    (theta, d, h) bind vertex i to sweep k (eq. 1); ``weights[i, k]`` (rows sum to 1) say how
    much sweep k moves it (section 2.4). Only pairs with a non-zero weight are evaluated.
    ``palm`` is the palm surface and its bound vertices (section 3), ``creases`` the palm
    creases bound to them (section 4); rigs of schema version 1 have neither. ``triangles``
    (T, 3) is the mesh's own triangulated topology (not a ``hand:`` attribute: read with the
    rest points), for stages that need the surface (``volume``).
    ``skin_indices``/``skin_weights`` (N, K) are the input's own joint skin weights (indices
    into ``joint_names``), kept for the ``lbs``/``dqs`` baselines; None when the input had
    none (those stages then derive weights from the sweeps).
    """

    rest_points: np.ndarray
    joint_names: tuple[str, ...]
    parents: np.ndarray
    joint_positions: np.ndarray
    axes: JointAxes
    frame: HandFrame
    dofs: DofTable
    sweeps: list[SweepKeys]
    bind_t: np.ndarray
    bind_tdh: np.ndarray
    weights: np.ndarray
    weight_method: str = "funnel"
    deformers: list[str] = field(default_factory=lambda: list(DEFAULT_STACK))
    meters_per_unit: float = 1.0
    source_joints: tuple[str, ...] = ()
    schema_version: int = SCHEMA_VERSION
    palm: PalmRig | None = None
    creases: CreaseRig | None = None
    triangles: np.ndarray | None = None
    skin_indices: np.ndarray | None = None
    skin_weights: np.ndarray | None = None

    @property
    def n_points(self) -> int:
        return len(self.rest_points)

    @property
    def sweep_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.sweeps) if self.sweeps else FINGERS

    def sweep(self, name: str) -> SweepKeys:
        return self.sweeps[self.sweep_names.index(name)]
