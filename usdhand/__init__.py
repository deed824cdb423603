"""usdhand: spline-based hand rigging and deformation for USD pipelines.

Implements Lee, Yoon and Kim, "Human Hand Deformation with Splines". Importing the package
registers the ``HandRigAPI`` schema plugin (see :mod:`usdhand.usd.schema`) before anything
builds USD's schema registry.

Python API (see README)::

    import usdhand
    asset = usdhand.load_hand("hand.glb")          # or usdhand.make_sample_hand()
    rig = usdhand.build_rig(asset)
    points = rig.deform({"index_mp_flex": 60.0})   # (frames, vertices, 3)
    usdhand.rig_file("hand.glb", "rigged.usda")
    usdhand.animate_file("rigged.usda", "fist", "fist.usda")
    usdhand.bake("fist.usda", "fist_baked.usdc")
"""
from __future__ import annotations

from usdhand.usd.schema import register_schema as _register_schema

_register_schema()

# ruff: noqa: E402  (the schema must be registered first)
from usdhand.deformers.registry import register as register_deformer
from usdhand.io.asset import HandAsset
from usdhand.io.loaders import load_hand
from usdhand.io.sample import make_sample_hand
from usdhand.rig.build import build_rig
from usdhand.rig.model import HandRig
from usdhand.rig.skeleton import DOF_NAMES
from usdhand.usd.authoring import animate_file, rig_file, write_sample
from usdhand.usd.bake import bake
from usdhand.usd.rigio import read_rig, write_rig

__version__ = "0.1.0"

__all__ = [
    # hands
    "HandAsset", "load_hand", "make_sample_hand",
    # rigs
    "HandRig", "build_rig", "DOF_NAMES", "read_rig", "write_rig",
    # files (the CLI verbs)
    "write_sample", "rig_file", "animate_file", "bake",
    # extension
    "register_deformer",
]
