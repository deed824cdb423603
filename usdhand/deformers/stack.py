"""Running a stack of deformer stages over frames, in batches."""
from __future__ import annotations

import os
from collections import deque
from collections.abc import Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from usdhand.errors import UsdhandError
from usdhand.rig.pose import clamp_angles, pose_angles, pose_skeleton
from usdhand.stages import registry
from usdhand.stages.base import FrameBatch, frames_last

BATCH = 16
"""Frames evaluated together: enough to amortize numpy overhead, small enough for memory."""


THREAD_MIN_POINTS = 60_000
"""Vertex-frames per batch below which :meth:`DeformerStack.batches` stays on one thread by
default: below it a second thread slows the batch down (docs/performance.md)."""


def deform_threads(work: int | None = None) -> int:
    """Threads :meth:`DeformerStack.batches` deforms consecutive batches on: one per CPU, at
    most 2, or ``USDHAND_DEFORM_THREADS``; one for batches of fewer than
    :data:`THREAD_MIN_POINTS` vertex-frames (``work``) unless the variable says otherwise.
    The compiled kernels, scipy's sparse products and numpy's large operations release the
    GIL, so two batches overlap on two cores."""
    try:
        n = int(os.environ.get("USDHAND_DEFORM_THREADS", "0"))
    except ValueError:
        n = 0
    if n > 0:
        return n
    if work is not None and work < THREAD_MIN_POINTS:
        return 1
    return min(2, os.cpu_count() or 1)


class DeformerStack:
    """The stages named by ``deformers`` (default: the rig's ``hand:deformers``), each built
    once, on first use."""

    def __init__(self, rig, deformers: list[str] | None = None) -> None:
        self.rig = rig
        self.names = list(deformers if deformers is not None else rig.deformers)
        if not self.names:
            raise UsdhandError("empty deformer stack")
        self._classes = [registry.get(n) for n in self.names]  # unknown names fail here
        self._stages: list | None = None

    @property
    def stages(self) -> list:
        """The stages, built on first use (a bake builds them in its deforming process)."""
        if self._stages is None:
            self._stages = [cls(self.rig) for cls in self._classes]
        return self._stages

    def batches(self, angles: np.ndarray, times=None, batch: int | None = None,
                threads: int | None = None) -> Iterator[tuple[slice, np.ndarray]]:
        """Yield (frame slice, points (f, N, 3)) over angles (F, 25), clamping to the limits,
        in order; consecutive batches are deformed on ``threads`` threads at once (default
        :func:`deform_threads`; the results do not depend on it), ``batch`` frames each
        (default :data:`BATCH` per thread, docs/performance.md).
        Angles that are not finite numbers of the right shape are a
        :class:`~usdhand.rig.pose.PoseError` (:func:`~usdhand.rig.pose.pose_angles`)."""
        angles = clamp_angles(self.rig.dofs, pose_angles(angles, "angles"), times)
        if threads is None:
            threads = deform_threads(self.rig.n_points * min(batch or BATCH, len(angles)))
        batch = batch or BATCH * max(threads, 1)
        slices = [slice(s, min(s + batch, len(angles))) for s in range(0, len(angles), batch)]
        if threads <= 1 or len(slices) <= 1:
            for sl in slices:
                yield sl, self._step(angles, sl, ())[0].points
            return
        _ = self.stages  # built once, before the threads share them
        with ThreadPoolExecutor(threads, thread_name_prefix="usdhand-deform") as pool:
            running: deque[tuple[slice, Future]] = deque()
            for sl in slices:
                running.append((sl, pool.submit(self._step, angles, sl, ())))
                if len(running) >= threads:
                    done, future = running.popleft()
                    yield done, future.result()[0].points
            while running:
                done, future = running.popleft()
                yield done, future.result()[0].points

    def steps(self, angles: np.ndarray, times=None, batch: int = BATCH,
              keep: tuple[str, ...] = (), share: tuple[int, int] = (0, 1)
              ) -> Iterator[tuple[slice, FrameBatch, dict[str, np.ndarray]]]:
        """Like :meth:`batches` (in this thread), yielding the whole posed
        :class:`FrameBatch` (final points) and the own output (F, N, 3) of every stage named
        in ``keep``, for callers that reuse them (the bake's guides read the sweep stage's).
        Kept outputs are copies, because a later stage may update its input in place.
        ``share`` = (i, n): only batches i, i + n, i + 2n, ... (one of n processes' share;
        a batch's points do not depend on which process deforms it)."""
        angles = clamp_angles(self.rig.dofs, pose_angles(angles, "angles"), times)
        part, parts = share
        for start in range(part * batch, len(angles), parts * batch):
            sl = slice(start, min(start + batch, len(angles)))
            yield (sl, *self._step(angles, sl, keep))

    def _step(self, angles: np.ndarray, sl: slice, keep: tuple[str, ...]
              ) -> tuple[FrameBatch, dict[str, np.ndarray]]:
        """Pose and deform the frames ``sl`` of clamped ``angles``."""
        a = angles[sl]
        rot, trans = pose_skeleton(self.rig, a)
        rest = self.rig.rest_points
        fb = FrameBatch(a, rot, trans, np.broadcast_to(rest, (len(a),) + rest.shape))
        outputs = {}
        for i, (name, stage) in enumerate(zip(self.names, self.stages)):
            fb.points = stage.deform(fb)
            if name in keep:
                last = i == len(self.stages) - 1
                outputs[name] = fb.points if last else frames_last(fb.points).transpose(2, 0, 1)
        return fb, outputs

    def evaluate(self, angles: np.ndarray | Mapping[str, float], times=None,
                 where: str = "angles") -> np.ndarray:
        """All frames at once: angles (F, 25) or a {dof: degrees} dict -> (F, N, 3).

        None, non-numbers, a wrong shape or NaN/inf angles are a
        :class:`~usdhand.rig.pose.PoseError` naming ``where``, the DOF and the frame."""
        angles = pose_angles(angles, where)
        out = np.empty((len(angles), self.rig.n_points, 3))
        for sl, pts in self.batches(angles, times):
            out[sl] = pts
        return out


def deform(rig, angles: np.ndarray | Mapping[str, float],
           deformers: list[str] | None = None) -> np.ndarray:
    """Deformed points of ``rig`` for one pose (dict of DOF degrees) or a batch (F, 25) of
    degrees in ``rig.dofs.names`` order -> (F, N, 3), by the stages ``deformers`` (default:
    the rig's own stack). Angles that are not finite numbers of that shape raise
    :class:`~usdhand.rig.pose.PoseError` naming the DOF and the frame."""
    return DeformerStack(rig, deformers).evaluate(angles, where="deform")
