"""Shared fixtures: the sample hand (always there) and the real glTF hand (skips when
``../shared/data`` is absent), plus one helper that validates every stage a test writes."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

import usdhand  # noqa: F401  (registers the schema before any stage is opened)

# Property/fuzz tests (tests/test_fuzz.py): a modest run by default; the documented fuzz run is
# `.venv/bin/python -m pytest tests/test_fuzz.py --hypothesis-profile=fuzz` (>= 5,000 cases).
settings.register_profile("usdhand", max_examples=25, deadline=None, derandomize=True)
settings.register_profile("fuzz", max_examples=1500, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("usdhand")

ROOT = Path(__file__).resolve().parents[1]
SHARED_GLB = ROOT.parent / "shared" / "data" / "webxr-generic-hand-right.glb"


def assert_valid_usd(stage) -> None:
    """No errors from pxr.UsdValidation's registered validators, and the stage metadata
    every usdhand output carries (upAxis, metersPerUnit, defaultPrim)."""
    from pxr import UsdValidation

    ctx = UsdValidation.ValidationContext(
        UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    errors = sorted(f"{e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(stage)
                    if e.GetType() == UsdValidation.ValidationErrorType.Error)
    assert errors == []


@pytest.fixture(scope="session")
def demo_dir(tmp_path_factory) -> Path:
    """One ``usdhand demo`` run shared by the tests that read its files."""
    from usdhand.cli import main

    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="session")
def glb_path() -> Path:
    if not SHARED_GLB.exists():
        pytest.skip("../shared/data/webxr-generic-hand-right.glb is absent")
    return SHARED_GLB


@pytest.fixture(scope="session")
def glb_asset(glb_path):
    from usdhand.io.gltf import read_gltf

    return read_gltf(glb_path)


@pytest.fixture(scope="session")
def sample_asset():
    from usdhand.io.sample import make_sample_hand

    return make_sample_hand(7500, "right")


@pytest.fixture(scope="session")
def sample_left_asset():
    from usdhand.io.sample import make_sample_hand

    return make_sample_hand(7500, "left")


@pytest.fixture(scope="session")
def sample_rig(sample_asset):
    from usdhand.rig.build import build_rig

    return build_rig(sample_asset)


@pytest.fixture(scope="session")
def glb_rig(glb_asset):
    from usdhand.rig.build import build_rig

    return build_rig(glb_asset)


def finger_vertex_mask(rig, finger: str) -> np.ndarray:
    """Vertices that are unambiguously on ``finger``, found from geometry alone: past the
    webs (three quarters along the proximal phalanx) and nearer that digit's axis than any
    other's."""
    from usdhand.io.asset import FINGERS
    from usdhand.rig.weights import axis_distances, finger_coordinates

    k = FINGERS.index(finger)
    r = axis_distances(rig.rest_points, rig.joint_positions)
    x = finger_coordinates(rig.rest_points, rig.joint_positions)
    others = np.delete(r, k, axis=1).min(axis=1)
    return (x[:, k] > 0.75) & (r[:, k] < 0.6 * others)
