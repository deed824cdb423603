"""The farm bake: frame ranges baked as separate tasks (on a Dask cluster, or here) into
USD value clips, stitched into one clip set (:func:`bake`).

``bake`` and ``FarmReport`` are imported on first use, so that :mod:`usdhand.farm.cluster`
can start a local cluster's worker processes before the bake's own imports (pxr, the
deformers) run beside them.
"""
from __future__ import annotations

from typing import Any

__all__ = ["FarmReport", "bake"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from usdhand.farm import job  # lazy: start-up time

        return getattr(job, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
