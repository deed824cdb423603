"""The ``volume`` stage: every bone's piece of skin keeps its rest volume (beyond the paper).

Rigid cross-sections swung through a bend overlap on the inside of the bend, and the
self-intersection rule flattens that overlap onto the joint plane: a bent finger loses volume
at its joints (Hyun et al. 2005 keep a limb's volume constant with a volume integral of its
sweep). The stage gives each bone (its sweeps' bones, :func:`usdhand.rig.bones.sweep_vertex_bones`:
the quality report's volume figures) its rest volume back, per frame, by one linearised step:

- only the skin near the fold joints moves (:data:`REACH`: the joints' fold regions), and
  of it the skin that faces the back of the hand or the sides at rest (:data:`DORSAL`): the
  palmar side of a bent joint is where the skin meets itself, so it is not pushed;
- the push is along the posed surface normal, one amount per bone, the bones' memberships
  blended over their borders (:data:`BLEND` neighbour averages) so the push has no step;
- the push is smoothed over the moving skin (:data:`SMOOTH` neighbour averages of the
  displacement, Delta Mush style) and scaled down where it would flip a triangle.

The per-frame step is the kernel :mod:`usdhand.geometry.kernels.bone_volume`.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from usdhand.deformers.joints import FoldJoints
from usdhand.errors import UsdhandError
from usdhand.geometry.falloff import smoothstep
from usdhand.geometry.kernels.bone_volume import Pieces, restore
from usdhand.geometry.measure import PartVolumes, welded_mesh
from usdhand.rig.pose import concatenated_keys
from usdhand.rig.bones import BONE_JOINTS, BONES, sweep_vertex_bones, triangle_bones
from usdhand.rig.foldjoints import fold_joint_name
from usdhand.stages.base import Deformer, FrameBatch, frames_last

DORSAL = 0.3
"""A vertex's share of the push: smoothstep of (n . b - DORSAL) / (1 - DORSAL), n its rest
normal and b the back of the hand's direction (full on the back, none on the palm side)."""
REACH = 0.05
"""Skin whose largest fold-joint gate is below this does not move."""
LIMIT = 1.0
"""A bone's longest push, in its skin radii."""
PALM = 0.15
"""The palm's and the thumb metacarpal's skin moves (on its back) from the wrist on, fading
in over this share of the hand's length: the palm's own loss is restored over its back."""
CUT = 0.1
BLEND = 3
"""Neighbour averages of the bones' memberships (the push's blend over a bone's border)."""
SPREAD = 2
"""Neighbour averages of the push's weights at build time."""


