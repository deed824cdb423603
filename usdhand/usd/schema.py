"""Registration of the codeless ``HandRigAPI`` schema plugin shipped as ``usdhand.schemas``.

The plugin must be known before anything builds USD's plugin and schema registries (they are
built lazily, once). ``import usdhand`` calls :func:`register_schema`: when pxr is not loaded
yet, it only adds the plugin folder to ``PXR_PLUGINPATH_NAME``, which USD reads when its plugin
registry starts, so importing usdhand stays cheap and pxr loads only when a verb needs it;
when pxr is already loaded, it registers the folder with ``Plug.Registry`` directly. For
usdview and other tools, set ``PXR_PLUGINPATH_NAME`` to :func:`schema_dir` yourself.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from usdhand.resources import schema_dir

SCHEMA_NAME = "HandRigAPI"
PLUGIN_NAME = "usdHand"
_registered = False

__all__ = ["SCHEMA_NAME", "register_schema", "schema_dir"]


def _on_plugin_path(folder: Path) -> bool:
    """Whether ``PXR_PLUGINPATH_NAME`` already lists a folder holding this plugin."""
    for entry in os.environ.get("PXR_PLUGINPATH_NAME", "").split(os.pathsep):
        if not entry:
            continue
        info = Path(entry) / "plugInfo.json" if not entry.endswith(".json") else Path(entry)
        try:
            if info.resolve() == (folder / "plugInfo.json").resolve() or \
                    f'"{PLUGIN_NAME}"' in info.read_text(encoding="utf-8", errors="replace"):
                return True
        except OSError:
            continue
    return False


def register_schema() -> None:
    """Make the plugin known to USD once; a no-op when it is already on the plugin path."""
    global _registered
    if _registered:
        return
    folder = schema_dir()
    if any(name == "pxr" or name.startswith("pxr.") for name in sys.modules):
        from pxr import Plug  # lazy: start-up time

        if Plug.Registry().GetPluginWithName(PLUGIN_NAME) is None:
            Plug.Registry().RegisterPlugins(str(folder))
    elif not _on_plugin_path(folder):
        current = os.environ.get("PXR_PLUGINPATH_NAME")
        os.environ["PXR_PLUGINPATH_NAME"] = (f"{folder}{os.pathsep}{current}" if current
                                             else str(folder))
    _registered = True
