"""Where pyrender is imported: headless EGL and the numpy-2 shim come first.

``PYOPENGL_PLATFORM`` must name the platform before PyOpenGL is first imported; usdhand
renders with EGL on Mesa's software rasterizer (llvmpipe) unless the caller chose another
platform (the golden images are EGL only: OSMesa's rasterizer differs at silhouettes).
pyrender 0.1.45 still uses ``np.infty``, which numpy 2 removed.
"""
from __future__ import annotations

import os
from types import ModuleType

import numpy as np


class RenderUnavailable(OSError):
    """No headless OpenGL context could be made (missing EGL/Mesa libraries)."""


def unavailable(exc: BaseException) -> RenderUnavailable:
    platform = os.environ.get("PYOPENGL_PLATFORM")
    return RenderUnavailable(
        f"cannot create a headless OpenGL context (PYOPENGL_PLATFORM={platform}: {exc}); "
        "on Debian/Ubuntu install libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libgbm1")


def pyrender() -> ModuleType:
    """Import pyrender for headless rendering (EGL by default)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    if not hasattr(np, "infty"):
        np.infty = np.inf
    try:
        import pyrender as module  # lazy: start-up time
    except (ImportError, OSError) as exc:  # PyOpenGL cannot load the platform's library
        raise unavailable(exc) from exc
    return module
