"""The sample hand's rig and recordings of it for the hand-tracking tests (built once)."""
from __future__ import annotations

import functools
import json

import numpy as np

import usdhand
from usdhand.tracking import joints_from_rig


@functools.lru_cache(maxsize=None)
def small_rig(side: str = "right"):
    """The sample hand at 1,500 vertices, rigged."""
    return usdhand.build_rig(usdhand.make_sample_hand(1500, side))


def random_angles(rig, frames: int, seed: int) -> np.ndarray:
    """(frames, 24) uniform random angles within the rig's limits."""
    rng = np.random.default_rng(seed)
    return rng.uniform(rig.dofs.lower, rig.dofs.upper, size=(frames, len(rig.dofs.names)))


def smooth_angles(rig, frames: int, fps: float, seed: int) -> np.ndarray:
    """(frames, 24) sinusoids at 0.3-0.8 Hz over 60% of each DOF's range (wrist still)."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    lo, hi = rig.dofs.lower, rig.dofs.upper
    phase, freq = rng.uniform(0, 2 * np.pi, len(lo)), rng.uniform(0.3, 0.8, len(lo))
    a = (lo + hi) / 2 + 0.3 * (hi - lo) * np.sin(2 * np.pi * freq * t[:, None] + phase)
    a[:, -2:] = 0.0
    return a


def recording(family: str = "webxr", frames: int = 4, seed: int = 0):
    """A short recording of the sample rig in random poses."""
    rig = small_rig()
    return joints_from_rig(rig, random_angles(rig, frames, seed), family)


def dump(path, doc) -> str:
    path.write_text(json.dumps(doc))
    return str(path)
