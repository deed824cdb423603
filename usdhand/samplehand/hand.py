"""The embedded sample hand: a procedural adult right (or left) hand mesh with its skeleton.

No file, download or pxr is needed: :func:`make_sample_hand` builds the hand from a signed
distance function (SDF), polygonises it and returns a :class:`~usdhand.io.asset.HandAsset`.

Conventions
-----------
* Units are centimetres (``meters_per_unit = 0.01``), up axis ``Y``.
* The wrist joint is at the origin and the fingers point along **+Y**.
* ``side="right"``: the palm faces **+Z** and the thumb is on the **+X** side, i.e. a right
  hand held palm toward a viewer on the +Z axis, fingers up, has its thumb on the viewer's
  right. The back of the hand faces -Z, the little finger is at -X.
* ``side="left"`` is the exact mirror image of the right hand across the plane x = 0: x of
  points, normals and joints is negated and the triangle winding is reversed (so normals stay
  outward). UVs are kept as they are (a mirrored texture). Nothing else differs.

Anatomy (right hand, rest pose)
-------------------------------
A forearm stub and a rounded, slightly domed palm slab (8.5 cm wide, 2.7 cm thick, thinning
to ~1.6 cm at the finger webs), thenar and hypothenar eminences, four fingers of three
phalanges each (middle: 4.5, 2.8 and 1.6 cm joint to joint, plus the 0.7 cm rounded tip) and
a thumb with a metacarpal and two phalanges, all made of round cones (tapered capsules,
finger radii 0.9 -> 0.57 cm). The knuckles are spread by +7, +1, -5 and -11 degrees (index
to little) and every finger joint is flexed 4-5 degrees toward the palm; the joints lie on
the (piecewise straight) centre lines. The thumb metacarpal leaves the palm 37 degrees from
the index metacarpal in the palm plane and 38 degrees out of it toward the palm side. Parts
are joined with a polynomial smooth minimum, so junctions are filleted; adjacent fingers
are joined with a small blend only: the webs sit at about 0.37 of the proximal phalanx and
beyond them the fingers are 3-9 mm apart. The middle fingertip joint is 18.4 cm from the
wrist, the skin of the fingertip 19 cm. Volume about 327 cm^3, surface about 447 cm^2.

Joints (``JOINT_NAMES``): ``wrist`` at the centre of the wrist end of the palm (origin);
``<finger>_cmc`` at the base of each metacarpal 1.8-2.2 cm distal of the wrist, and
``thumb_cmc`` on the radial, palm side of the palm near the wrist; ``_mp``, ``_pip``,
``_dip`` (thumb: ``_mp``, ``_ip``) at the joint centres; ``_tip`` at the end of the distal
phalanx, one fingertip radius (0.57-0.78 cm) inside the rounded tip.

Method
------
1. The SDF is sampled on a regular grid, spacing h = min(0.25 cm, the spacing giving about
   twice the requested vertex count), in a narrow band: exact values near the surface,
   coarse signed values farther away. The grid is offset so no flat face lies on a grid
   plane, and values are nudged away from zero.
2. Marching tetrahedra (every cube split into the 6 Kuhn tetrahedra along its main
   diagonal, consistently across cubes) gives the piecewise linear zero set: a closed,
   consistently oriented 2-manifold by construction (genus 0 here). Vertices on grid edges
   are shared by edge key.
3. That mesh is decimated to exactly the requested vertex count by rounds of shortest-edge
   collapses in disjoint stars, each checked for the link condition (so topology is kept:
   genus 0, one component), for turned or folded triangles and for overlong edges, with the
   new vertex projected onto the zero set.
4. Quality is improved by edge flips (max-min angle, nearly planar pairs only), tangential
   relaxation toward the area-weighted star centroid and re-projection onto the zero level
   set (Newton steps along the SDF gradient), with rollback of any vertex whose move would
   fold a triangle. Measured from 1,000 to 200,000 vertices, every triangle ends with a
   minimum angle above 30 degrees (median about 51).

Normals are the normalised SDF gradient at the vertices (smoother than mesh normals). UVs are
a planar projection onto the XY plane split into palm and back: with ``s`` the normalised x
(0 at the little-finger side, 1 at the thumb side of the bounding box) and ``t`` the
normalised y, palm-facing vertices (normal z >= 0 on the right hand) get ``u = s / 2`` and
back-facing ones ``u = 1 - s / 2``; ``v = t``. The two halves meet continuously along the
thumb side; the seam is on the little-finger side.

The output is deterministic (no randomness): the same arguments give bit-identical arrays.
"""

from __future__ import annotations

import numpy as np

from usdhand.anatomy import JOINT_NAMES
from usdhand.errors import UsdhandError
from usdhand.io.asset import HandAsset
from usdhand.samplehand.remesh import (
    Remesher,
    largest_component,
    surface_area,
    target_spacing,
    unit_rows,
)
from usdhand.samplehand.shape import HandModel
from usdhand.samplehand.tets import marching_tets, sample_grid

