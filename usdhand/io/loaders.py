"""One entry point for every hand format: :func:`load_hand` dispatches on the file extension.

=================================== ===============================================
extension                           reader
=================================== ===============================================
``.glb``, ``.gltf``                 :func:`usdhand.io.gltf.read_gltf`
``.usd``, ``.usda``, ``.usdc``,     :func:`usdhand.io.usdskel.read_usdskel`
``.usdz``
=================================== ===============================================

A reader is ``fn(path, prim_path=None, joint_map=None) -> HandAsset``; add one with
:func:`register_loader`. ``prim_path`` selects the mesh when a file holds several (a USD prim
path; for glTF the mesh node's name or index). ``joint_map`` is a dict or a joint-map JSON file
(format: :mod:`usdhand.io.jointmap`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from usdhand.errors import UsdhandError
from usdhand.io.asset import HandAsset
from usdhand.io.mesh_rules import check_asset

__all__ = ["LOADERS", "load_hand", "register_loader", "supported_extensions"]

Loader = Callable[..., HandAsset]


def _gltf(path, prim_path=None, joint_map=None):
    from usdhand.io.gltf import read_gltf  # lazy: start-up time

    return read_gltf(path, joint_map=joint_map, mesh_node=prim_path)


def _usd(path, prim_path=None, joint_map=None):
    from usdhand.io.usdskel import read_usdskel  # lazy: start-up time

    return read_usdskel(path, prim_path=prim_path, joint_map=joint_map)


LOADERS: dict[str, Loader] = {
    ".glb": _gltf, ".gltf": _gltf,
    ".usd": _usd, ".usda": _usd, ".usdc": _usd, ".usdz": _usd,
}
"""Lower-case extension (with the dot) -> reader."""


def register_loader(extension: str, loader: Loader, replace: bool = False) -> None:
    """Register ``loader`` for files ending in ``extension`` (e.g. ``".fbx"``)."""
    ext = extension.lower() if extension.startswith(".") else "." + extension.lower()
    if ext in LOADERS and not replace:
        raise ValueError(f"a loader for {ext} is already registered (pass replace=True)")
    LOADERS[ext] = loader


def supported_extensions() -> list[str]:
    """The extensions :func:`load_hand` understands, sorted."""
    return sorted(LOADERS)


def load_hand(path, prim_path: str | None = None, joint_map=None) -> HandAsset:
    """Read a hand mesh with its skeleton from any supported file.

    Raises ``FileNotFoundError("<path>: no such file")`` for a missing file and ValueError
    naming the file for an unsupported extension, an unreadable file or non-finite points;
    degenerate triangles and non-manifold edges give a warning
    (:func:`usdhand.io.mesh_rules.check_asset`).
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    ext = p.suffix.lower()
    loader = LOADERS.get(ext)
    if loader is None:
        raise UsdhandError(f"{p}: unsupported file type {ext or '(no extension)'!r}; "
                        f"supported: {', '.join(supported_extensions())}")
    if not p.is_file():
        raise UsdhandError(f"{p}: not a file")

    asset = loader(p, prim_path=prim_path, joint_map=joint_map)
    check_asset(asset, str(p))  # NaN points are errors; degenerate faces only warn
    return asset
