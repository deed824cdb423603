"""Checks of an imported mesh before it is rigged (no pxr): bad indices and non-finite points
are errors; degenerate triangles and non-manifold edges warn (the method tolerates them)."""
from __future__ import annotations

import warnings
from collections.abc import Iterable, Iterator

import numpy as np

from usdhand.errors import RigError
from usdhand.geometry.measure import welded_mesh
from usdhand.geometry.mesh import edges, face_normals
from usdhand.problems import Problem, Rule, bad_count, errors


class MeshRule(Rule):
    """A rule over a triangle mesh: ``check(points (N, 3), triangles (T, 3))``."""

    def check(self, points, triangles) -> Iterator[Problem]:
        raise NotImplementedError


class DegenerateTriangles(MeshRule):
    name = "degenerateTriangles"
    description = "triangles of (near) zero area (repeated or collinear corners)"
    REL_AREA = 1e-12
    """Area below this times the squared bounding-box diagonal is degenerate."""

    def check(self, points, triangles):
        if not len(triangles):
            return
        diag = float(np.linalg.norm(np.ptp(points, axis=0))) or 1.0
        area = 0.5 * np.linalg.norm(face_normals(points, triangles), axis=1)
        bad = np.nonzero(area <= self.REL_AREA * diag * diag)[0]
        if len(bad):
            yield self.warning("faceVertexIndices", f"{len(bad)} degenerate triangle(s) "
                               f"(zero area, e.g. triangle {int(bad[0])}); they carry no normal, "
                               "going on")


class NonManifoldEdges(MeshRule):
    name = "nonManifoldEdges"
    description = "edges shared by more than two triangles"

    def check(self, points, triangles):
        if not len(triangles):
            return
        # UV-seam duplicates (exactly coincident) are one vertex of the surface
        e, counts = edges(welded_mesh(points, triangles, tol=0.0).triangles)
        bad = counts > 2
        if np.any(bad):
            a, b = e[np.nonzero(bad)[0][0]]
            yield self.warning("faceVertexIndices", f"{int(bad.sum())} non-manifold edge(s) "
                               f"shared by more than two triangles (e.g. vertices {a}-{b}); "
                               "going on")


class PointsFinite(MeshRule):
    name = "pointsFinite"
    description = "the mesh points are finite"

    def check(self, points, triangles):
        if bad := bad_count(points):
            yield self.error("points", f"{bad} point coordinates are NaN or infinite")


class TopologyValid(MeshRule):
    name = "topologyValid"
    description = "triangle indices refer to existing points"

    def check(self, points, triangles):
        if msg := index_range_problem(np.asarray(triangles), len(points)):
            yield self.error("faceVertexIndices", msg)


def index_range_problem(indices: np.ndarray, n: int, what: str = "points") -> str | None:
    """Why ``indices`` do not all index ``n`` ``what`` (the first negative one, or the
    largest one past the end), or None when they do."""
    idx = np.asarray(indices).ravel()
    if not idx.size:
        return None
    if idx.min() < 0:
        i = int(np.argmax(idx < 0))
        return f"index {int(idx[i])} (entry {i}) is negative"
    if idx.max() >= n:
        return f"indices reach {int(idx.max())} but there are {n} {what}"
    return None


MESH_RULES: list[MeshRule] = [PointsFinite(), TopologyValid(), DegenerateTriangles(),
                              NonManifoldEdges()]
"""Mesh checks: bad indices are errors; degenerate triangles and non-manifold edges warn."""


def validate_mesh(points: np.ndarray, triangles: np.ndarray,
                  rules: Iterable[MeshRule] | None = None) -> list[Problem]:
    """Every problem the mesh rules find (topology errors first, then warnings)."""
    pts = np.asarray(points, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    out = []
    for rule in (MESH_RULES if rules is None else rules):
        found = rule.run(pts, tri)
        out += found
        if errors(found):
            break  # later rules assume valid indices
    return out


def check_asset(asset, where: str) -> None:
    """Before rigging an imported hand: raise :class:`RigError` on non-finite points or joints
    or bad indices; warn (one line each) about degenerate triangles and non-manifold edges,
    which the method tolerates."""
    found = validate_mesh(asset.points, asset.triangles)
    joints = np.asarray(asset.joint_positions, dtype=np.float64)
    if bad_count(joints):
        found.append(Problem("jointsFinite", "joints", "rest joint positions contain NaN or "
                             "infinite values"))
    mesh = f"{where}: mesh {asset.name}"
    if errors(found):
        raise RigError(f"{mesh}: {errors(found)[0]}")
    for p in found:
        warnings.warn(f"{mesh}: {p.message}", stacklevel=2)