__all__ = ["make_sample_hand", "MIN_VERTICES", "MAX_VERTICES"]

MIN_VERTICES = 1000
MAX_VERTICES = 200000

# Grid spacing of the marching-tetrahedra mesh: fine enough to resolve the finger gaps, and
# at least about twice as many vertices as requested (decimation then removes the slivers).
_H_MAX = 0.25
_MT_DENSITY = 4.22     # marching-tetrahedra vertices per h^2 of surface (Kuhn grid, measured)
_AREA_ESTIMATE = 447.0  # cm^2, surface of the sample hand (measured)


def _generate(vertices: int) -> tuple[HandModel, np.ndarray, np.ndarray]:
    model = HandModel()
    h = min(_H_MAX, float(np.sqrt(_MT_DENSITY * _AREA_ESTIMATE / (2.0 * vertices))))
    f, lo = sample_grid(model, h)
    p, t = marching_tets(f, lo, h)
    p, t = largest_component(p, t)
    p = model.project(p, steps=1)
    mesh = Remesher(model, p, t)
    area = surface_area(mesh.p, mesh.t)
    L = target_spacing(area, vertices)
    thr = 0.5 * L
    passes = 0
    while len(mesh.p) > vertices:
        excess = len(mesh.p) - vertices
        done = mesh.collapse_pass(thr, max(4.0 / 3.0 * L, 1.6 * thr), excess)
        passes += 1
        if done < 0.01 * len(mesh.p) and done < excess:
            thr *= 1.15
        if passes % 4 == 0:
            mesh.flip_pass()
            mesh.relax(1)
        if passes > 400:
            raise RuntimeError("sample hand decimation did not converge")
    for _ in range(4):
        mesh.flip_pass()
        mesh.relax(1)
    mesh.flip_pass()
    return model, model.project(mesh.p, steps=2), mesh.t


def _uvs(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    lo, hi = points.min(axis=0), points.max(axis=0)
    s = (points[:, 0] - lo[0]) / (hi[0] - lo[0])
    v = (points[:, 1] - lo[1]) / (hi[1] - lo[1])
    u = np.where(normals[:, 2] >= 0.0, 0.5 * s, 1.0 - 0.5 * s)
    return np.clip(np.stack([u, v], axis=1), 0.0, 1.0)


def make_sample_hand(vertices: int = 7500, side: str = "right") -> HandAsset:
    """Generate the sample hand with exactly ``vertices`` vertices (2 vertices - 4 triangles).

    Parameters
    ----------
    vertices : target vertex count, in [1000, 200000] (the paper's hand has 7,524).
    side : ``"right"`` or ``"left"`` (the exact mirror image of the right hand in x).

    Returns
    -------
    HandAsset in centimetres (``meters_per_unit=0.01``), Y up, wrist at the origin, fingers
    along +Y; for the right hand the palm faces +Z and the thumb is at +X. Triangles only, a
    closed 2-manifold of genus 0 with outward orientation; per-vertex SDF normals and UVs;
    the 25 canonical joints; no joint matrices and no skin weights.
    """
    if isinstance(vertices, bool) or not isinstance(vertices, (int, np.integer)):
        raise UsdhandError(f"vertices must be an integer, got {vertices!r}")
    vertices = int(vertices)
    if not MIN_VERTICES <= vertices <= MAX_VERTICES:
        raise UsdhandError(f"vertices must be between {MIN_VERTICES} and {MAX_VERTICES}, "
                        f"got {vertices}")
    if side not in ("right", "left"):
        raise UsdhandError(f"side must be 'right' or 'left', got {side!r}")
    model, points, tris = _generate(vertices)
    _, g = model.sdf_grad(points)
    normals = unit_rows(g)
    uvs = _uvs(points, normals)
    joints = np.array([model.joints[name] for name in JOINT_NAMES], dtype=np.float64)
    if side == "left":
        flip = np.array([-1.0, 1.0, 1.0])
        points = points * flip
        normals = normals * flip
        joints = joints * flip
        tris = tris[:, [0, 2, 1]]
    tris = np.ascontiguousarray(tris, dtype=np.int64)
    return HandAsset(
        points=np.ascontiguousarray(points, dtype=np.float64),
        face_counts=np.full(len(tris), 3, dtype=np.int64),
        face_indices=tris.reshape(-1),
        joint_positions=joints,
        normals=np.ascontiguousarray(normals, dtype=np.float64),
        uvs=uvs,
        joint_matrices=None,
        skin_indices=None,
        skin_weights=None,
        side=side,
        meters_per_unit=0.01,
        up_axis="Y",
        name="SampleHand",
        source="sample",
    )
