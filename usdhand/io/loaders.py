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

A hand mesh without a skeleton, its rest joints given (``usdhand rig MESH --joints``), is read
by :func:`load_mesh`, dispatching the same way (:data:`MESH_LOADERS`:
:func:`usdhand.io.gltf.read_gltf_mesh`, :func:`usdhand.io.usdskel.read_usd_mesh`); a mesh
reader is ``fn(path, joint_positions_m, side, prim_path=None) -> HandAsset``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

from usdhand.errors import UsdhandError
from usdhand.io.asset import HandAsset
from usdhand.io.mesh_rules import check_asset

__all__ = ["LOADERS", "MESH_LOADERS", "load_hand", "load_mesh", "register_loader",
           "supported_extensions"]

Loader = Callable[..., HandAsset]


def _gltf(path, prim_path=None, joint_map=None):
    from usdhand.io.gltf import read_gltf  # lazy: start-up time

    return read_gltf(path, joint_map=joint_map, mesh_node=prim_path)


def _usd(path, prim_path=None, joint_map=None):
    from usdhand.io.usdskel import read_usdskel  # lazy: start-up time

    return read_usdskel(path, prim_path=prim_path, joint_map=joint_map)


def _gltf_mesh(path, joint_positions_m, side, prim_path=None):
    from usdhand.io.gltf import read_gltf_mesh  # lazy: start-up time

    return read_gltf_mesh(path, joint_positions_m, side, mesh_node=prim_path)


def _usd_mesh(path, joint_positions_m, side, prim_path=None):
    from usdhand.io.usdskel import read_usd_mesh  # lazy: start-up time

    return read_usd_mesh(path, joint_positions_m, side, prim_path=prim_path)


MESH_LOADERS: dict[str, Loader] = {
    ".glb": _gltf_mesh, ".gltf": _gltf_mesh,
    ".usd": _usd_mesh, ".usda": _usd_mesh, ".usdc": _usd_mesh, ".usdz": _usd_mesh,
}
"""Lower-case extension (with the dot) -> reader of a mesh without a skeleton."""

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


def _reader(path, table: dict[str, Loader]) -> tuple[Path, Loader]:
    """The file ``path`` and its reader in ``table``, or the error naming the file."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    ext = p.suffix.lower()
    loader = table.get(ext)
    if loader is None:
        raise UsdhandError(f"{p}: unsupported file type {ext or '(no extension)'!r}; "
                           f"supported: {', '.join(sorted(table))}")
    if not p.is_file():
        raise UsdhandError(f"{p}: not a file")
    return p, loader


def load_hand(path, prim_path: str | None = None, joint_map=None) -> HandAsset:
    """Read a hand mesh with its skeleton from any supported file.

    Raises ``FileNotFoundError("<path>: no such file")`` for a missing file and ValueError
    naming the file for an unsupported extension, an unreadable file or non-finite points;
    degenerate triangles and non-manifold edges give a warning
    (:func:`usdhand.io.mesh_rules.check_asset`).
    """
    p, loader = _reader(path, LOADERS)
    asset = loader(p, prim_path=prim_path, joint_map=joint_map)
    check_asset(asset, str(p))  # NaN points are errors; degenerate faces only warn
    return asset


def load_mesh(path, joint_positions_m, side: str, prim_path: str | None = None
              ) -> HandAsset:
    """Read a hand mesh without a skeleton from any supported file, its rest joints being
    ``joint_positions_m`` ((25, 3) metres in the mesh's space); errors as
    :func:`load_hand`'s."""
    p, loader = _reader(path, MESH_LOADERS)
    asset = loader(p, joint_positions_m, side, prim_path=prim_path)
    check_asset(asset, str(p))
    return asset
