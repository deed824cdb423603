"""Where pyrender is imported (here and, through :func:`pyrender`, in ``offscreen``):
headless EGL and the numpy-2 shim come first.

``PYOPENGL_PLATFORM`` must name the platform before PyOpenGL is first imported; usdhand
renders with EGL on Mesa's software rasterizer (llvmpipe) unless the caller chose another
platform (goldens are EGL only: OSMesa differs at silhouettes, see notes/platform.md).
pyrender 0.1.45 still uses ``np.infty``, which numpy 2 removed.
"""
from __future__ import annotations

import os
from types import ModuleType

import numpy as np


class RenderUnavailable(OSError):
    """No headless OpenGL context could be made (missing EGL/Mesa libraries)."""


def _unavailable(exc: BaseException) -> RenderUnavailable:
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
        import pyrender as module
    except (ImportError, OSError) as exc:  # PyOpenGL cannot load the platform's library
        raise _unavailable(exc) from exc
    return module


DEFAULT_SAMPLES = 0
"""Multisamples per pixel of ``usdhand render`` (0: one sample, edges smoothed by FXAA)."""


def offscreen_renderer(width: int, height: int, samples: int = 4):
    """A pyrender OffscreenRenderer drawing with ``samples`` multisamples per pixel (0: none),
    or :class:`RenderUnavailable` naming what to install."""
    try:
        from usdhand.render.offscreen import TunedOffscreenRenderer

        return TunedOffscreenRenderer(width, height, samples)
    except RenderUnavailable:
        raise
    except Exception as exc:  # pyrender raises ValueError, RuntimeError or GL errors here
        raise _unavailable(exc) from exc


def renderer_info() -> dict[str, str]:
    """The GL renderer and version strings of a throw-away 8x8 context, plus the Python
    packages that shape the pixels (recorded beside the golden images)."""
    from importlib.metadata import version

    r = offscreen_renderer(8, 8)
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
