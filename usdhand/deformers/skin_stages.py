"""The ``lbs`` and ``dqs`` stages: UsdSkel's linear blend and dual-quaternion skinning as
baselines to measure usdhand against, registered as plugins through the ``usdhand.deformers``
entry points like any third-party stage.

They skin the REST points by the posed joints (``batch.rotations``/``batch.translations``),
so they stand first or alone in a stack (``--deformers lbs``); whatever a previous stage did is
ignored. Weights: the input's own joint skin weights (``HandRig.skin_indices``/``skin_weights``,
stored as ``hand:skin:*``) when it had any, else weights derived from the sweep weights
(:func:`usdhand.rig.weights.joint_skin_weights`).
"""
from __future__ import annotations

from typing import ClassVar

import numpy as np

from usdhand.geometry.blend_skinning import dqs, lbs
from usdhand.rig.weights import joint_skin_weights
from usdhand.stages.base import Deformer, FrameBatch


def rig_skin_weights(rig) -> tuple[np.ndarray, np.ndarray]:
    """(N, K) joint indices and weights to skin ``rig`` with: the input's, else derived."""
    if rig.skin_indices is not None and rig.skin_weights is not None:
        return np.asarray(rig.skin_indices), np.asarray(rig.skin_weights)
    return joint_skin_weights(rig)


class SkinningDeformer(Deformer):
    """A skinning baseline: ``kernel(rest, rotations, translations, indices, weights)``."""

    kernel: ClassVar = staticmethod(lbs)

    def __init__(self, rig) -> None:
        super().__init__(rig)
        self.indices, self.weights = rig_skin_weights(rig)
        self.derived = rig.skin_indices is None

    def deform(self, batch: FrameBatch) -> np.ndarray:
        return type(self).kernel(self.rig.rest_points, batch.rotations, batch.translations,
                                 self.indices, self.weights)


class LbsDeformer(SkinningDeformer):
    """Linear blend skinning, as UsdSkel's ``classicLinear``."""

    name = "lbs"
    kernel = staticmethod(lbs)


class DqsDeformer(SkinningDeformer):
    """Dual-quaternion skinning, as UsdSkel's ``dualQuaternion``."""

    name = "dqs"
    kernel = staticmethod(dqs)
