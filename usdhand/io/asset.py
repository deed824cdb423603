"""The imported hand: a mesh plus its skeleton, in the paper's joint names (no pxr here).

Every importer (glTF/GLB, UsdSkel, the sample-hand generator) returns a :class:`HandAsset`;
the rig builder only ever sees this type, so adding a format never touches the method.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from usdhand.anatomy import JOINT_NAMES
from usdhand.errors import UsdhandError
from usdhand.geometry.mesh import triangulate

TRANSFORM_RANGE = 1e6
"""Importers refuse rest transforms as out of range beyond this: a translation farther than
TRANSFORM_RANGE x the hand's size, or a 3x3 entry larger than TRANSFORM_RANGE (a scale of a
million), before such values reach the rig's rotation maths."""


def check_transform(m: np.ndarray, what: str, size: float) -> None:
    """Refuse a 4x4 row-vector transform (translation in the last row) that holds NaN or
    infinities or is out of range (:data:`TRANSFORM_RANGE`); ``what`` starts the message."""
    if not np.all(np.isfinite(m)):
        raise UsdhandError(f"{what} holds NaN or infinite values")
    rot, move = float(np.abs(m[:3, :3]).max()), float(np.abs(m[3, :3]).max())
    if rot > TRANSFORM_RANGE:
        raise UsdhandError(f"{what} out of range ({rot:.3g} > {TRANSFORM_RANGE:.3g})")
    if move > TRANSFORM_RANGE * size:
        raise UsdhandError(f"{what} translation out of range ({move:.3g} > "
                        f"{TRANSFORM_RANGE * size:.3g}, {TRANSFORM_RANGE:g} x the hand's "
                        "size)")


@dataclass
class HandAsset:
    """A hand mesh with its rest skeleton, as read from a file or generated.

    Attributes
    ----------
    points : (N, 3) float64 rest positions, in the asset's units (``meters_per_unit``).
    face_counts, face_indices : USD-style polygon topology (counts per face, flat indices).
    joint_positions : (25, 3) rest world positions of :data:`JOINT_NAMES`, same units as points.
    normals : (N, 3) per-vertex normals, or None.
    joint_matrices : (25, 4, 4) rest (bind) world transforms of the joints, row-vector convention
        as in USD (translation in the last row), or None when the input has only positions.
    uvs : (N, 2) per-vertex texture coordinates, or None.
    skin_indices, skin_weights : (N, K) influences into :data:`JOINT_NAMES` (canonical index),
        or None when the input carries no skin weights.
    side : ``"left"``/``"right"`` as declared by the input, or None when unknown.
    meters_per_unit, up_axis : stage units and up axis (``"Y"`` or ``"Z"``).
    source_joint_names : the input's name for each canonical joint (for messages and export).
    name : a prim-friendly name for the mesh.
    source : where it came from (a path, or ``"sample"``).
    """

    points: np.ndarray
    face_counts: np.ndarray
    face_indices: np.ndarray
    joint_positions: np.ndarray
    normals: np.ndarray | None = None
    uvs: np.ndarray | None = None
    joint_matrices: np.ndarray | None = None
    skin_indices: np.ndarray | None = None
    skin_weights: np.ndarray | None = None
    side: str | None = None
    meters_per_unit: float = 1.0
    up_axis: str = "Y"
    source_joint_names: list[str] = field(default_factory=lambda: list(JOINT_NAMES))
    name: str = "Hand"
    source: str = ""

    @property
    def triangles(self) -> np.ndarray:
        """(T, 3) fan triangulation of the polygon faces."""
        return triangulate(self.face_counts, self.face_indices)
