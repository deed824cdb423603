"""The farm bake: frame ranges baked as separate tasks (on a Dask cluster, or here) into
USD value clips, stitched into one clip set (:func:`bake`)."""
from usdhand.farm.job import FarmReport, bake

__all__ = ["FarmReport", "bake"]
