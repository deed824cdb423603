"""Registration of the codeless ``HandRigAPI`` schema plugin shipped in ``schemas/``.

Must run before anything builds USD's schema registry (it is built lazily, once): ``import
usdhand`` does it. For usdview and other tools, set ``PXR_PLUGINPATH_NAME`` to
:func:`schema_dir` instead.
"""
from __future__ import annotations

import os
from pathlib import Path

SCHEMA_NAME = "HandRigAPI"
_registered = False


def schema_dir() -> Path:
    """The folder holding plugInfo.json and generatedSchema.usda."""
    env = os.environ.get("USDHAND_SCHEMA_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "schemas"


def register_schema() -> None:
    """Register the plugin once; a no-op when already found through PXR_PLUGINPATH_NAME."""
    global _registered
    if _registered:
        return
    from pxr import Plug

    if Plug.Registry().GetPluginWithName("usdHand") is None:
        Plug.Registry().RegisterPlugins(str(schema_dir()))
    _registered = True
