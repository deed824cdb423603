"""The ``volume`` stage: every bone's piece of skin keeps its rest volume (beyond the paper).

Rigid cross-sections swung through a bend overlap on the inside of the bend, and the
self-intersection rule flattens that overlap onto the joint plane: a bent finger loses volume
at its joints (Hyun et al. 2005 keep a limb's volume constant with a volume integral of its
sweep). The stage gives each bone (:mod:`usdhand.rig.bones`: the input's skin weights when
the rig has them, else the sweeps) its rest volume back where it was lost, per frame:

- the push is along the posed surface normal, not sideways across the cross-section;
- it is weighted towards the skin that faces the back of the hand at rest (:data:`DORSAL`:
  the palmar side of a bent joint is where the skin meets itself), and skin squeezed into a
  fold (posed / rest vertex area below :data:`FOLD_MASK`'s ends) is not pushed, so that the
  push does not run the fold into itself;
- one amount per bone, the bones' memberships smoothed over their borders (:data:`BLEND`
  neighbour averages) so the push has no step, and the push weights smoothed too
  (:data:`SMOOTH`);
- the amounts solve the linearized per-bone volumes, a 16 x 16 system per frame (a closed
  form: no search), refined by one chord step.

The per-frame solve is the kernel :mod:`usdhand.geometry.kernels.bone_volume`.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from usdhand.errors import UsdhandError
from usdhand.geometry.kernels.bone_volume import Pieces, restore
from usdhand.geometry.measure import PartVolumes, welded_mesh
from usdhand.rig.bones import BONES, sweep_vertex_bones, triangle_bones
from usdhand.stages.base import Deformer, FrameBatch, frames_last

DORSAL = 0.0
"""A vertex's share of the push: smoothstep of (n . b - DORSAL) / (1 - DORSAL), n its rest
normal and b the back of the hand's direction (full on the back, none on the palm side)."""
FOLD_MASK = (0.6, 0.95)
"""Posed / rest vertex area ratios between which the push fades in (skin squeezed below
the first is in a fold and is not pushed)."""
BLEND = 4
"""Neighbour averages of the bones' memberships (the push's blend over a bone's border)."""
SMOOTH = 2
"""Neighbour averages of the push weights, per frame."""


def neighbour_average(triangles: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) the mean over each vertex and its one-ring neighbours."""
    rows = np.concatenate([triangles[:, [k, k]].ravel() for k in range(3)] +
                          [np.arange(n), triangles.ravel(), np.roll(triangles, 1, 1).ravel()])
    cols = np.concatenate([np.roll(triangles, -1, 1)[:, [k, k]].ravel() for k in range(3)] +
                          [np.arange(n), np.roll(triangles, 1, 1).ravel(), triangles.ravel()])
    adj = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    adj.data[:] = 1.0
    return sp.csr_matrix(sp.diags(1.0 / np.asarray(adj.sum(axis=1)).ravel()) @ adj)


def bone_pieces(rig) -> Pieces:
    """The kernel's fixed arrays for ``rig`` (its welded mesh, bones, shares, rest figures)."""
    mesh = welded_mesh(rig.rest_points, rig.triangles)
    tris, m = mesh.triangles, mesh.n_points
    vb = sweep_vertex_bones(rig)[mesh.representative]
    labels = triangle_bones(vb, tris)
    parts = PartVolumes(tris, labels, len(BONES))
    rest = mesh.points(rig.rest_points).astype(np.float64)
    rest = rest - rest.mean(axis=0)
    incidence = sp.csr_matrix((np.ones(3 * len(tris)), (tris.T.ravel(),
                                                         np.tile(np.arange(len(tris)), 3))),
                              shape=(m, len(tris)))
    average = neighbour_average(tris, m)
    weights = sp.csr_matrix((np.ones(m), (np.arange(m), vb)), shape=(m, len(BONES)))
    for _ in range(BLEND):
        weights = average @ weights
    weights = sp.csr_matrix(sp.diags(1.0 / np.asarray(weights.sum(axis=1)).ravel()) @ weights)
    a, b, c = (rest[tris[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)
    normal = incidence @ face
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    u = np.clip((normal @ -rig.frame.palm_normal - DORSAL) / (1.0 - DORSAL), 0.0, 1.0)
    share = u * u * (3.0 - 2.0 * u)
    for _ in range(SMOOTH):
        share = average @ share
    six = 6.0 * parts(rest)
    return Pieces(rep=mesh.representative, index=mesh.index, triangles=tris, labels=labels,
                  cap_edges=parts.cap_edges, cap_loop=parts.cap_loop,
                  cap_labels=parts.cap_labels, centroids=parts.centroids.tocsr(),
                  incidence=incidence, average=average, membership=weights.tocsr(),
                  share=share, rest_area=np.maximum(incidence @ np.linalg.norm(face, axis=1),
                                                    1e-300),
                  rest_volume=six, lo=FOLD_MASK[0], hi=FOLD_MASK[1], smooth=SMOOTH,
                  typed={})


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
