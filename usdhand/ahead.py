"""Compute a bake's batches in forked processes while this one writes them to USD.

The pxr bindings hold Python's GIL while they convert arrays and save a layer, so a thread
cannot overlap deformation with writing; forked children can. They are
forked as soon as the rig is read: they inherit the rig and the deformer stack, build the
stages while the parent prepares the output, run the batch generator (one share of the
batches each, round-robin, :func:`deforming_processes`) and put each batch's arrays into one
of two shared-memory slots of their own, sending only their layout through a pipe; the
parent writes from the slots in order and hands each slot back. So each child is at most two
batches ahead and memory stays proportional to a batch. The children never touch pxr and end
with ``os._exit``. Without ``fork``, with one CPU, or with ``USDHAND_BAKE_PROCESSES=1``, the
batches are computed here, in order, with the same results.
"""
from __future__ import annotations

import contextlib
import mmap
import os
import signal
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

SLOTS = 2


HEAP_PAD = 64 * 2**20
"""Bytes the deforming child's C heap keeps mapped (glibc's M_TOP_PAD and M_MMAP_THRESHOLD),
see :func:`keep_heap`."""


def keep_heap() -> None:
    """Let this process's C heap keep freed memory and serve large blocks itself (glibc's
    ``mallopt``; nothing elsewhere), so each batch's arrays reuse the previous batch's pages
    instead of faulting in fresh ones (docs/performance.md).
    Only for processes usdhand owns (the bake's deforming child): it is process-wide."""
    import ctypes  # lazy: start-up time
    import ctypes.util  # lazy: start-up time

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        mallopt = libc.mallopt if libc is not None else None
    except (OSError, AttributeError):
        return
    if mallopt is not None:
        mallopt(-2, HEAP_PAD)  # M_TOP_PAD: padding kept when the heap grows or shrinks
        mallopt(-3, HEAP_PAD)  # M_MMAP_THRESHOLD: blocks below this come from the heap


def fork_frozen() -> int:
    """``os.fork()`` with the garbage collector's objects frozen first (:func:`gc.freeze`):
    the child's collections then skip everything it inherited instead of writing to all of
    it, which would copy those pages (docs/performance.md).
    The parent unfreezes at once."""
    import gc  # lazy: start-up time

    gc.freeze()
    try:
        pid = os.fork()
    except BaseException:
        gc.unfreeze()
        raise
    if pid:
        gc.unfreeze()
    return pid


def parallel() -> bool:
    """Whether :class:`Ahead` forks: ``fork`` exists, there are 2+ CPUs, and
    ``USDHAND_BAKE_PROCESSES`` is not ``1``."""
    return (hasattr(os, "fork") and (os.cpu_count() or 1) > 1
            and os.environ.get("USDHAND_BAKE_PROCESSES", "") != "1")


