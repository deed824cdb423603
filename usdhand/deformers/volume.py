"""The ``volume`` stage: every bone's piece of skin keeps its rest volume (beyond the paper).

Rigid cross-sections swung through a bend overlap on the inside of the bend, and the
self-intersection rule flattens that overlap onto the joint plane: a bent finger loses volume
at its joints (Hyun et al. 2005 keep a limb's volume constant with a volume integral of its
sweep). The stage gives each bone (the sweeps' bones,
:func:`usdhand.rig.bones.sweep_vertex_bones`: the quality report's volume figures) its rest
volume back, per frame, by a linearised step and one chord step (no search), pushing the skin
along its posed normals. Which skin moves, and how much, is fixed at build time:

- near the fold joints (a joint's fold-region gate above :data:`REACH`), and on the palm
  and the thumb metacarpal from the wrist on (:data:`PALM`): the palm's own loss is given
  back over its back;
- facing the back of its joint at rest (:data:`DORSAL`; each vertex's nearest fold joint's
  back, so the thumb's back is its own): the palmar side of a bent joint is where the skin
  folds into itself, so it is not pushed; round a finger's knuckle only its back
  (:data:`KNUCKLE_DORSAL`: the knuckle's sides crease against the neighbour finger), and not
  the valleys between two joints' skin (:data:`WEB`);
- facing another digit's skin closely at rest (:data:`CLEAR`, :data:`FACING`: the nearest
  vertex of another finger by a KD-tree): a phalanx's side against its neighbour's, the
  thumb's against the index, runs into it when the fingers close or cross, so it is pushed
  less;
- each vertex's bones blended over the borders (:data:`BLEND` neighbour averages) and the
  shares smoothed over the moving skin (:data:`SPREAD` neighbour averages, in the style of
  Delta Mush's smoothing of a displacement) so that the push has no step; shares below
  :data:`CUT` of the largest are dropped (the set the kernel visits stays small).

Per frame the kernel (:mod:`usdhand.geometry.kernels.bone_volume`) fades the share out where
the skin is squeezed or folds, bounds each bone's push (:data:`LIMIT`: a share of its rest
volume over its pushable skin) and scales it down where it would flip a triangle; its solve's
slope is the secant's of a push (:data:`SECANT`), not the tangent's.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from usdhand.anatomy import FINGERS
from usdhand.deformers.joints import FoldJoints
from usdhand.errors import UsdhandError
from usdhand.geometry.falloff import smoothstep
from usdhand.geometry.kernels.bone_volume import Pieces, restore
from usdhand.geometry.measure import PartVolumes, welded_mesh
from usdhand.geometry.mesh import neighbour_average, vertex_face_matrix
from usdhand.rig.bones import BONE_JOINTS, BONES, sweep_vertex_bones, triangle_bones
from usdhand.rig.foldjoints import fold_joint_name
from usdhand.rig.pose import concatenated_keys
from usdhand.stages.base import Deformer, FrameBatch, frames_last

DORSAL = 0.3
"""A vertex's share of the push: smoothstep of (n . b - DORSAL) / (1 - DORSAL), n its rest
normal and b the back of its nearest fold joint (full on the back, none on the sides and the
palm side)."""
KNUCKLE_DORSAL = 0.5
""":data:`DORSAL` for the skin nearest a finger's knuckle (:data:`KNUCKLES`): a finger spread
and bent creases the knuckle's sides against its neighbour, so only its back is pushed."""
KNUCKLES = ("index_mp", "middle_mp", "ring_mp", "little_mp")
"""The fingers' knuckles (their MP fold joints)."""
REACH = 0.05
"""Skin whose largest fold-joint gate is below this does not move (the share fades in over
the next 0.2 of the gate)."""
PALM = 0.15
"""The palm's and the thumb metacarpal's skin moves from the wrist on, fading in over this
share of the hand's length."""
CUT = 0.1
"""Shares below this fraction of the largest are dropped."""
LIMIT = 0.4
"""A bone's longest push: the one that gives back this share of its rest volume by the
solve's slope at rest (its pushable skin's area-weighted shares: a bone with little skin
that may move pushes further), and at most :data:`REACH_RADII` of its skin radii."""
REACH_RADII = 2.0
"""The longest push of any bone, in its skin radii (:func:`bone_radius`)."""
BLEND = 3
"""Neighbour averages of the bones' memberships (the push's blend over a bone's border)."""
SPREAD = 2
"""Neighbour averages of the shares over the moving skin."""
WEB = (0.2, 0.6)
"""A vertex's second largest over its largest fold-joint gate between which its share fades
out (over :data:`WEB_RINGS` rings round it): the skin between two joints (the valley
between two knuckles) is sheared by two bones that move apart and creases, and a push of
the skin beside it along its normals runs into the crease."""
WEB_RINGS = 2
"""Neighbour averages of the :data:`WEB` fade (it reaches the valley's neighbours)."""
SECANT = 0.4
"""The bones' solve uses the secant slope of a tube's volume pushed out by this many radii,
(1 + SECANT / 2) times the tangent slope J: the pushed skin's area grows with the push, so
the tangent step overshoots and the chord step with it falls short."""
CLEAR = (0.3, 1.5)
"""A digit's vertex's distance at rest to the nearest skin of another digit, in its bone's
skin radii, between which its share fades in where it faces that skin (:data:`FACING`): skin
that faces a neighbour finger closely (a phalanx's side, the thumb's side against the index)
runs into it when the fingers close."""
FACING = (-0.1, 0.5)
"""The cosine between a vertex's rest normal and the way to that nearest skin over which the
:data:`CLEAR` fade comes in (none on the back of a finger, whose neighbour is beside it)."""


