"""A pyrender scene for looking at a hand: framing camera, three-point lights, skin material.

The camera frames the bounding sphere of everything it will show (all frames of an
animation, so the camera holds still) and orbits the stage's up axis for turntables. The
lights ride with the camera (key upper left, fill right, rim behind), so every view of a
turntable is lit alike. Guides (sweep curves, key points, ...) are drawn in a second pass and
composited over the skin: opaque where they are in front of it, see-through where inside.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Self

import numpy as np

from usdhand.errors import UsdhandError
from usdhand.geometry.mesh import vertex_face_matrix, vertex_normals
from usdhand.render.antialias import fxaa
from usdhand.render.gl import DEFAULT_SAMPLES, offscreen_renderer
from usdhand.render.glplatform import pyrender

BACKGROUND = np.array([0.20, 0.21, 0.24])
"""Clear colour (linear 0..1): dark blue-grey, far from any skin or weight colour."""
SKIN = np.array([0.80, 0.56, 0.46])
"""Base colour of the skin material."""
YFOV = np.radians(30.0)
AZIMUTH, ELEVATION = 30.0, 20.0
"""Default view: degrees around the up axis from the front, and above the horizon."""
GUIDE_SEEN_THROUGH = 0.55
"""Opacity of guide pixels that lie inside (behind) the skin."""

# (direction towards the light in camera space, intensity, colour)
LIGHTS = (
    ((-1.0, 0.9, 1.0), 3.2, (1.0, 0.96, 0.90)),   # key
    ((1.2, 0.0, 0.7), 1.3, (0.85, 0.90, 1.0)),    # fill
    ((0.2, 1.0, -1.2), 2.6, (1.0, 1.0, 1.0)),     # rim
)


def up_vector(up_axis: str) -> np.ndarray:
    return np.array([0.0, 0.0, 1.0]) if str(up_axis).upper() == "Z" else np.array([0.0, 1.0, 0.0])


def front_vector(up_axis: str) -> np.ndarray:
    """Where the default camera sits: +Z for Y-up stages, -Y for Z-up (USD's conventions)."""
    return np.array([0.0, -1.0, 0.0]) if str(up_axis).upper() == "Z" else np.array([0.0, 0.0, 1.0])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world 4x4 looking from ``eye`` at ``target`` (camera looks down -z)."""
    z = eye - target
    z = z / np.linalg.norm(z)
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-9:  # looking straight along up
        x = np.cross(np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 0.0, 1.0]),
                     z)
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, np.cross(z, x), z, eye
    return m


@dataclass
class Framing:
    """The sphere the camera keeps in view and the stage's up axis."""

    center: np.ndarray
    radius: float
    up_axis: str = "Y"

    @classmethod
    def of(cls, points: np.ndarray, up_axis: str = "Y") -> Framing:
        """Bounding sphere (about the box centre) of points shaped (N, 3) or (F, N, 3)."""
        flat = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        center = (flat.min(axis=0) + flat.max(axis=0)) / 2
        radius = float(np.sqrt(((flat - center) ** 2).sum(axis=1).max()))
        if not np.isfinite(radius) or radius <= 0:
            raise UsdhandError("nothing to frame: the points are empty, degenerate or not finite")
        return cls(center, radius, up_axis)

    def camera_pose(self, aspect: float, azimuth: float = AZIMUTH,
                    elevation: float = ELEVATION) -> np.ndarray:
        """Camera-to-world pose at ``azimuth``/``elevation`` degrees that fits the sphere."""
        fov = min(YFOV, 2 * np.arctan(np.tan(YFOV / 2) * aspect))
        dist = 1.02 * self.radius / np.sin(fov / 2)
        up, front = up_vector(self.up_axis), front_vector(self.up_axis)
        side = np.cross(up, front)
        az, el = np.radians(azimuth), np.radians(elevation)
        d = np.cos(el) * (np.cos(az) * front + np.sin(az) * side) + np.sin(el) * up
        return look_at(self.center + dist * d, self.center, up)

    def clip(self, pose: np.ndarray) -> tuple[float, float]:
        dist = float(np.linalg.norm(pose[:3, 3] - self.center))
        return max(dist - 1.5 * self.radius, 1e-3 * self.radius), dist + 1.5 * self.radius


def _light_pose(toward: np.ndarray) -> np.ndarray:
    """Camera-space pose of a directional light shining from ``toward`` at the subject."""
    z = np.asarray(toward, dtype=np.float64)
    return look_at(z / np.linalg.norm(z), np.zeros(3), np.array([0.0, 1.0, 0.0]))


@dataclass
class GuideGeometry:
    """Triangles to draw as guides: vertices (V, 3), faces (T, 3), colours (V, 3)."""

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray

    @staticmethod
    def concatenate(parts: list[GuideGeometry]) -> GuideGeometry:
        offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
        return GuideGeometry(np.concatenate([p.vertices for p in parts]),
                             np.concatenate([p.faces + o for p, o in zip(parts, offsets)]),
                             np.concatenate([p.colors for p in parts]))


def tubes(points: np.ndarray, counts: np.ndarray, colors: np.ndarray, radius: float,
          sides: int = 8) -> GuideGeometry:
    """Polyline curves (points split by ``counts``) as tubes of ``radius``: one open prism per
    segment, coloured by its first point."""
    ends = np.cumsum(counts)
    first = np.concatenate([np.arange(e - c, e - 1) for c, e in zip(counts, ends)])
    a, b = points[first], points[first + 1]
    axis = b - a
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    ang = 2 * np.pi * np.arange(sides) / sides
    ring = radius * (np.cos(ang)[None, :, None] * u[:, None]
                     + np.sin(ang)[None, :, None] * v[:, None])
    verts = np.concatenate([a[:, None] + ring, b[:, None] + ring], axis=1)  # (S, 2 sides, 3)
    i = np.arange(sides)
    j = (i + 1) % sides
    quad = np.concatenate([np.stack([i, j, sides + j], 1), np.stack([i, sides + j, sides + i], 1)])
    base = (np.arange(len(a)) * 2 * sides)[:, None, None]
    faces = (quad[None] + base).reshape(-1, 3)
    cols = np.repeat(colors[first], 2 * sides, axis=0)
    return GuideGeometry(verts.reshape(-1, 3), faces, cols)


def spheres(points: np.ndarray, colors: np.ndarray, radius: float) -> GuideGeometry:
    """A small icosphere at every point."""
    import trimesh  # lazy: start-up time

    ico = trimesh.creation.icosphere(subdivisions=1, radius=radius)
    nv = len(ico.vertices)
    verts = (points[:, None, :] + ico.vertices[None]).reshape(-1, 3)
    faces = (ico.faces[None] + (np.arange(len(points)) * nv)[:, None, None]).reshape(-1, 3)
    return GuideGeometry(verts, faces, np.repeat(colors, nv, axis=0))


class HandRenderer:
    """One pyrender scene and renderer for one mesh topology, reused for every image.

    Use as a context manager (or call :meth:`close`): the GL context is freed by
    ``renderer.delete()``. ``samples`` is the multisample count; with 0 (the default) each
    image is drawn with one sample per pixel and its edges smoothed by :func:`fxaa`.
    """

    def __init__(self, triangles: np.ndarray, size: tuple[int, int],
                 seam: np.ndarray | None = None, samples: int = DEFAULT_SAMPLES) -> None:
        pr = pyrender()
        self._pr = pr
        self.width, self.height = size
        self.triangles = np.asarray(triangles, dtype=np.int64)
        self.seam = seam
        self._incidence = None
        self.scene = pr.Scene(bg_color=[*BACKGROUND, 1.0], ambient_light=[0.06, 0.06, 0.07])
        self.camera = pr.PerspectiveCamera(yfov=YFOV, aspectRatio=self.width / self.height)
        self.camera_node = self.scene.add(self.camera, pose=np.eye(4))
        for toward, intensity, color in LIGHTS:
            light = pr.DirectionalLight(color=np.array(color), intensity=intensity)
            self.scene.add(light, pose=_light_pose(np.array(toward)), parent_node=self.camera_node)
        self.skin = pr.MetallicRoughnessMaterial(baseColorFactor=[*SKIN, 1.0], metallicFactor=0.0,
                                                 roughnessFactor=0.6)
        self.painted = pr.MetallicRoughnessMaterial(baseColorFactor=[1.0, 1.0, 1.0, 1.0],
                                                    metallicFactor=0.0, roughnessFactor=0.6)
        self._hand_node = None
        self._guide_node = None
        self.samples = samples
        self.renderer = offscreen_renderer(self.width, self.height, samples)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.delete()
            self.renderer = None

    def _replace(self, node, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray,
                 colors: np.ndarray | None, material):
        if node is not None:
            self.scene.remove_node(node)
        prim = self._pr.Primitive(
            positions=vertices.astype(np.float32), normals=normals.astype(np.float32),
            indices=faces.astype(np.uint32), material=material,
            color_0=None if colors is None else np.asarray(colors, dtype=np.float32))
        return self.scene.add(self._pr.Mesh([prim]))

    def set_hand(self, points: np.ndarray, colors: np.ndarray | None = None) -> None:
        """Show the mesh with these points (N, 3); ``colors`` (N, 3) paints it, else skin."""
        if self._incidence is None:
            self._incidence = vertex_face_matrix(self.triangles, len(points))
        normals = vertex_normals(points, self.triangles, self._incidence, self.seam)
        self._hand_node = self._replace(self._hand_node, points, self.triangles, normals,
                                        colors, self.skin if colors is None else self.painted)

    def set_guides(self, guides: GuideGeometry | None) -> None:
        """Guide triangles drawn over the hand (None: no guides)."""
        if guides is None:
            if self._guide_node is not None:
                self.scene.remove_node(self._guide_node)
            self._guide_node = None
            return
        normals = vertex_normals(guides.vertices, guides.faces)
        self._guide_node = self._replace(self._guide_node, guides.vertices, guides.faces,
                                         normals, guides.colors, self.painted)

    def render(self, framing: Framing, azimuth: float = AZIMUTH, elevation: float = ELEVATION,
               finish: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """RGB uint8 (H, W, 3) and a coverage mask (H, W) of the hand (guides excluded).

        ``finish=False`` returns the image before :meth:`finish` (FXAA when drawn with one
        sample), so a caller can anti-alias on another thread while the next view draws."""
        pose = framing.camera_pose(self.width / self.height, azimuth, elevation)
        self.camera.znear, self.camera.zfar = framing.clip(pose)
        self.scene.set_pose(self.camera_node, pose)
        guides = self._guide_node
        if guides is not None:
            guides.mesh.is_visible = False
        color, depth = self.renderer.render(self.scene)
        if guides is None:
            return self.finish(color) if finish else color, depth > 0
        guides.mesh.is_visible = True
        self._hand_node.mesh.is_visible = False
        g_color, g_depth = self.renderer.render(self.scene)
        self._hand_node.mesh.is_visible = True
        hit = g_depth > 0
        front = hit & ((depth == 0) | (g_depth <= depth))
        alpha = np.where(front, 1.0, np.where(hit, GUIDE_SEEN_THROUGH, 0.0))[..., None]
        out = alpha * g_color + (1 - alpha) * color
        out = np.round(out).astype(np.uint8)
        return self.finish(out) if finish else out, depth > 0

    def finish(self, rgb: np.ndarray) -> np.ndarray:
        """The image of ``render(..., finish=False)`` as ``render`` returns it: edges smoothed
        by FXAA when drawn with one sample per pixel, as it is otherwise."""
        return fxaa(rgb) if self.samples == 0 else rgb