def deforming_processes(batches: int) -> int:
    """How many forked children share a bake of ``batches`` batches (when :func:`parallel`):
    ``USDHAND_BAKE_PROCESSES`` minus one (the writing process) when it is set, else one per
    CPU, with at least two batches each: with one child the writer's core idles most of the
    bake; with one per CPU the writer and the children share the cores (each child builds
    the stages itself, in parallel; docs/performance.md)."""
    asked = os.environ.get("USDHAND_BAKE_PROCESSES", "")
    if asked.isdigit() and int(asked) >= 2:
        return int(asked) - 1
    return max(1, min(os.cpu_count() or 1, batches // 2))


class _Slot:
    """Arrays of one item laid out in a shared buffer; the rest of the item is pickled."""

    def __init__(self, buffer: memoryview) -> None:
        self.buffer = buffer

    def pack(self, item: Any) -> Any:
        """The item with every array copied into the buffer and replaced by its layout
        (arrays that no longer fit stay in the item and travel pickled)."""
        offset = 0

        def walk(x: Any) -> Any:
            nonlocal offset
            if isinstance(x, np.ndarray):
                start = -(-offset // 64) * 64
                if start + x.nbytes > len(self.buffer):
                    return x
                view = np.ndarray(x.shape, x.dtype, self.buffer, start)
                view[...] = x
                offset = start + x.nbytes
                return ("__slot__", x.dtype.str, x.shape, start)
            if isinstance(x, (list, tuple)):
                return type(x)(walk(v) for v in x)
            if isinstance(x, dict):
                return {k: walk(v) for k, v in x.items()}
            return x

        return walk(item)

    def unpack(self, item: Any) -> Any:
        """The packed item with its arrays as views of the buffer (valid until reused)."""
        if isinstance(item, tuple) and len(item) == 4 and item[0] == "__slot__":
            return np.ndarray(item[2], np.dtype(item[1]), self.buffer, item[3])
        if isinstance(item, (list, tuple)):
            return type(item)(self.unpack(v) for v in item)
        if isinstance(item, dict):
            return {k: self.unpack(v) for k, v in item.items()}
        return item


class _Worker:
    """One forked producer: its pid, its pipes and its slots in shared memory."""

    def __init__(self, slot_bytes: int) -> None:
        from multiprocessing.connection import Pipe  # lazy: start-up time

        size = max(int(slot_bytes), 1)
        self.shared = mmap.mmap(-1, SLOTS * size)
        self.slots = [_Slot(memoryview(self.shared)[i * size:(i + 1) * size])
                      for i in range(SLOTS)]
        self.items_in, self.items_out = Pipe(duplex=False)
        self.free_in, self.free_out = Pipe(duplex=False)
        self.pid: int | None = None
        self.finished = False

    def run(self, items: Iterator[Any]) -> None:
        """In the child: hand over ``items`` through the slots, then ``os._exit``."""
        try:
            self.items_in.close()
            self.free_out.close()
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            keep_heap()
            for n, item in enumerate(items):
                if n >= SLOTS:
                    self.free_in.recv()  # the parent is done with slot n % SLOTS
                self.items_out.send((True, self.slots[n % SLOTS].pack(item)))
            self.items_out.send((False, None))
        except BaseException as exc:  # noqa: BLE001 - handed to the parent
            with contextlib.suppress(BaseException):  # unless the parent is gone
                self.items_out.send((False, exc))
        finally:
            os._exit(0)

    def drop(self) -> None:
        """Close every end of this worker's pipes held here (in a sibling child)."""
        for end in (self.items_in, self.items_out, self.free_in, self.free_out):
            end.close()

    def started(self) -> None:
        """In the parent, after the fork: close the child's ends."""
        self.items_out.close()
        self.free_in.close()

    def close(self) -> None:
        """Stop the child unless it has finished, reap it and free the shared memory."""
        if self.pid is None:
            return
        pid, self.pid = self.pid, None
        self.items_in.close()
        self.free_out.close()
        if not self.finished:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        del self.slots
        with contextlib.suppress(BufferError):
            self.shared.close()


class Ahead:
    """The items of ``produce()``, computed in a forked child (when :func:`parallel`) that
    starts at construction, so the caller can prepare the consumer's side meanwhile.

    Items are lists, tuples and dicts of numpy arrays and small picklable values; iterating
    yields them in order, each item's arrays views of shared memory valid until the next item
    is asked for. ``slot_bytes`` should hold one item's arrays. An exception in the child is
    raised here (it must pickle); if the child dies, a RuntimeError. Use as a context manager:
    leaving it early (an error, Ctrl-C) kills the child. Without :func:`parallel` the items
    are computed here, in order, as they are asked for.

    ``shares`` > 1 splits the work over that many forked children: each runs
    ``produce(share, shares)``, which must yield items ``share``, ``share + shares``, ... of
    the whole sequence (in order), and iterating interleaves them back into one sequence.
    Without :func:`parallel`, ``produce(0, 1)`` yields them all here. ``before_fork`` runs
    just before the children are forked (not without :func:`parallel`).
    """

    def __init__(self, produce: Callable[..., Iterator[Any]], slot_bytes: int,
                 shares: int = 1, before_fork: Callable[[], None] | None = None) -> None:
        self.produce = produce
        self.shares = max(int(shares), 1)
        self.workers: list[_Worker] = []
        if not parallel():
            return
        if before_fork is not None:  # e.g. imports the children would each pay
            before_fork()
        self.workers = [_Worker(slot_bytes) for _ in range(self.shares)]
        with warnings.catch_warnings():
            # Python 3.12+ warns when forking with threads running (USD's worker pool): the
            # child runs only this module's numpy/scipy producer and never touches pxr
            warnings.filterwarnings("ignore", message=".*multi-threaded.*fork",
                                    category=DeprecationWarning)
            for share, worker in enumerate(self.workers):
                worker.pid = fork_frozen()
                if worker.pid == 0:  # the child: compute and hand over, nothing else
                    for other in self.workers:  # the other children's pipes
                        if other is not worker:
                            other.drop()
                    worker.run(self._items(share))
                worker.started()

    @property
    def pid(self) -> int | None:
        """The (first) deforming child's pid while it runs, else None."""
        return self.workers[0].pid if self.workers else None

    def _items(self, share: int) -> Iterator[Any]:
        return self.produce() if self.shares == 1 else self.produce(share, self.shares)

    def __iter__(self) -> Iterator[Any]:
        if not self.workers:
            yield from (self.produce() if self.shares == 1 else self.produce(0, 1))
            return
        n = 0
        while True:
            worker = self.workers[n % len(self.workers)]
            k = n // len(self.workers)  # this worker's k-th item
            try:
                more, item = worker.items_in.recv()
            except EOFError:
                raise RuntimeError("the bake's deforming process ended unexpectedly") from None
            if not more:
                worker.finished = True  # the others have no later item: close stops them
                if item is not None:
                    raise item
                return
            yield worker.slots[k % SLOTS].unpack(item)
            with contextlib.suppress(BrokenPipeError):  # the child may have sent its last
                worker.free_out.send(k)
            n += 1

    def close(self) -> None:
        """Stop the children unless they have finished, reap them, free the shared memory."""
        for worker in self.workers:
            worker.close()

    def __enter__(self) -> Ahead:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
