"""Where a farm bake's tasks run: a Dask cluster (``dask.distributed``, the optional
``farm`` extra), or this process when no cluster is named.

``local[:WORKERS]`` starts a ``LocalCluster`` of worker processes (one thread each: a task
deforms in one process, the workers are the parallelism) on the loopback host, without a
dashboard; ``tcp://HOST:PORT`` connects to a running scheduler, whose workers must import
usdhand and see the same files at the same paths.
"""
from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from usdhand.errors import UsdhandError
from usdhand.geometry.kernels import backend as kernels

INSTALL = "pip install 'usdhand[farm]'"
WORKER_MODULE = "usdhand.farm.worker"
"""The workers' preload: the tasks' imports (pxr, the deformers), and the heap's set-up."""
CONNECT_TIMEOUT = 10.0
"""Seconds a scheduler address has to answer."""


class FarmError(UsdhandError):
    """A farm bake that cannot run or did not finish; the message names the cluster, or the
    input and the frame range that failed."""


def _distributed():
    try:
        import distributed  # lazy: start-up time (optional: the farm extra)
    except ImportError:
        raise FarmError(f"--cluster needs Dask (dask, distributed): {INSTALL}") from None
    return distributed


def is_local(spec: str | None) -> bool:
    """Whether ``spec`` names a local cluster (``local[:WORKERS]``)."""
    return spec is not None and (spec == "local" or spec.startswith("local:"))


def start_worker_server(spec: str | None) -> None:
    """For a local cluster, start now the forkserver its workers are forked from: it
    imports their modules (:func:`worker_preload`) in its own process while the caller goes
    on importing and reading its inputs, instead of after. Harmless when already running;
    nothing for other clusters."""
    if not is_local(spec):
        return
    check_spec(spec)
    if importlib.util.find_spec("distributed") is None:
        _distributed()  # its one-line error
    import multiprocessing.forkserver  # lazy: start-up time

    multiprocessing.get_context("forkserver").set_forkserver_preload(worker_preload())
    multiprocessing.forkserver.ensure_running()


def worker_preload() -> list[str]:
    """What the forkserver of a local cluster imports once for all its workers."""
    return ["distributed", "numpy", WORKER_MODULE, *_numba()]


def workers_of(spec: str) -> int | None:
    """The worker count of ``local[:WORKERS]`` (None: one per CPU), checked."""
    _, _, n = spec.partition(":")
    if not n:
        return None
    if not n.isdigit() or int(n) < 1:
        raise FarmError(f"--cluster {spec}: expected local:WORKERS with WORKERS >= 1")
    return int(n)


def check_spec(spec: str) -> None:
    """Refuse a ``--cluster`` value that is neither ``local[:WORKERS]`` nor an address."""
    if is_local(spec):
        workers_of(spec)
    elif not spec.startswith(("tcp://", "tls://", "ucx://", "inproc://")):
        raise FarmError(f"--cluster {spec}: expected local, local:WORKERS or "
                        "tcp://HOST:PORT")


@contextlib.contextmanager
def connecting(spec: str | None, timeout: float | None = None) -> Iterator[Callable[[], Any]]:
    """Start connecting to ``spec`` in a thread now (a local cluster's workers start while
    the caller reads its inputs); the block gets a function that waits for the client (None
    without ``spec``). The client and its cluster are closed on leaving."""
    if spec is None:
        yield lambda: None
        return
    check_spec(spec)
    stack = contextlib.ExitStack()
    with ThreadPoolExecutor(1, thread_name_prefix="usdhand-connect") as pool:
        pending = pool.submit(lambda: stack.enter_context(connect(spec, timeout)))
        try:
            yield pending.result
        finally:
            try:
                pending.result()  # a connection still under way is finished, then closed
            except FarmError:
                pass  # the caller's own error, if any, is the one to report
            stack.close()


@contextlib.contextmanager
def connect(spec: str, timeout: float | None = None) -> Iterator[Any]:
    """A ``distributed.Client`` for ``spec``, closed (with its local cluster) on leaving."""
    check_spec(spec)
    distributed = _distributed()
    if is_local(spec):
        with _local_cluster(distributed, workers_of(spec) or os.cpu_count() or 1) as cluster:
            client = distributed.Client(cluster)
            try:
                yield client
            finally:
                client.close()  # not `with client`: it may be closed in another thread
        return
    try:
        client = distributed.Client(spec, timeout=timeout or CONNECT_TIMEOUT)
    except (OSError, TimeoutError) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise FarmError(f"--cluster {spec}: no Dask scheduler answers ({reason})") from None
    try:
        yield client
    finally:
        client.close()


@contextlib.contextmanager
def _local_cluster(distributed: Any, workers: int) -> Iterator[Any]:
    """A LocalCluster of ``workers`` processes on the loopback host, no dashboards, one
    thread each, set up by :mod:`usdhand.farm.worker`. Its workers are forked from one
    forkserver process that has imported that module (pxr, the deformers) and numba once,
    instead of each importing them anew."""
    import dask  # lazy: start-up time (optional: the farm extra)
    from distributed.utils import get_mp_context  # lazy: start-up time

    with dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
        context = get_mp_context()  # distributed's own preloads first, then ours
        context.set_forkserver_preload(worker_preload())
        cluster = distributed.LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None, worker_dashboard_address=None,
            silence_logs=logging.ERROR, preload=[WORKER_MODULE])
        try:
            yield cluster
        finally:
            cluster.close()


def _numba() -> list[str]:
    """``["numba"]`` when a long bake would run the compiled kernels (installed, and not
    turned off by ``USDHAND_NUMBA=0``): the workers then share one import of numba."""
    return ["numba"] if kernels.installed() and os.environ.get("USDHAND_NUMBA") != "0" else []


def run_tasks(client: Any, task: Callable[[Any], Any], items: list[Any], retries: int
              ) -> Iterator[tuple[Any, Any, BaseException | None]]:
    """(item, result, None) or (item, None, the error) per item as its task ends, on the
    client's cluster (each task retried ``retries`` times; a worker that dies is replaced
    and its tasks run again elsewhere), or here one after the other when ``client`` is
    None."""
    if client is None:
        for item in items:
            try:
                yield item, task(item), None
            except Exception as exc:  # noqa: BLE001 - reported with the item by the caller
                yield item, None, exc
        return
    distributed = _distributed()
    futures = {client.submit(task, item, retries=retries, pure=False): item for item in items}
    try:
        for future in distributed.as_completed(futures):
            item = futures[future]
            try:
                yield item, future.result(), None
            except Exception as exc:  # noqa: BLE001 - the task's error, or KilledWorker
                yield item, None, exc
    finally:
        client.cancel(list(futures))  # the rest, when the caller stops early
