"""Files shipped inside the package: the schema plugin and the sample data.

The repository keeps them at the top level (``schemas/``, ``samples/``); the wheel carries
them as the packages ``usdhand.schemas`` and ``usdhand.samples`` (pyproject's
``package-dir``), so they are found through :mod:`importlib.resources`, never relative to a
checkout. Nothing here imports pxr.
"""
from __future__ import annotations

from importlib.resources import files
from pathlib import Path


def _folder(package: str, probe: str) -> Path:
    """The real folder holding ``probe`` in ``package`` (installed unzipped, as pip does)."""
    path = Path(str(files(package) / probe))
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {package} is incomplete (reinstall usdhand)")
    return path.parent


def schema_dir() -> Path:
    """The folder holding the ``HandRigAPI`` plugin: plugInfo.json and generatedSchema.usda."""
    return _folder("usdhand.schemas", "plugInfo.json")


def sample_file(name: str) -> Path:
    """A file of the embedded sample data (e.g. ``creases.json``)."""
    return _folder("usdhand.samples", name) / name
