"""pyrender's offscreen renderer with a chosen multisample count, reading back only what
``usdhand render`` uses.

pyrender 0.1.45 (pinned exactly in pyproject.toml) draws offscreen into a fixed 4x
multisampled framebuffer, resolves it into a single-sampled one and reads colour and depth,
converting the depth to linear units on the CPU. On Mesa's llvmpipe the 4x multisampling is
most of a 512x512 view's cost (about 45 of 50 ms draw time; llvmpipe offers 4x only, so 2x
means 4x there). :class:`SampledRenderer` overrides the two framebuffer methods of
``pyrender.renderer.Renderer`` it relies on (``_configure_main_framebuffer`` and
``_read_main_framebuffer``, plus ``_delete_main_framebuffer``; private API of 0.1.45, so
re-check them when pyrender moves): ``samples`` > 0 sets up the same resolve pipeline with
that many samples, 0 draws straight into a single-sampled framebuffer. Depth comes back as
window depth in [0, 1) (0 where nothing was drawn): ordered like distance, which is all
coverage masks and the guide overlay need, without pyrender's per-pixel conversion.
"""
from __future__ import annotations

import numpy as np

from usdhand.render.gl import pyrender

_pr = pyrender()  # PYOPENGL_PLATFORM and the numpy shim before OpenGL is first imported
from OpenGL import GL
from pyrender.constants import RenderFlags
from pyrender.renderer import Renderer


class SampledRenderer(Renderer):
    """A pyrender Renderer whose offscreen framebuffer has ``samples`` samples per pixel."""

    def __init__(self, width: int, height: int, samples: int = 4) -> None:
        super().__init__(width, height)
        if samples < 0:
            raise ValueError(f"samples {samples}: must be 0 (no multisampling) or more")
        self.samples = int(samples)

    def _configure_main_framebuffer(self) -> None:
        if self._main_fb is not None and self._main_fb_dims != (self.viewport_width,
                                                                  self.viewport_height):
            self._delete_main_framebuffer()
        if self._main_fb is not None:
            return
        w, h = self.viewport_width, self.viewport_height
        self._main_fb, self._main_cb, self._main_db = _framebuffer(w, h, 0)
        if self.samples:
            self._main_fb_ms, self._main_cb_ms, self._main_db_ms = _framebuffer(w, h,
                                                                                self.samples)
        else:  # draw into the single-sampled framebuffer itself
            self._main_fb_ms, self._main_cb_ms, self._main_db_ms = (
                self._main_fb, self._main_cb, self._main_db)
        self._main_fb_dims = (w, h)

    def _delete_main_framebuffer(self) -> None:
        if self._main_fb is not None:
            fbs = {self._main_fb, self._main_fb_ms}
            GL.glDeleteFramebuffers(len(fbs), list(fbs))
            rbs = {self._main_cb, self._main_db, self._main_cb_ms, self._main_db_ms}
            GL.glDeleteRenderbuffers(len(rbs), list(rbs))
        self._main_fb = self._main_cb = self._main_db = None
        self._main_fb_ms = self._main_cb_ms = self._main_db_ms = None
        self._main_fb_dims = (None, None)

    def _read_main_framebuffer(self, scene, flags):
        """Colour (H, W, 3|4) uint8 and window depth (H, W) float32, 0 where empty."""
        w, h = self._main_fb_dims
        if self._main_fb_ms != self._main_fb:  # resolve the samples
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
            GL.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR)
            GL.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL.GL_DEPTH_BUFFER_BIT, GL.GL_NEAREST)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
        raw = GL.glReadPixels(0, 0, w, h, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT)
        depth = np.frombuffer(raw, dtype=np.float32).reshape(h, w)[::-1]
        depth = np.where(depth < 1.0, depth, np.float32(0.0))
        if flags & RenderFlags.DEPTH_ONLY:
            return depth
        fmt, n = (GL.GL_RGBA, 4) if flags & RenderFlags.RGBA else (GL.GL_RGB, 3)
        color = np.frombuffer(GL.glReadPixels(0, 0, w, h, fmt, GL.GL_UNSIGNED_BYTE),
                              dtype=np.uint8).reshape(h, w, n)[::-1].copy()
        return color, depth


def _framebuffer(width: int, height: int, samples: int) -> tuple[int, int, int]:
    """A framebuffer with RGBA colour and 24-bit depth renderbuffers (``samples`` > 0:
    multisampled), as pyrender makes them; returns (framebuffer, colour, depth)."""
    color, depth = GL.glGenRenderbuffers(2)
    for rb, fmt in ((color, GL.GL_RGBA), (depth, GL.GL_DEPTH_COMPONENT24)):
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
        if samples:
            GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, samples, fmt, width, height)
        else:
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, fmt, width, height)
    fb = GL.glGenFramebuffers(1)
    GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
    GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0,
                                 GL.GL_RENDERBUFFER, color)
    GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT,
                                 GL.GL_RENDERBUFFER, depth)
    return int(fb), int(color), int(depth)


class SampledOffscreenRenderer(_pr.OffscreenRenderer):
    """pyrender's OffscreenRenderer (EGL/OSMesa context handling unchanged) drawing with a
    :class:`SampledRenderer` of ``samples`` samples per pixel."""

    def __init__(self, width: int, height: int, samples: int = 4) -> None:
        self.samples = samples
        super().__init__(width, height)

    def delete(self) -> None:
        """Free the GL objects and the context (pyrender's delete also runs a full garbage
        collection, ~0.1 s at the end of every render job, which nothing here needs)."""
        if self._renderer is None:
            return
        self._platform.make_current()
        self._renderer.delete()
        self._platform.delete_context()
        self._renderer = self._platform = None

    def _create(self) -> None:
        super()._create()  # the context, and a stock Renderer (it holds no GL objects yet)
        self._renderer = SampledRenderer(self.viewport_width, self.viewport_height,
                                         self.samples)
