"""The one place pyrender is imported: headless EGL and the numpy-2 shim come first.

``PYOPENGL_PLATFORM`` must name the platform before PyOpenGL is first imported; usdhand
renders with EGL on Mesa's software rasterizer (llvmpipe) unless the caller chose another
platform (goldens are EGL only: OSMesa differs at silhouettes, see notes/platform.md).
pyrender 0.1.45 still uses ``np.infty``, which numpy 2 removed.
"""
from __future__ import annotations

import os
from types import ModuleType

import numpy as np


def pyrender() -> ModuleType:
    """Import pyrender for headless rendering (EGL by default)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    if not hasattr(np, "infty"):
        np.infty = np.inf
    import pyrender as module

    return module


def renderer_info() -> dict[str, str]:
    """The GL renderer and version strings of a throw-away 8x8 context, plus the Python
    packages that shape the pixels (recorded beside the golden images)."""
    from importlib.metadata import version

    pr = pyrender()
    r = pr.OffscreenRenderer(8, 8)
    try:
        from OpenGL import GL

        info = {"platform": os.environ["PYOPENGL_PLATFORM"],
                "renderer": GL.glGetString(GL.GL_RENDERER).decode(),
                "gl_version": GL.glGetString(GL.GL_VERSION).decode()}
    finally:
        r.delete()
    for pkg in ("pyrender", "PyOpenGL", "OpenImageIO", "numpy", "trimesh"):
        info[pkg] = version(pkg)
    return info
