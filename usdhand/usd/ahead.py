"""Compute a bake's batches in a second process while this one writes them to USD.

The pxr bindings hold Python's GIL while they convert arrays and save a layer, so a thread
cannot overlap deformation with writing (measured: no gain); a forked child can. The child
is forked as soon as the rig is read: it inherits the rig and the deformer stack, builds the
stages while the parent prepares the output, runs the batch generator and puts each batch's
arrays into one of two shared-memory slots, sending only their layout through a pipe; the
parent writes from the slot and hands it back. So the child
is at most two batches ahead and memory stays proportional to a batch. The child never
touches pxr and ends with ``os._exit``. Without ``fork``, with one CPU, or with
``USDHAND_BAKE_PROCESSES=1``, the batches are computed here, in order, with the same results.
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
    instead of faulting in fresh ones (measured in one process, alternating: the default
    stack at 7,500 vertices 0.60 -> 0.55 ms per frame, at 30,000 1.97-2.15 -> 1.75-1.86).
    Only for processes usdhand owns (the bake's deforming child): it is process-wide."""
    import ctypes
    import ctypes.util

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
    it, which would copy those pages (measured: building the stages at 30,000 vertices took
    210-220 ms in a plain forked child, 133-150 ms in a frozen one, 110-160 ms unforked).
    The parent unfreezes at once."""
    import gc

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


class Ahead:
    """The items of ``produce()``, computed in a forked child (when :func:`parallel`) that
    starts at construction, so the caller can prepare the consumer's side meanwhile.

    Items are lists, tuples and dicts of numpy arrays and small picklable values; iterating
    yields them in order, each item's arrays views of shared memory valid until the next item
    is asked for. ``slot_bytes`` should hold one item's arrays. An exception in the child is
    raised here (it must pickle); if the child dies, a RuntimeError. Use as a context manager:
    leaving it early (an error, Ctrl-C) kills the child. Without :func:`parallel` the items
    are computed here, in order, as they are asked for.
    """

    def __init__(self, produce: Callable[[], Iterator[Any]], slot_bytes: int) -> None:
        self.produce = produce
        self.pid: int | None = None
        self.finished = False
        if not parallel():
            return
        from multiprocessing.connection import Pipe

        size = max(int(slot_bytes), 1)
        self.shared = mmap.mmap(-1, SLOTS * size)
        self.slots = [_Slot(memoryview(self.shared)[i * size:(i + 1) * size])
                      for i in range(SLOTS)]
        self.items_in, items_out = Pipe(duplex=False)
        free_in, self.free_out = Pipe(duplex=False)
        with warnings.catch_warnings():
            # Python 3.12+ warns when forking with threads running (USD's worker pool): the
            # child runs only this module's numpy/scipy producer and never touches pxr
            warnings.filterwarnings("ignore", message=".*multi-threaded.*fork",
                                    category=DeprecationWarning)
            self.pid = fork_frozen()
        if self.pid == 0:  # the child: compute and hand over, nothing else
            try:
                self.items_in.close()
                self.free_out.close()
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                keep_heap()
                for n, item in enumerate(produce()):
                    if n >= SLOTS:
                        free_in.recv()  # the parent is done with slot n % SLOTS
                    items_out.send((True, self.slots[n % SLOTS].pack(item)))
                items_out.send((False, None))
            except BaseException as exc:  # noqa: BLE001 - handed to the parent
                with contextlib.suppress(BaseException):  # unless the parent is gone
                    items_out.send((False, exc))
            finally:
                os._exit(0)
        items_out.close()
        free_in.close()

    def __iter__(self) -> Iterator[Any]:
        if self.pid is None:
            yield from self.produce()
            return
        n = 0
        while True:
            try:
                more, item = self.items_in.recv()
            except EOFError:
                raise RuntimeError("the bake's deforming process ended unexpectedly") from None
            if not more:
                self.finished = True
                if item is not None:
                    raise item
                return
            yield self.slots[n % SLOTS].unpack(item)
            with contextlib.suppress(BrokenPipeError):  # the child may have sent its last
                self.free_out.send(n)
            n += 1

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

    def __enter__(self) -> Ahead:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