def neighbour_average(triangles: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) the mean over each vertex and its one-ring neighbours."""
    rows = np.concatenate([np.arange(n), triangles.ravel(), np.roll(triangles, 1, 1).ravel()])
    cols = np.concatenate([np.arange(n), np.roll(triangles, 1, 1).ravel(), triangles.ravel()])
    adj = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    adj.data[:] = 1.0
    return sp.csr_matrix(sp.diags(1.0 / np.asarray(adj.sum(axis=1)).ravel()) @ adj)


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


def bone_pieces(rig) -> Pieces:
    """The kernel's fixed arrays for ``rig`` (its bones, moving set, rest figures)."""
    mesh = welded_mesh(rig.rest_points, rig.triangles)
    m, n_bones, rep = mesh.n_points, len(BONES), mesh.representative
    vb = sweep_vertex_bones(rig)[rep]
    rest = mesh.points(rig.rest_points).astype(np.float64)
    tris = mesh.triangles
    bones = triangle_bones(vb, tris)
    incidence = sp.csr_matrix((np.ones(3 * len(tris)), (tris.T.ravel(),
                                                         np.tile(np.arange(len(tris)), 3))),
                              shape=(m, len(tris)))
    average = neighbour_average(tris, m)
    face = np.cross(rest[tris[:, 1]] - rest[tris[:, 0]], rest[tris[:, 2]] - rest[tris[:, 0]])
    normal = incidence @ face
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    # each vertex's nearest fold joint (its largest gate) and that joint's back direction
    joints = FoldJoints(rig)
    gates = np.stack([j.gate(rig)[rep] for j in joints.joints])  # (J, M)
    gate, nearest = gates.max(axis=0), gates.argmax(axis=0)
    palmar = concatenated_keys(rig.sweeps).frames[joints.key_index][:, :, 0]  # (J, 3)
    back = np.where(gate[:, None] > 0, -palmar[nearest], -rig.frame.palm_normal)
    dorsal = smoothstep((np.einsum("ij,ij->i", normal, back) - DORSAL) / (1.0 - DORSAL))
    near = smoothstep((gate - REACH) / 0.2)
    along = (rest - rig.frame.origin) @ rig.frame.finger_dir / rig.frame.length
    near = np.where(vb <= 1, np.maximum(near, smoothstep(along / PALM)), near)
    share = dorsal * near
    # each vertex's bones (one-hot, blended over the borders), times its share, spread
    weights = sp.csr_matrix((np.ones(m), (np.arange(m), vb)), shape=(m, n_bones))
    for _ in range(BLEND):
        weights = average @ weights
    weights = sp.diags(share / np.asarray(weights.sum(axis=1)).ravel()) @ weights
    for _ in range(SPREAD):
        weights = average @ weights
    share = np.asarray(weights.sum(axis=1)).ravel()
    weights = sp.csr_matrix(sp.diags(1.0 / np.maximum(share, 1e-300)) @ weights)
    share = share * dorsal
    share[share < CUT * share.max()] = 0.0
    moving = np.flatnonzero(share > 0)
    slot = np.full(m, -1)
    slot[moving] = np.arange(len(moving))
    # the caps' fans: (border edge, centroid row), the centroids rows N.. of the kernel's points
    parts = PartVolumes(tris, bones, n_bones)
    n_in, n_tris = rig.n_points, len(tris)
    fans = np.concatenate([rep[parts.cap_edges], n_in + parts.cap_loop[:, None]], axis=1)
    guarded = np.concatenate([(slot[tris] >= 0).any(axis=1), np.ones(len(fans), bool)])
    bones = np.concatenate([bones, parts.cap_labels])
    labels = bones + n_bones * guarded
    order = np.argsort(labels, kind="stable")
    labels, bones = labels[order], bones[order]
    face = np.concatenate([face, np.zeros((len(fans), 3))])[order]
    incidence = sp.hstack([incidence, sp.csr_matrix((m, len(fans)))]).tocsc()[:, order]
    corners = np.concatenate([slot[tris], np.full((len(fans), 3), -1)])[order]
    n_guard = int(guarded.sum())
    area = np.linalg.norm(face, axis=1)
    tri_bone = sp.csr_matrix((area, (np.arange(len(order)), bones)),
                             shape=(len(order), n_bones))
    phi = incidence @ tri_bone
    phi = sp.csr_matrix(sp.diags(1.0 / np.maximum(np.asarray(phi.sum(axis=1)).ravel(),
                                                   1e-300)) @ phi)
    w, p = weights[moving].tocoo(), phi[moving].tocsr()
    rows, cols, vals = [], [], []
    for s, c, wv in zip(w.row, w.col, w.data):  # entry phi_sb W_sc at row b B + c
        lo, hi = p.indptr[s], p.indptr[s + 1]
        rows.append(p.indices[lo:hi] * n_bones + c)
        cols.append(np.full(hi - lo, s))
        vals.append(p.data[lo:hi] * wv)
    jacobian = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                     np.concatenate(cols))),
                             shape=(n_bones * n_bones, len(moving)))
    corners = corners[len(order) - n_guard:]
    mine = corners >= 0
    corner_sum = sp.csr_matrix((np.ones(int(mine.sum())), (corners[mine],
                                np.nonzero(mine)[0])), shape=(len(moving), n_guard))
    centroids = parts.centroids.tocsr()
    inside = np.flatnonzero(slot[mesh.index] >= 0)
    all_tris = np.concatenate([rep[tris], fans])[order]
    return Pieces(triangles=all_tris, labels=labels, n_guard=n_guard,
                  loop_members=rep[centroids.indices], loop_starts=centroids.indptr[:-1],
                  loop_weights=1.0 / np.diff(centroids.indptr),
                  rest_volume=6.0 * parts(rest), limit=LIMIT * bone_radius(rig, joints), mean=np.bincount(rep, minlength=n_in) / m,
                  share=share[moving], rest_size=np.linalg.norm(
                      (incidence[moving][:, len(order) - n_guard:] @ face[len(order) - n_guard:]),
                      axis=1),
                  membership=weights[moving].tocsr(), jacobian=jacobian,
                  normal_sum=incidence[moving][:, len(order) - n_guard:].tocsr(),
                  corner_sum=corner_sum, guard_corners=corners, targets=inside,
                  slots=slot[mesh.index[inside]])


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
