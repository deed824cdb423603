"""pyrender's offscreen renderer tuned for Mesa's software rasterizer (llvmpipe): a chosen
multisample count, a mesh shader with constant light counts, and only the read-back
``usdhand render`` uses.

pyrender 0.1.45 (pinned exactly in pyproject.toml) is used as it is; :class:`TunedRenderer`
overrides these parts of ``pyrender.renderer.Renderer`` (private API of 0.1.45; re-check them
when pyrender moves):

- ``_configure_main_framebuffer``, ``_delete_main_framebuffer``, ``_read_main_framebuffer``:
  pyrender draws into a fixed 4x multisampled framebuffer, resolves it and reads colour and
  depth, converting depth to linear units on the CPU. On llvmpipe 4x multisampling nearly
  doubles a view's draw time (llvmpipe offers 4x only: 2x means 4x there). ``samples`` > 0
  sets up the same resolve with that many samples; 0 draws straight into a single-sampled
  framebuffer.
  Depth comes back as window depth in [0, 1) (0 where nothing was drawn): ordered like
  distance, which is all coverage masks and the guide overlay need.
- ``render`` and the shader program cache: pyrender's ``mesh.frag`` loops over
  ``n_directional_lights`` (and point and spot lights), uniforms, so llvmpipe compiles
  loops of unknown length over dynamically indexed uniform arrays, slower than the
  same shader with the counts fixed (same pixels to one level in 255; docs/performance.md).
  The program here is pyrender's own ``mesh.frag`` with
  those three uniforms turned into constants of the scene's light counts (a program per
  combination of counts, cached like pyrender's others).
"""
from __future__ import annotations

import os

import numpy as np

from usdhand.render.glplatform import pyrender

_pr = pyrender()  # PYOPENGL_PLATFORM and the numpy shim before OpenGL is first imported
import OpenGL.contextdata  # noqa: E402 - after the platform is chosen
from OpenGL import GL  # noqa: E402
from pyrender.constants import RenderFlags  # noqa: E402
from pyrender.renderer import Renderer  # noqa: E402
from pyrender.shader_program import ShaderProgram, ShaderProgramCache  # noqa: E402

LIGHT_COUNTS = ("n_directional_lights", "n_spot_lights", "n_point_lights")
"""The mesh shader's light-count uniforms, in the order of ``_compute_max_n_lights``."""
_FIXED = "USDHAND_FIXED_"
"""Prefix of the defines carrying the counts (appears nowhere in pyrender's shaders)."""


class FixedLightsProgram(ShaderProgram):
    """pyrender's ShaderProgram whose fragment shader has constant light counts, from the
    defines ``USDHAND_FIXED_<uniform name>``."""

    def _load(self, shader_filename: str) -> str:
        text = super()._load(shader_filename)
        if shader_filename != self.fragment_shader:
            return text
        for name in LIGHT_COUNTS:
            decl = f"uniform int {name};"
            if decl not in text:
                raise RuntimeError(f"{shader_filename}: no '{decl}' (pyrender's mesh shader "
                                   "changed; see usdhand/render/offscreen.py)")
            text = text.replace(decl, f"const int {name} = {int(self.defines[_FIXED + name])};")
        return text


class FixedLightsProgramCache(ShaderProgramCache):
    """pyrender's program cache; the mesh program is a :class:`FixedLightsProgram` for the
    light counts last set in :attr:`light_counts`."""

    def __init__(self) -> None:
        super().__init__()
        self.light_counts: tuple[int, int, int] | None = None

    def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
        if fragment_shader != "mesh.frag" or self.light_counts is None:
            return super().get_program(vertex_shader, fragment_shader, geometry_shader, defines)
        defines = {**(defines or {}),
                   **{_FIXED + n: c for n, c in zip(LIGHT_COUNTS, self.light_counts)}}
        key = (OpenGL.contextdata.getContext(), vertex_shader, fragment_shader,
               geometry_shader, tuple(sorted(defines.items())))
        if key not in self._program_cache:
            vs, fs, gs = (None if name is None else os.path.join(self.shader_dir, name)
                          for name in (vertex_shader, fragment_shader, geometry_shader))
            self._program_cache[key] = FixedLightsProgram(vs, fs, gs, defines)
        return self._program_cache[key]


class TunedRenderer(Renderer):
    """A pyrender Renderer whose offscreen framebuffer has ``samples`` samples per pixel and
    whose mesh shader has the scene's light counts as constants."""

    def __init__(self, width: int, height: int, samples: int = 4) -> None:
        super().__init__(width, height)
        if samples < 0:
            raise ValueError(f"samples {samples}: must be 0 (no multisampling) or more")
        self.samples = int(samples)
        self._program_cache = FixedLightsProgramCache()

    def render(self, scene, flags, seg_node_map=None):
        # the counts _bind_lighting sets as uniforms, made constants of the mesh program
        most = self._compute_max_n_lights(flags)
        have = (scene.directional_light_nodes, scene.spot_light_nodes, scene.point_light_nodes)
        self._program_cache.light_counts = tuple(min(len(h), m) for h, m in zip(have, most))
        return super().render(scene, flags, seg_node_map)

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


class TunedOffscreenRenderer(_pr.OffscreenRenderer):
    """pyrender's OffscreenRenderer (EGL/OSMesa context handling unchanged) drawing with a
    :class:`TunedRenderer` of ``samples`` samples per pixel."""

    def __init__(self, width: int, height: int, samples: int = 4) -> None:
        self.samples = samples
        super().__init__(width, height)

    def delete(self) -> None:
        """Free the GL objects and the context (pyrender's delete also runs a full garbage
        collection at the end of every render job, which nothing here needs)."""
        if self._renderer is None:
            return
        self._platform.make_current()
        self._renderer.delete()
        self._platform.delete_context()
        self._renderer = self._platform = None

    def _create(self) -> None:
        super()._create()  # the context, and a stock Renderer (it holds no GL objects yet)
        self._renderer = TunedRenderer(self.viewport_width, self.viewport_height,
                                       self.samples)
