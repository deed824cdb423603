"""The set-up of a Dask worker process that runs farm-bake tasks: a Dask preload module
(local clusters load it in every worker; on a cluster of your own,
``dask worker --preload usdhand.farm.worker``).

Importing it imports what the tasks need (pxr, the deformers), so a forkserver that imports
it once hands that to every worker it forks. :func:`dask_setup` lets the worker's C heap keep
freed memory (:func:`usdhand.ahead.keep_heap`), as the bake's deforming child does: each
batch's arrays then reuse the previous batch's pages instead of faulting in fresh ones.
"""
from __future__ import annotations

from typing import Any

import usdhand.farm.chunks  # noqa: F401  (the tasks' imports, once per forkserver)
from usdhand.ahead import keep_heap


def dask_setup(worker: Any) -> None:
    """Called by Dask in each worker process as it starts."""
    keep_heap()