def facing_clearance(rest: np.ndarray, normal: np.ndarray, vb: np.ndarray,
                     radius: np.ndarray, asked: np.ndarray) -> np.ndarray:
    """(M,) each vertex's factor from its rest distance to the nearest vertex of another digit
    over its bone's ``radius`` and how squarely its ``normal`` faces it (1 on the palm, where
    the hand has one digit, and off the ``asked`` (M,) mask: the skin that may move)."""
    digit = np.array([next((k for k, f in enumerate(FINGERS) if b.startswith(f)), -1)
                      for b in BONES])[vb]
    gap, cos = np.full(len(vb), np.inf), np.zeros(len(vb))
    for k in range(len(FINGERS)):
        mine = np.flatnonzero((digit == k) & asked)
        others = np.flatnonzero((digit >= 0) & (digit != k))
        if len(mine) and len(others):
            dist, at = cKDTree(rest[others]).query(rest[mine])
            gap[mine] = dist / radius[vb[mine]]
            way = rest[others[at]] - rest[mine]
            cos[mine] = np.einsum("ij,ij->i", way, normal[mine]) / np.maximum(dist, 1e-300)
    close = 1.0 - smoothstep((gap - CLEAR[0]) / (CLEAR[1] - CLEAR[0]))
    return 1.0 - close * smoothstep((cos - FACING[0]) / (FACING[1] - FACING[0]))


def bone_radius(rig, joints: FoldJoints) -> np.ndarray:
    """(B,) each bone's skin radius: the mean cross-section radius of the fold joints at its
    ends (the palm: the MPs')."""
    names = [fold_joint_name(rig.sweep_names[j.sweep], j.level) for j in joints.joints]
    radius = np.array([j.radius for j in joints.joints])
    out = np.empty(len(BONES))
    for b, bone in enumerate(BONES):
        ends = [k for k, n in enumerate(names) if n in BONE_JOINTS[bone]]
        out[b] = radius[ends].mean() if ends else radius.mean()
    return out


