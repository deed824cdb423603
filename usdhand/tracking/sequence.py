"""One recorded hand in memory: times, joints, positions, optional orientations, tracked flags.

Every reader returns a :class:`HandSequence`, every writer and the solver take one, so a new
file format touches only its reader and writer.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from usdhand.errors import TrackingError
from usdhand.tracking.jointnames import FAMILY_JOINTS
from usdhand.tracking.poses import UNIT_TOLERANCE

SIDES = ("left", "right")


@dataclass
class HandSequence:
    """A hand-tracking recording of one hand.

    Attributes
    ----------
    family : ``"webxr"``, ``"openxr"`` or ``"mediapipe"`` (what the joints are).
    joints : the family's joint names in the family's order
        (:data:`~usdhand.tracking.jointnames.FAMILY_JOINTS`).
    times : (F,) seconds, strictly increasing.
    positions : (F, J, 3) metres, in the recording's one reference space; joints that were
        not tracked hold values filled from neighbouring frames.
    tracked : (F, J) bool, False where a joint was not tracked (and was filled).
    orientations : (F, J, 4) unit quaternions (x, y, z, w) of the joint frames (-Z along the
        bone toward the tip, -Y out of the palm side), or None (positions only).
    radii : (F, J) metres from the joint to the skin, or None.
    handedness : ``"left"`` or ``"right"``: the hand the joints are.
    source : the file it was read from (for messages), or "".
    """

    family: str
    joints: tuple[str, ...]
    times: np.ndarray
    positions: np.ndarray
    tracked: np.ndarray
    handedness: str
    orientations: np.ndarray | None = None
    radii: np.ndarray | None = None
    source: str = ""

    def __post_init__(self) -> None:
        where = self.source or "hand sequence"
        if self.family not in FAMILY_JOINTS:
            raise TrackingError(f"{where}: unknown joint family {self.family!r}; expected one "
                                f"of {', '.join(FAMILY_JOINTS)}")
        if tuple(self.joints) != FAMILY_JOINTS[self.family]:
            raise TrackingError(f"{where}: the joints are not the {self.family} family's, in "
                                "its order")
        if self.handedness not in SIDES:
            raise TrackingError(f"{where}: handedness must be 'left' or 'right', got "
                                f"{self.handedness!r}")
        self.joints = tuple(self.joints)
        self.times = np.asarray(self.times, dtype=np.float64)
        self.positions = np.asarray(self.positions, dtype=np.float64)
        self.tracked = np.asarray(self.tracked, dtype=bool)
        f, j = len(self.times), len(self.joints)
        shapes = {"times": (self.times, (f,)), "positions": (self.positions, (f, j, 3)),
                  "tracked": (self.tracked, (f, j))}
        if self.orientations is not None:
            self.orientations = np.asarray(self.orientations, dtype=np.float64)
            shapes["orientations"] = (self.orientations, (f, j, 4))
        if self.radii is not None:
            self.radii = np.asarray(self.radii, dtype=np.float64)
            shapes["radii"] = (self.radii, (f, j))
        for name, (a, shape) in shapes.items():
            if a.shape != shape:
                raise TrackingError(f"{where}: {name} has shape {a.shape}, expected {shape}")
            if a.dtype != bool and not np.all(np.isfinite(a)):
                raise TrackingError(f"{where}: {name} holds NaN or infinite values")
        if f == 0:
            raise TrackingError(f"{where}: no frames")
        if self.orientations is not None and np.any(
                np.abs(np.linalg.norm(self.orientations, axis=-1) - 1.0) > UNIT_TOLERANCE):
            raise TrackingError(f"{where}: orientations are not unit quaternions")
        if f > 1 and not np.all(np.diff(self.times) > 0):
            raise TrackingError(f"{where}: times are not strictly increasing")

    @property
    def n_frames(self) -> int:
        return len(self.times)

    @property
    def filled_frames(self) -> int:
        """Frames where at least one joint was not tracked (and was filled)."""
        return int(np.count_nonzero(~self.tracked.all(axis=1)))

    def joint(self, name: str) -> int:
        """Index of joint ``name`` in :attr:`joints`."""
        return self.joints.index(name)
