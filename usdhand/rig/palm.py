"""The palm: interpolation points, bulge paths and palm-vertex binding (paper section 3).

The grid. ``ROWS`` x ``COLUMNS`` interpolation points sit on the palm skin at predefined
positions in the hand frame: columns under the index, middle, ring and little MP joints plus
one beyond each side of the palm, rows from the wrist to the MP line, denser toward the
finger bases (3.1). Each point is found by casting a ray from inside the hand (the joint
plane) along the palm normal to the palm skin, so any rigged hand gets a grid. Domain
convention: u runs across the palm from the radial (index) side to the ulnar (little) side,
v from the wrist (0) to the finger bases (1).

Fixed and changeable points (3.3). Every grid point lies on a rest triangle and follows the
previous stage's (the sweeps') result through its barycentric coordinates: fixed points are
"bound like any vertex". The 10 changeable points, 3, 2, 2 and 3 for the index, middle, ring
and little MP joints, in the two rows proximal to the MP line, are in addition displaced
along a bulge path, expressed in their finger's metacarpal frame, as the MP flexes from 0 to
its upper limit. (Riding the metacarpal outright, without the sweep result under them, was
measured to flip 10-18 palm triangles at the finger bases in a fist: the sweeps fold the
skin there, and the palm surface must meet that fold at its border.)

Where the bulge paths come from. The paper takes them from anatomical data (Brand et al.
1981), which the digest does not reproduce. usdhand uses the mechanism that data describes:
a flexing MP joint draws the flexor tendons and the volar plate toward the palm, and the soft
tissue of the distal palm (over the metacarpal heads) swells palmward and a little toward
the wrist. Each path is the smoothstep ease s^2 (3 - 2s) of that displacement (``BULGE``:
rise along the palm normal and shift toward the wrist, in palm widths), sampled at
``PATH_SAMPLES`` values of s = flex / max and stored in the rig in the hand frame (radial,
finger, normal), scaled to the palm width, so a user can replace them. The heights were
chosen, by measurement, as large as the border of the palm region allows without a visible
step (tests/test_palm.py, the seam test).

Palm vertices are bound (u, v, offset) by foot-point projection (eq. 2) and reconstructed on
the posed surface (eq. 3); see :mod:`usdhand.deformers.palm_stage`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdhand.anatomy import FINGERS
from usdhand.geometry.falloff import smoothstep
from usdhand.geometry.mesh import edges, face_normals
from usdhand.geometry.raycast import first_hits
from usdhand.geometry.surface import SplineSurface, foot_points, surface_frames
from usdhand.rig.skeleton import JOINT_INDEX, HandFrame

ROWS: tuple[float, ...] = (0.0, 0.4, 0.7, 0.88, 1.0)
"""Row positions from the wrist (0) to the MP line (1), denser toward the finger bases."""
ROW_WIDTH: tuple[float, ...] = (0.6, 0.8, 0.92, 1.0, 1.0)
"""Width of each row relative to the MP line (the palm narrows toward the wrist)."""
EDGE = 0.4
"""The side columns lie this far beyond the index / little MP, in units of the distance to
the neighbouring MP."""
CHANGEABLE: dict[tuple[int, int], str] = {
    (3, 0): "index", (3, 1): "index", (2, 1): "index",
    (3, 2): "middle", (2, 2): "middle",
    (3, 3): "ring", (2, 3): "ring",
    (3, 4): "little", (3, 5): "little", (2, 4): "little",
}
"""(row, column) of the changeable points and the finger whose MP moves them (3, 2, 2, 3):
the two rows just proximal to the MP line (the metacarpal heads' palm pads)."""
BULGE: dict[int, tuple[float, float]] = {3: (0.04, 0.0), 2: (0.06, 0.01)}
"""Per row: (rise along the palm normal, shift toward the wrist) at full MP flexion, in palm
widths."""
SIDE_BULGE = 0.7
"""Scale of the bulge of the side columns (less tissue beside the metacarpal heads)."""
PATH_SAMPLES = 5
"""Samples stored per bulge path, at s = 0, 1/4, ..., 1."""
MAX_SKIN_DEPTH = 0.8
"""A grid ray must meet the palm skin within this many palm widths of the joint plane."""
BORDER = 0.2
"""Width of the band, in (u, v), over which the palm result blends into the sweep result."""
TOP_BORDER = 0.15
"""The same toward the finger bases (v = 1), where the sweeps fold the skin at the MP joints:
wider, so the palm result hands over to the fold gradually."""
BAND_EDGES = 4.0
"""The border band and the shell span at least this many typical mesh edges."""
SHELL = (0.05, 0.15)
"""|d| (palm widths) below which a vertex is fully palm, and above which it is not palm at
all (the back of the hand, or a thumb lying over the palm)."""


@dataclass
class PalmRig:
    """The palm surface and the palm vertices bound to it.

    ``host_triangles``/``host_barycentric`` (P, 3) place the R*C grid points (row-major) on the
    rest mesh; ``changeable`` (10,) are grid indices, ``changeable_joints`` their MP joint
    indices, ``bulge_paths`` (10, S, 3) their displacement at ``bulge_samples`` (S,) in the hand
    frame. ``vertices`` (n,) are the palm vertices, bound at ``uv`` (n, 2) with ``offsets``
    (n, 3) in the rest surface frame (S_u direction, N x S_u, N: the third is eq. 3's d, the
    first two the foot point's tangential residual, so the rest pose is exact), and ``blend``
    (n,) in [0, 1] says how much the palm result replaces the sweep result.
    """

    grid_shape: tuple[int, int]
    host_triangles: np.ndarray
    host_barycentric: np.ndarray
    changeable: np.ndarray
    changeable_joints: np.ndarray
    bulge_samples: np.ndarray
    bulge_paths: np.ndarray
    surface: SplineSurface
    vertices: np.ndarray
    uv: np.ndarray
    offsets: np.ndarray
    blend: np.ndarray

    def grid_on(self, points: np.ndarray) -> np.ndarray:
        """Grid points (..., P, 3) where the host triangles of ``points`` (..., N, 3) put them."""
        return self.grid_from_corners(points[..., self.host_triangles, :])

    def grid_from_corners(self, corners: np.ndarray) -> np.ndarray:
        """Grid points (..., P, 3) from their host triangles' corners (..., P, 3, 3)."""
        return np.einsum("...pkc,pk->...pc", corners, self.host_barycentric)

    def normal_sign(self, rest_grid: np.ndarray, palm_normal: np.ndarray) -> float:
        """+1 or -1: the orientation of S_u x S_v that points out of the palm."""
        c = np.array([0.5])
        su = self.surface.evaluate(rest_grid, c, c, 1, 0)
        sv = self.surface.evaluate(rest_grid, c, c, 0, 1)
        return 1.0 if np.cross(su, sv)[0].dot(palm_normal) > 0 else -1.0


def grid_targets(joints: np.ndarray, frame: HandFrame) -> np.ndarray:
    """(R, C, 2) in-plane positions (radial, finger) of the grid in the hand frame."""
    m = frame.matrix
    mp = np.array([(joints[JOINT_INDEX[f"{f}_mp"]] - frame.origin) @ m for f in FINGERS[1:]])
    top = np.concatenate([[mp[0] + EDGE * (mp[0] - mp[1])], mp,
                          [mp[-1] + EDGE * (mp[-1] - mp[-2])]])[:, :2]
    return np.array([[[x * w, y * r] for x, y in top] for r, w in zip(ROWS, ROW_WIDTH)])


def place_grid(points: np.ndarray, triangles: np.ndarray, joints: np.ndarray,
               frame: HandFrame) -> tuple[np.ndarray, np.ndarray]:
    """Host triangle vertex indices and barycentrics (R*C, 3) of the grid on the palm skin."""
    targets = grid_targets(joints, frame).reshape(-1, 2)
    origins = frame.origin + targets @ frame.matrix[:, :2].T
    hits = first_hits(origins, np.broadcast_to(frame.palm_normal, origins.shape), points,
                      triangles, exiting_only=True)
    bad = ~hits.hit | (hits.t > MAX_SKIN_DEPTH * frame.palm_width)
    if np.any(bad):
        r, c = np.unravel_index(np.nonzero(bad)[0][0], (len(ROWS), len(targets) // len(ROWS)))
        raise ValueError(f"no palm skin in front of the joint plane at palm grid row {r}, "
                         f"column {c}: is the mesh closed and the palm side right?")
    return triangles[hits.triangle], hits.barycentric


def bulge_paths(frame: HandFrame, columns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                         np.ndarray]:
    """Changeable grid indices, their MP joints, the path samples s, and the paths (m, S, 3)
    in the hand frame (radial, finger, normal), in scene units."""
    s = np.linspace(0.0, 1.0, PATH_SAMPLES)
    ease = smoothstep(s)
    ids, mps, paths = [], [], []
    for (r, c), finger in CHANGEABLE.items():
        rise, back = BULGE[r]
        scale = SIDE_BULGE if c in (0, columns - 1) else 1.0
        step = scale * frame.palm_width * np.array([0.0, -back, rise])
        ids.append(r * columns + c)
        mps.append(JOINT_INDEX[f"{finger}_mp"])
        paths.append(ease[:, None] * step)
    return np.array(ids), np.array(mps), s, np.array(paths)


def palm_blend(u: np.ndarray, v: np.ndarray, d: np.ndarray, palm_width: float,
               edge_uv: float = 0.0, edge_len: float = 0.0) -> np.ndarray:
    """How much of the palm result a vertex takes: 1 inside, easing to 0 across the border
    band at the domain's edges and across the shell in |d|. Both bands are at least
    ``BAND_EDGES`` mesh edges wide (``edge_uv``: a typical edge in (u, v); ``edge_len``: in
    scene units), so a coarse mesh still blends over several edges rather than in one step."""
    side = max(BORDER, BAND_EDGES * edge_uv)
    top = max(TOP_BORDER, BAND_EDGES * edge_uv)
    edge = np.minimum.reduce([u / side, (1.0 - u) / side, v / side, (1.0 - v) / top])
    lo = SHELL[0] * palm_width
    hi = max(SHELL[1] * palm_width, lo + BAND_EDGES * edge_len)
    shell = 1.0 - smoothstep((np.abs(d) - lo) / (hi - lo))
    return smoothstep(edge) * shell


def build_palm(points: np.ndarray, triangles: np.ndarray, joints: np.ndarray,
               frame: HandFrame) -> PalmRig:
    """Place the grid, fit the rest surface, and bind the palm vertices (eq. 2)."""
    rows, cols = grid_targets(joints, frame).shape[:2]
    host, bary = place_grid(points, triangles, joints, frame)
    probe = PalmRig((rows, cols), host, bary, *bulge_paths(frame, cols), surface=None,
                    vertices=np.zeros(0, np.int64), uv=np.zeros((0, 2)),
                    offsets=np.zeros((0, 3)), blend=np.zeros(0))
    rest_grid = probe.grid_on(points)
    probe.surface = SplineSurface.through(rest_grid.reshape(rows, cols, 3))
    sign = probe.normal_sign(rest_grid, frame.palm_normal)
    candidates = _near_palm(points, rest_grid, frame)
    fp = foot_points(probe.surface, rest_grid, points[candidates], sign)
    edge_uv, edge_len = _typical_edges(points, triangles, candidates, fp)
    blend = palm_blend(fp.u, fp.v, fp.d, frame.palm_width, edge_uv, edge_len)
    keep = blend > 0
    u, v = fp.u[keep], fp.v[keep]
    su = probe.surface.evaluate(rest_grid, u, v, 1, 0)
    sv = probe.surface.evaluate(rest_grid, u, v, 0, 1)
    local = points[candidates[keep]] - probe.surface.evaluate(rest_grid, u, v)
    offsets = np.einsum("nij,ni->nj", surface_frames(su, sv, sign), local)
    probe.vertices = candidates[keep]
    probe.uv = np.stack([u, v], axis=1)
    probe.offsets = offsets
    probe.blend = blend[keep]
    return probe


def _typical_edges(points: np.ndarray, triangles: np.ndarray, candidates: np.ndarray,
                   fp) -> tuple[float, float]:
    """Median length, in (u, v) and in scene units, of the mesh edges between candidates
    whose foot points lie inside the domain."""
    where = np.full(len(points), -1)
    where[candidates] = np.arange(len(candidates))
    e, _ = edges(triangles)
    a, b = where[e[:, 0]], where[e[:, 1]]
    inside = (fp.u > 0) & (fp.u < 1) & (fp.v > 0) & (fp.v < 1)
    ok = (a >= 0) & (b >= 0)
    ok[ok] &= inside[a[ok]] & inside[b[ok]]
    if not ok.any():
        return 0.0, 0.0
    a, b = a[ok], b[ok]
    duv = np.hypot(fp.u[a] - fp.u[b], fp.v[a] - fp.v[b])
    dl = np.linalg.norm(points[candidates[a]] - points[candidates[b]], axis=1)
    return float(np.median(duv)), float(np.median(dl))


def _near_palm(points: np.ndarray, grid: np.ndarray, frame: HandFrame) -> np.ndarray:
    """Vertices inside the grid's bounding box in the hand frame, grown by the shell: the
    only ones whose foot point can fall inside the palm."""
    m, pad = frame.matrix, SHELL[1] * frame.palm_width
    local, g = (points - frame.origin) @ m, (grid - frame.origin) @ m
    inside = np.all((local >= g.min(axis=0) - pad) & (local <= g.max(axis=0) + pad), axis=1)
    return np.nonzero(inside)[0]


@dataclass
class PalmCollapse:
    """How much a pose flattens or crumples the palm (Fig. 10(b)), against rest.

    ``thickness`` is the mean ratio of the palm's thickness (palm skin to the back of the hand
    along the rest palm normal, over the palm vertices of the distal palm); below 1 the palm
    flattens, above it bulges. ``crumple`` is the 1st percentile of the palm edges' length
    ratio (low: the skin is squeezed into folds), ``flipped`` the palm triangles whose normal
    turned more than 90 degrees.
    """

    thickness: float
    crumple: float
    flipped: int


def palm_collapse(rig, triangles: np.ndarray, points: np.ndarray) -> PalmCollapse:
    """The palm-collapse figure of posed ``points`` (N, 3) of a rig with a palm."""
    palm, frame, rest = rig.palm, rig.frame, rig.rest_points
    full = np.zeros(rig.n_points)
    full[palm.vertices] = palm.blend
    tris = triangles[(full[triangles] > 0).all(axis=1)]
    e, _ = edges(tris)
    ratio = (np.linalg.norm(points[e[:, 0]] - points[e[:, 1]], axis=1)
             / np.linalg.norm(rest[e[:, 0]] - rest[e[:, 1]], axis=1))

    def normals(p):
        n = face_normals(p, tris)
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    flipped = int((np.einsum("ij,ij->i", normals(points), normals(rest)) < 0).sum())
    # the hand's body (proximal to the finger bases, at rest): what the palm is thick against
    local = (rest - frame.origin) @ frame.matrix
    mp_y = min((rig.joint_positions[JOINT_INDEX[f"{f}_mp"]] - frame.origin) @ frame.matrix[:, 1]
               for f in FINGERS[1:])
    body = triangles[(local[triangles, 1] < mp_y).all(axis=1)]
    uv = palm.uv
    probe = palm.vertices[(palm.blend > 0.99) & (uv[:, 1] > 0.3) & (uv[:, 1] < 0.92)]
    down = np.broadcast_to(-frame.palm_normal, (len(probe), 3))
    eps = 1e-4 * frame.palm_width
    t_rest = first_hits(rest[probe] + eps * down, down, rest, body).t
    t_pose = first_hits(points[probe] + eps * down, down, points, body).t
    ok = np.isfinite(t_rest) & np.isfinite(t_pose)
    thickness = float(np.mean(t_pose[ok] / t_rest[ok])) if ok.any() else float("nan")
    return PalmCollapse(thickness, float(np.percentile(ratio, 1)), flipped)
