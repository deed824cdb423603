"""Which bone each vertex and triangle of a rigged hand belongs to (no pxr).

The quality report splits self-intersections into *fold* (the two triangles belong to the same
or adjacent bones: skin folding into itself at a bent joint, the deformer's fault) and
*contact* (other pairs: a fingertip pressing into the palm, the pose's), and measures volume
per bone. For the intersections a vertex's bone is its dominant skin joint's when the rig
carries the input's skin weights (:func:`skin_vertex_bones`: the way the hand was built),
else its sweeps' (:func:`vertex_bones`); the volumes always take the sweeps' bones
(:func:`sweep_vertex_bones`: their borders are the sweeps' joint parameters, cross-sections
at the joints, where a skin-weight border may run obliquely over the joint and its cap then
sweeps through the bone as the joint bends):

- a vertex's digit is its dominant sweep (argmax of ``rig.weights``), its bone the segment of
  its bind parameter t on that sweep between the sweep's ``joint_params`` (wrist, cmc, mp, pip,
  dip, tip for a finger; wrist, cmc, mp, ip, tip for the thumb);
- ``palm`` is everything proximal to a finger's MP (the four fingers' metacarpals together,
  the wrist and forearm) and proximal to the thumb's CMC; the thumb's metacarpal is its own
  bone, from its CMC to its MP;
- past the last joint parameter below the tip (the DIP, the thumb's IP) is the distal bone.

Adjacency (:func:`bone_graph`): palm - thumb metacarpal - thumb proximal - thumb distal, and
palm - <finger> proximal - <finger> middle - <finger> distal.

A triangle's bone is the bone of at least two of its corners, or, when all three differ,
its first corner's (:func:`triangle_bones`).
"""
from __future__ import annotations

import numpy as np

from usdhand.anatomy import FINGERS, JOINT_NAMES

PHALANGES = {"thumb": ("proximal", "distal"), "finger": ("proximal", "middle", "distal")}


def _bones() -> tuple[tuple[str, ...], dict[str, tuple[str, ...]]]:
    names, joints = ["palm"], {"palm": ("wrist",) + tuple(f"{f}_mp" for f in FINGERS[1:])}
    names.append("thumb_metacarpal")
    joints["thumb_metacarpal"] = ("thumb_cmc", "thumb_mp")
    for f in FINGERS:
        chain = ("mp", "ip", "tip") if f == "thumb" else ("mp", "pip", "dip", "tip")
        kinds = PHALANGES["thumb" if f == "thumb" else "finger"]
        for k, kind in enumerate(kinds):
            names.append(f"{f}_{kind}")
            joints[f"{f}_{kind}"] = (f"{f}_{chain[k]}", f"{f}_{chain[k + 1]}")
    return tuple(names), joints


BONES, BONE_JOINTS = _bones()
"""The 16 bones (palm, thumb metacarpal, 14 phalanges) and the joints that bound each."""
BONE_INDEX = {b: i for i, b in enumerate(BONES)}


def bone_graph() -> np.ndarray:
    """(B, B) bool: bones i and j are the same or adjacent (share a joint of the chain)."""
    adj = np.eye(len(BONES), dtype=bool)
    for f in FINGERS:
        kinds = ("metacarpal",) + PHALANGES["thumb"] if f == "thumb" else \
            PHALANGES["finger"]
        prev = "palm"
        for kind in kinds:
            i, j = BONE_INDEX[prev], BONE_INDEX[f"{f}_{kind}"]
            adj[i, j] = adj[j, i] = True
            prev = f"{f}_{kind}"
    return adj


JOINT_BONES: tuple[str, ...] = tuple(
    "palm" if j == "wrist" or (j.endswith("_cmc") and j != "thumb_cmc") else
    "thumb_metacarpal" if j == "thumb_cmc" else
    f"{j.split('_')[0]}_" + {"mp": "proximal", "pip": "middle", "ip": "distal", "dip": "distal",
                             "tip": "distal"}[j.split("_")[1]]
    for j in JOINT_NAMES)
"""The bone each canonical joint drives (the segment from the joint to its child): the wrist
and the fingers' CMCs the palm, the thumb's CMC its metacarpal, an MP the proximal phalanx,
a PIP the middle, a DIP (the thumb's IP) and a tip the distal."""


def vertex_bones(rig) -> np.ndarray:
    """(N,) index into :data:`BONES` of every rest vertex of ``rig``: its dominant skin
    joint's bone when the rig has skin weights, else its sweep's."""
    if rig.skin_indices is not None and rig.skin_weights is not None:
        return skin_vertex_bones(rig.skin_indices, rig.skin_weights)
    return sweep_vertex_bones(rig)


def skin_vertex_bones(indices: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(N,) bone of each vertex from its (N, K) skin influences: the bone
    (:data:`JOINT_BONES`) of its heaviest joint."""
    dominant = np.take_along_axis(np.asarray(indices), np.argmax(weights, axis=1)[:, None],
                                  axis=1)[:, 0]
    table = np.array([BONE_INDEX[b] for b in JOINT_BONES])
    return table[dominant]


def sweep_vertex_bones(rig) -> np.ndarray:
    """(N,) bone of every rest vertex of ``rig`` from its dominant sweep and bind t."""
    k = np.argmax(rig.weights, axis=1)
    t = rig.bind_t[np.arange(rig.n_points), k]
    out = np.zeros(rig.n_points, dtype=np.int64)
    for s, name in enumerate(rig.sweep_names):
        mine = k == s
        jp = rig.sweep(name).joint_params
        if name == "thumb":  # wrist, cmc, mp, ip, tip
            cuts, labels = jp[1:4], ("palm", "thumb_metacarpal", "thumb_proximal",
                                     "thumb_distal")
        else:  # wrist, cmc, mp, pip, dip, tip
            cuts, labels = jp[2:5], ("palm",) + tuple(f"{name}_{p}"
                                                      for p in PHALANGES["finger"])
        seg = np.searchsorted(cuts, t[mine], side="right")
        out[mine] = np.array([BONE_INDEX[b] for b in labels])[seg]
    return out


def triangle_bones(vertex_bone: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """(T,) bone of each triangle: the bone of two or three of its corners, else the first
    corner's."""
    b = np.asarray(vertex_bone)[np.asarray(triangles, dtype=np.int64)]
    return np.where((b[:, 1] == b[:, 2]) & (b[:, 0] != b[:, 1]), b[:, 1], b[:, 0])


def pair_kinds(triangle_bone: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(P,) kind of each intersecting pair of triangles: 0 both of the same bone (the skin
    buckling into itself), 1 adjacent bones (a fold at a bent joint), 2 other (contact)."""
    tb = np.asarray(triangle_bone)
    if not len(pairs):
        return np.zeros(0, dtype=np.int64)
    a, b = tb[pairs[:, 0]], tb[pairs[:, 1]]
    return np.where(a == b, 0, np.where(bone_graph()[a, b], 1, 2))


def is_fold(triangle_bone: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(P,) True where the two triangles of each pair have the same or adjacent bones."""
    tb = np.asarray(triangle_bone)
    return bone_graph()[tb[pairs[:, 0]], tb[pairs[:, 1]]] if len(pairs) else \
        np.zeros(0, dtype=bool)

