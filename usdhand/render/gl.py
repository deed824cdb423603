"""The offscreen renderer and the GL facts recorded beside the golden images (pyrender is
imported by :mod:`usdhand.render.glplatform`)."""
from __future__ import annotations

import os

from usdhand.render.glplatform import RenderUnavailable, unavailable

DEFAULT_SAMPLES = 0
"""Multisamples per pixel of ``usdhand render`` (0: one sample, edges smoothed by FXAA)."""


def offscreen_renderer(width: int, height: int, samples: int = 4):
    """A pyrender OffscreenRenderer drawing with ``samples`` multisamples per pixel (0: none),
    or :class:`RenderUnavailable` naming what to install."""
    try:
        from usdhand.render.offscreen import TunedOffscreenRenderer  # lazy: start-up time

        return TunedOffscreenRenderer(width, height, samples)
    except RenderUnavailable:
        raise
    except Exception as exc:  # pyrender raises ValueError, RuntimeError or GL errors here
        raise unavailable(exc) from exc


def renderer_info() -> dict[str, str]:
    """The GL renderer and version strings of a throw-away 8x8 context, plus the Python
    packages that shape the pixels (recorded beside the golden images)."""
    from importlib.metadata import version  # lazy: start-up time

    r = offscreen_renderer(8, 8)
    try:
        from OpenGL import GL  # lazy: start-up time

        info = {"platform": os.environ["PYOPENGL_PLATFORM"],
                "renderer": GL.glGetString(GL.GL_RENDERER).decode(),
                "gl_version": GL.glGetString(GL.GL_VERSION).decode()}
    finally:
        r.delete()
    for pkg in ("pyrender", "PyOpenGL", "OpenImageIO", "numpy", "trimesh"):
        info[pkg] = version(pkg)
    return info
