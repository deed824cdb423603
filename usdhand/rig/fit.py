"""Does the mesh fit its skeleton as a hand's skin? Rules run before a rig is built (no pxr).

The method binds every vertex to the finger sweeps and the palm surface; a mesh that is not a
hand around its skeleton (a box or a sphere carrying a hand's joints, a skeleton far from its
mesh) would rig into something that folds nowhere, and fail later, at bake time, with no
file named. These rules refuse it at rig time, per finger: the joints lie within the mesh's
bounds, each phalanx has skin near it, and the skin encloses it (rays cast from the bone
across it hit the surface within about its length in most directions, as a finger's skin
does; the flat faces of a box beside the fingers do not). Like :data:`MESH_RULES`, each rule
is a small object (:class:`FitRule`); :func:`check_fit` runs them and raises one
:class:`NotAHandError` naming the input and the first finger that failed.
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np

from usdhand.anatomy import FINGERS, chain
from usdhand.errors import RigError
from usdhand.geometry.raycast import pair_hits
from usdhand.problems import Problem, Rule, errors
from usdhand.rig.skeleton import JOINT_INDEX, HandFrame

BOUNDS_MARGIN = 0.1
"""How far (in hand lengths, wrist to middle tip) a joint may lie outside the mesh's bounding
box (skeletons of real rigs put fingertip joints at or just past the skin)."""
MIN_NEAR = 3
"""Vertices needed within one bone length of a phalanx's middle (a cross-section's worth)."""
ENCLOSE = 1.0
"""A ray from the bone across a phalanx must hit the skin within this many bone lengths."""
ENCLOSED_FRACTION = 0.75
"""The fraction of those rays that must (rays near a phalanx's base may leave between two
fingers). Measured (lowest over each digit's phalanges): the sample hand at 1,500, 7,500 and
30,000 vertices, both sides, 0.958; the real glTF hand 0.917; a box carrying the sample
hand's skeleton (8 to 80 quads a side) 0.583 at most (the thumb), 0.375 for the fingers."""
STATIONS = (0.25, 0.5, 0.75)
"""Where along each phalanx rays are cast (fractions of its length)."""
DIRECTIONS = 8
"""Rays per station, evenly around the bone."""


class NotAHandError(RigError):
    """A mesh that does not fit its skeleton as a hand's skin; the message names the input
    and the finger."""


def phalanges(finger: str) -> list[tuple[str, int, int]]:
    """(name, proximal joint, distal joint) of each phalanx of ``finger``: proximal, middle
    and distal (the thumb has no middle one); the metacarpals lie in the palm, not a tube."""
    names = chain(finger)[1:]
    kinds = ("proximal", "distal") if finger == "thumb" else ("proximal", "middle", "distal")
    return [(f"{k} phalanx", JOINT_INDEX[a], JOINT_INDEX[b])
            for k, a, b in zip(kinds, names[:-1], names[1:])]


class FitRule(Rule):
    """A rule over a mesh and its rest skeleton: ``check(points (N, 3), triangles (T, 3),
    joints (25, 3), frame)``; ``where`` of each problem is a finger name."""

    def check(self, points, triangles, joints, frame: HandFrame) -> Iterator[Problem]:
        raise NotImplementedError


class JointsInsideBounds(FitRule):
    name = "jointsInsideBounds"
    description = "every joint lies within the mesh's bounding box (give or take 10% of L)"

    def check(self, points, triangles, joints, frame):
        lo, hi = points.min(axis=0), points.max(axis=0)
        out = np.maximum(lo - joints, joints - hi).max(axis=1) / frame.length
        for finger in ("wrist",) + FINGERS:
            ids = [0] if finger == "wrist" else [JOINT_INDEX[n] for n in chain(finger)]
            j = ids[int(np.argmax(out[ids]))]
            if out[j] > BOUNDS_MARGIN:
                name = "wrist" if finger == "wrist" else chain(finger)[ids.index(j)]
                yield self.error(finger, f"joint {name} lies {out[j]:.3g} hand lengths "
                                 "outside the mesh's bounding box (is the skeleton this "
                                 "mesh's, in its units?)")


class PhalangesHaveSkin(FitRule):
    name = "phalangesHaveSkin"
    description = f"each phalanx has >= {MIN_NEAR} vertices within its length of its middle"

    def check(self, points, triangles, joints, frame):
        from scipy.spatial import cKDTree  # lazy: start-up time

        tree = cKDTree(points)
        for finger in FINGERS:
            for bone, a, b in phalanges(finger):
                length = float(np.linalg.norm(joints[b] - joints[a]))
                near = len(tree.query_ball_point(0.5 * (joints[a] + joints[b]), length))
                if near < MIN_NEAR:
                    yield self.error(finger, f"no skin around the {bone}: {near} "
                                     f"vertices within {length:.3g} (its length) of it")
                    break


class PhalangesEnclosed(FitRule):
    name = "phalangesEnclosed"
    description = ("the skin surrounds each phalanx: rays across the bone hit it within "
                   f"{ENCLOSE:g} bone length in {ENCLOSED_FRACTION:.0%} of directions")

    def check(self, points, triangles, joints, frame):
        if not len(triangles):
            yield self.error("mesh", "no faces")
            return
        spheres = TriangleSpheres(points, triangles)
        for finger in FINGERS:
            for bone, a, b in phalanges(finger):
                frac = spheres.enclosed_fraction(joints[a], joints[b], frame.palm_normal)
                if frac < ENCLOSED_FRACTION:
                    yield self.error(finger, f"the mesh does not enclose the {bone} (rays "
                                     f"across it hit the surface within its length in "
                                     f"{frac:.0%} of directions; a finger's skin, in over 90%)")
                    break


class TriangleSpheres:
    """A mesh's triangles with their bounding spheres, to cast rays at the few near a bone."""

    def __init__(self, points: np.ndarray, triangles: np.ndarray) -> None:
        from scipy.spatial import cKDTree  # lazy: start-up time

        self.points, self.triangles = points, triangles
        corners = points[triangles]
        self.centres = corners.mean(axis=1)
        self.radii = np.linalg.norm(corners - self.centres[:, None], axis=2).max(axis=1)
        self.tree = cKDTree(self.centres)

    def enclosed_fraction(self, a: np.ndarray, b: np.ndarray, up: np.ndarray) -> float:
        """The fraction of rays cast across the bone ``a``-``b`` (at :data:`STATIONS`, in
        :data:`DIRECTIONS` directions perpendicular to it, the first along ``up``) that hit
        the surface within :data:`ENCLOSE` bone lengths. Each ray is tested against the
        triangles whose bounding sphere it passes through, in the bone's units (the bone
        from 0 to 1), so neither the mesh's density nor its scale changes the cost or the
        result."""
        length = float(np.linalg.norm(b - a))
        if length <= 0:
            return 0.0
        axis = (b - a) / length
        n = up - up.dot(axis) * axis
        if np.linalg.norm(n) < 1e-9:  # the bone along the palm normal: any perpendicular
            n = np.cross(axis, np.eye(3)[int(np.argmin(np.abs(axis)))])
        n /= np.linalg.norm(n)
        ang = 2 * np.pi * np.arange(DIRECTIONS) / DIRECTIONS
        dirs = np.cos(ang)[:, None] * n + np.sin(ang)[:, None] * np.cross(axis, n)
        o = np.repeat(np.outer(STATIONS, axis), DIRECTIONS, axis=0)
        d = np.tile(dirs, (len(STATIONS), 1))
        # the triangles near any ray (a ball around the stations), then near each ray
        lo, hi = min(STATIONS), max(STATIONS)
        ball = self.tree.query_ball_point(a + 0.5 * (lo + hi) * (b - a), length * (
            ENCLOSE + 0.5 * (hi - lo)) + float(self.radii.max()))
        idx = np.asarray(ball, dtype=np.int64)
        if not len(idx):
            return 0.0
        c = (self.centres[idx] - a) / length
        r = self.radii[idx] / length
        verts = (self.points - a) / length
        best = np.full(len(o), np.inf)
        for j, station in enumerate(STATIONS):  # the rays of a station lie in one plane
            flat = np.abs(c @ axis - station) <= r
            rays = slice(j * DIRECTIONS, (j + 1) * DIRECTIONS)
            rel = c[flat][None] - o[rays, None]                        # (rays, triangles, 3)
            along = np.clip(np.einsum("rkc,rc->rk", rel, d[rays]), 0.0, ENCLOSE)
            gap = rel - along[..., None] * d[rays, None]
            ray, k = np.nonzero(np.einsum("rkc,rkc->rk", gap, gap) <= r[flat][None] ** 2)
            t = pair_hits(o[rays], d[rays], verts, self.triangles, ray, idx[flat][k])
            np.minimum.at(best[rays], ray, t)
        return float(np.mean(best <= ENCLOSE))


FIT_RULES: list[FitRule] = [JointsInsideBounds(), PhalangesHaveSkin(), PhalangesEnclosed()]
"""The rules :func:`check_fit` runs, in order (a rule runs only when the ones before it found
no error: enclosure means nothing for a skeleton outside its mesh)."""


def validate_fit(points: np.ndarray, triangles: np.ndarray, joints: np.ndarray,
                 frame: HandFrame, rules: Iterable[FitRule] | None = None) -> list[Problem]:
    """Every problem the fit rules find, stopping after the first rule that finds an error."""
    pts = np.asarray(points, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    jts = np.asarray(joints, dtype=np.float64)
    out: list[Problem] = []
    for rule in (FIT_RULES if rules is None else rules):
        out += rule.run(pts, tri, jts, frame)
        if errors(out):
            break
    return out


def check_fit(points: np.ndarray, triangles: np.ndarray, joints: np.ndarray,
              frame: HandFrame, where: str) -> None:
    """Raise :class:`NotAHandError` (one line: ``where``, the finger, why) when the mesh is not
    a hand around its skeleton."""
    found = errors(validate_fit(points, triangles, joints, frame))
    if found:
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        raise NotAHandError(f"{where}: not a hand around its skeleton: {found[0]}{more}")
