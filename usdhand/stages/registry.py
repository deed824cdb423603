"""Deformer stages by name, filled from the ``usdhand.deformers`` entry-point group.

A third-party package adds a stage with, in its pyproject.toml::

    [project.entry-points."usdhand.deformers"]
    mystage = "mypackage.module:MyDeformer"

or at run time with :func:`register`. Entry points are read lazily, once.
"""
from __future__ import annotations

from importlib.metadata import entry_points

from usdhand.errors import UsdhandError
from usdhand.stages.base import Deformer

GROUP = "usdhand.deformers"
_registry: dict[str, type[Deformer]] = {}
_entry_points: dict | None = None


def _discover() -> dict:
    global _entry_points
    if _entry_points is None:
        _entry_points = {ep.name: ep for ep in entry_points(group=GROUP)}
    return _entry_points


def register(name: str, cls: type[Deformer]) -> None:
    """Make a stage available under ``name`` (overrides an entry point of the same name)."""
    if not (isinstance(cls, type) and issubclass(cls, Deformer)):
        raise TypeError(f"deformer {name!r} must be a subclass of usdhand.stages.Deformer")
    _registry[name] = cls


def available() -> list[str]:
    """Names of every known stage."""
    return sorted(set(_registry) | set(_discover()))


def get(name: str) -> type[Deformer]:
    """The stage class registered as ``name``; ValueError naming the known ones otherwise."""
    if name in _registry:
        return _registry[name]
    ep = _discover().get(name)
    if ep is None:
        raise UsdhandError(f"unknown deformer {name!r}; known: {', '.join(available())}")
    cls = ep.load()
    register(name, cls)
    return cls
