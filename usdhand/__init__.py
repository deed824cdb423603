"""usdhand: spline-based hand rigging and deformation for USD pipelines.

Implements Lee, Yoon and Kim, "Human Hand Deformation with Splines". Importing the package
registers the ``HandRigAPI`` schema plugin (see :mod:`usdhand.usd.schema`) before anything
builds USD's schema registry; the public names below are imported on first use (PEP 562),
so a command such as ``usdhand render`` loads only the modules it needs.

Python API (see README)::

    import usdhand
    asset = usdhand.load_hand("hand.glb")          # or usdhand.make_sample_hand()
    rig = usdhand.build_rig(asset)
    points = usdhand.deform(rig, {"index_mp_flex": 60.0})   # (frames, vertices, 3)
    usdhand.rig_file("hand.glb", "rigged.usda")
    usdhand.animate_file("rigged.usda", "fist", "fist.usda")
    usdhand.bake("fist.usda", "fist_baked.usdc")
"""
from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

from usdhand.usd.schema import register_schema as _register_schema

_register_schema()

__version__ = "0.1.0"

_PUBLIC = {
    # hands
    "HandAsset": "usdhand.io.asset", "load_hand": "usdhand.io.loaders",
    "make_sample_hand": "usdhand.samplehand.hand",
    # posing
    "deform": "usdhand.deformers.stack",
    # rigs
    "HandRig": "usdhand.rig.model", "build_rig": "usdhand.rig.build",
    "DOF_NAMES": "usdhand.rig.skeleton", "read_rig": "usdhand.usd.rig_check",
    "write_rig": "usdhand.usd.rigio",
    # files (the CLI verbs)
    "write_sample": "usdhand.usd.authoring", "rig_file": "usdhand.usd.authoring",
    "animate_file": "usdhand.usd.authoring", "bake": "usdhand.usd.bake",
    # extension
    "register_deformer": ("usdhand.stages.registry", "register"),
}
"""Public name -> module holding it (or (module, name there))."""

__all__ = list(_PUBLIC)


def __getattr__(name: str):
    target = _PUBLIC.get(name)
    if target is None:
        raise AttributeError(f"module 'usdhand' has no attribute {name!r}")
    module, attr = target if isinstance(target, tuple) else (target, name)
    value = getattr(import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_PUBLIC])


if TYPE_CHECKING:  # the names as static tools see them
    from usdhand.deformers.stack import deform  # noqa: F401
    from usdhand.io.asset import HandAsset  # noqa: F401
    from usdhand.io.loaders import load_hand  # noqa: F401
    from usdhand.rig.build import build_rig  # noqa: F401
    from usdhand.rig.model import HandRig  # noqa: F401
    from usdhand.rig.skeleton import DOF_NAMES  # noqa: F401
    from usdhand.samplehand.hand import make_sample_hand  # noqa: F401
    from usdhand.stages.registry import register as register_deformer  # noqa: F401
    from usdhand.usd.authoring import animate_file, rig_file, write_sample  # noqa: F401
    from usdhand.usd.bake import bake  # noqa: F401
    from usdhand.usd.rig_check import read_rig  # noqa: F401
    from usdhand.usd.rigio import write_rig  # noqa: F401
