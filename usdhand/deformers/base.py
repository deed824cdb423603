"""The deformer-stage interface (DESIGN.md, "The deformer").

A stage is built once per rig (everything that does not change per frame is precomputed in
its constructor) and then deforms batches of frames: arrays shaped [frames, vertices, 3].
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np


@dataclass
class FrameBatch:
    """What every stage sees for a batch of frames.

    ``angles`` (F, 24) clamped DOF angles in degrees; ``rotations`` (F, J, 3, 3) and
    ``translations`` (F, J, 3) the posed joints; ``points`` (F, N, 3) the result of the
    previous stages (the rest points broadcast, before the first).
    """

    angles: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    points: np.ndarray


class Deformer(ABC):
    """One stage of the deformer stack; subclasses set ``name`` and implement ``deform``."""

    name: ClassVar[str]

    def __init__(self, rig) -> None:
        self.rig = rig

    @abstractmethod
    def deform(self, batch: FrameBatch) -> np.ndarray:
        """Return the new points (F, N, 3) for the batch."""
