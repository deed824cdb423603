"""The deformer-stage interface.

A stage is built once per rig (everything that does not change per frame is precomputed in
its constructor) and then deforms batches of frames: arrays shaped [frames, vertices, 3].
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np


@dataclass
class FrameBatch:
    """What every stage sees for a batch of frames.

    ``angles`` (F, 25) clamped DOF angles in degrees; ``rotations`` (F, J, 3, 3) and
    ``translations`` (F, J, 3) the posed joints; ``points`` (F, N, 3) the result of the
    previous stages (the rest points broadcast, before the first); ``memo`` values derived
    from the pose alone that several stages share (see :meth:`once`).
    """

    angles: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    points: np.ndarray
    memo: dict = field(default_factory=dict, repr=False)

    def once(self, key: Hashable, compute: Callable[[], Any]) -> Any:
        """``compute()`` the first time ``key`` is asked for in this batch, then its value
        (e.g. the sweeps' sampled motions, which the sweep and volume stages both need). The
        key must name everything the value depends on besides the batch's pose; values are
        read-only."""
        if key not in self.memo:
            self.memo[key] = compute()
        return self.memo[key]


def frames_last(points: np.ndarray, reuse: bool = False) -> np.ndarray:
    """Points (F, N, 3) as a writable C-contiguous (N, 3, F) array: the layout the sweep
    stage produces (its output is a transposed view of one) and in which per-vertex gathers
    over a batch of frames are contiguous. With ``reuse``, an input that already is such an
    array (a previous stage's fresh output) is returned itself, to be updated in place;
    otherwise a copy. A stage working in this layout returns ``out.transpose(2, 0, 1)``."""
    view = points.transpose(1, 2, 0)
    if reuse and view.flags.c_contiguous and view.flags.writeable:
        return view
    return np.array(view, order="C")


class Deformer(ABC):
    """One stage of the deformer stack; subclasses set ``name`` and implement ``deform``.

    ``batch.points`` belongs to the stack: it is the previous stage's fresh output (or the
    read-only rest points), so a stage may update it in place when it is writable (see
    :func:`frames_last`) and must not keep it between calls."""

    name: ClassVar[str]

    def __init__(self, rig) -> None:
        self.rig = rig

    @abstractmethod
    def deform(self, batch: FrameBatch) -> np.ndarray:
        """Return the new points (F, N, 3) for the batch."""