def push_shares(rig, mesh, vb: np.ndarray, normal: np.ndarray, average: sp.csr_matrix,
                joints: FoldJoints, radius: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
    """Every welded vertex's share of the push (M,) and its bones' memberships (M, B), from
    the rest mesh (``normal`` its unit vertex normals, ``vb`` its vertices' bones, ``radius``
    the bones' skin radii, :func:`bone_radius`)."""
    rest = mesh.points(rig.rest_points)
    gates = np.stack([j.gate(rig)[mesh.representative] for j in joints.joints])  # (J, M)
    gate, nearest = gates.max(axis=0), gates.argmax(axis=0)
    second = np.sort(gates, axis=0)[-2] if len(gates) > 1 else np.zeros_like(gate)
    web = 1.0 - smoothstep((second / np.maximum(gate, 1e-300) - WEB[0]) / (WEB[1] - WEB[0]))
    palmar = concatenated_keys(rig.sweeps).frames[joints.key_index][:, :, 0]  # (J, 3)
    back = np.where(gate[:, None] > 0, -palmar[nearest], -rig.frame.palm_normal)
    names = [fold_joint_name(rig.sweep_names[j.sweep], j.level) for j in joints.joints]
    knuckle = np.array([n in KNUCKLES for n in names])[nearest] & (gate > 0)
    least = np.where(knuckle, KNUCKLE_DORSAL, DORSAL)
    dorsal = smoothstep((np.einsum("ij,ij->i", normal, back) - least) / (1.0 - least))
    near = smoothstep((gate - REACH) / 0.2)
    along = (rest - rig.frame.origin) @ rig.frame.finger_dir / rig.frame.length
    palm = np.isin(vb, [BONES.index("palm"), BONES.index("thumb_metacarpal")])
    near = np.where(palm, np.maximum(near, smoothstep(along / PALM)), near)
    clear = facing_clearance(rest, normal, vb, radius, dorsal > 0)
    near = near * clear
    m, n_bones = len(vb), len(BONES)
    weights = sp.csr_matrix((np.ones(m), (np.arange(m), vb)), shape=(m, n_bones))
    for _ in range(BLEND):
        weights = average @ weights
    weights = sp.diags(dorsal * near / np.asarray(weights.sum(axis=1)).ravel()) @ weights
    for _ in range(SPREAD):
        weights = average @ weights
    share = np.asarray(weights.sum(axis=1)).ravel()
    weights = sp.csr_matrix(sp.diags(1.0 / np.maximum(share, 1e-300)) @ weights)
    for _ in range(WEB_RINGS):
        web = average @ web
    share = share * dorsal * web * clear  # the spread does not reach round to the palm side
    share[share < CUT * share.max()] = 0.0
    return share, weights


def _jacobian(weights: sp.csr_matrix, phi: sp.csr_matrix, n_bones: int) -> sp.csr_matrix:
    """(B B, S) the entries phi_sb W_sc at row b B + c of the moving vertices s (their
    memberships ``weights`` and one-ring shares ``phi``, both (S, B))."""
    w, p = weights.tocoo(), phi.tocsr()
    start, count = p.indptr[w.row], np.diff(p.indptr)[w.row]
    # every (s, c) of W paired with every (s, b) of phi: positions into phi's entries
    at = np.repeat(start - np.cumsum(count) + count, count) + np.arange(count.sum())
    rows = p.indices[at] * n_bones + np.repeat(w.col, count)
    return sp.csr_matrix((p.data[at] * np.repeat(w.data, count), (rows, np.repeat(w.row, count))),
                         shape=(n_bones * n_bones, weights.shape[0]))


def bone_pieces(rig) -> Pieces:
    """The kernel's fixed arrays for ``rig`` (its bones, moving set, rest figures)."""
    mesh = welded_mesh(rig.rest_points, rig.triangles)
    m, n_bones, rep, tris = mesh.n_points, len(BONES), mesh.representative, mesh.triangles
    vb = sweep_vertex_bones(rig)[rep]
    rest = mesh.points(rig.rest_points).astype(np.float64)
    bones = triangle_bones(vb, tris)
    incidence = vertex_face_matrix(tris, m)
    average = neighbour_average(tris, m)
    face = np.cross(rest[tris[:, 1]] - rest[tris[:, 0]], rest[tris[:, 2]] - rest[tris[:, 0]])
    normal = incidence @ face
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    joints = FoldJoints(rig)
    radius = bone_radius(rig, joints)
    share, weights = push_shares(rig, mesh, vb, normal, average, joints, radius)
    moving = np.flatnonzero(share > 0)
    slot = np.full(m, -1)
    slot[moving] = np.arange(len(moving))
    # the caps' fans (border edge, loop centroid), the centroids rows N.. of the kernel's
    # points; the triangles with a corner in the moving set, and the fans, sorted last
    parts = PartVolumes(tris, bones, n_bones)
    n_in = rig.n_points
    fans = np.concatenate([rep[parts.cap_edges], n_in + parts.cap_loop[:, None]], axis=1)
    guarded = np.concatenate([(slot[tris] >= 0).any(axis=1), np.ones(len(fans), bool)])
    bones = np.concatenate([bones, parts.cap_labels])
    labels = bones + n_bones * guarded
    first = np.concatenate([rep[tris].min(axis=1), rep[parts.cap_edges].min(axis=1)])
    order = np.lexsort((first, labels))  # within a label by vertex: the gathers run in order
    labels, bones = labels[order], bones[order]
    face = np.concatenate([face, np.zeros((len(fans), 3))])[order]
    incidence = sp.hstack([incidence, sp.csr_matrix((m, len(fans)))]).tocsc()[:, order]
    n_guard = int(guarded.sum())
    g = len(order) - n_guard
    tri_bone = sp.csr_matrix((np.linalg.norm(face, axis=1), (np.arange(len(order)), bones)),
                             shape=(len(order), n_bones))
    phi = incidence[moving] @ tri_bone  # phi_sb: the rest one-ring's area in bone b
    phi = sp.diags(1.0 / np.maximum(np.asarray(phi.sum(axis=1)).ravel(), 1e-300)) @ phi
    normal_sum = incidence[moving][:, g:].tocsr()
    corners = np.concatenate([slot[tris], np.full((len(fans), 3), -1)])[order][g:]
    centroids = parts.centroids.tocsr()
    rest_size = np.linalg.norm(normal_sum @ face[g:], axis=1)
    jacobian = (1.0 + SECANT / 2) * _jacobian(weights[moving], phi, n_bones)
    slope = (jacobian @ (share[moving] * rest_size)).reshape(n_bones, n_bones).diagonal()
    rest_volume = 6.0 * parts(rest)
    limit = np.minimum(LIMIT * np.abs(rest_volume) / np.maximum(slope, 1e-300),
                       REACH_RADII * radius)
    inside = np.flatnonzero(slot[mesh.index] >= 0)
    return Pieces(triangles=np.concatenate([rep[tris], fans])[order], labels=labels,
                  n_guard=n_guard, loop_members=rep[centroids.indices],
                  loop_starts=centroids.indptr[:-1], loop_weights=1.0 / np.diff(centroids.indptr),
                  rest_volume=rest_volume, limit=limit,
                  mean=np.bincount(rep, minlength=n_in) / m, share=share[moving],
                  rest_size=rest_size,
                  membership=weights[moving].tocsr(),
                  jacobian=jacobian, normal_sum=normal_sum, guard_corners=corners,
                  targets=inside, slots=slot[mesh.index[inside]], rows=rep[moving])


class VolumeDeformer(Deformer):
    """Every bone keeps its rest volume, pushed along the posed normals (beyond the paper;
    Hyun et al. 2005)."""

    name = "volume"

    def __init__(self, rig) -> None:
        super().__init__(rig)
        if rig.triangles is None:
            raise UsdhandError("the volume stage needs the mesh's faces; this rig has none")
        self.pieces = bone_pieces(rig)

    def deform(self, batch: FrameBatch) -> np.ndarray:
        out = frames_last(batch.points, reuse=True)
        restore(out, self.pieces)
        return out.transpose(2, 0, 1)
