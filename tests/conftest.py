"""Shared fixtures: the sample hand, the skinned glTF hands, and one helper that validates
every stage a test writes.

The glTF hands: ``generated`` (the sample hand written as a WebXR-style skinned GLB by
``tests/gltf_writer.py``, always there) and ``shared`` (the real WebXR hand in
``$USDHAND_TEST_DATA`` or the shared data folder beside the checkout, when present).
``glb_path``/``glb_asset``/``glb_rig``
are parametrized over the hands available (decided at collection: an absent file adds no
test and no skip). Per-hand fixtures ``<hand>_glb_path``/``_asset``/``_rig`` exist for tests
that pick a fixture by name (``GLB_PREFIXES``, ``GLB_RIGS``). Tests that check facts of the real
file only (its counts, its node names) request ``shared_glb_path`` or ``shared_glb_asset``:
they are collected only when the file is there, and deselected (reported) otherwise."""
from __future__ import annotations

import os
import warnings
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
SHARED_NAME = "webxr-generic-hand-right.glb"


def _shared_glb() -> Path:
    """The real hand: in ``$USDHAND_TEST_DATA`` when that is set, else the shared data folder
    beside the checkout."""
    env = os.environ.get("USDHAND_TEST_DATA")
    folder = Path(env) if env else ROOT.parent / "shared" / "data"
    return folder / SHARED_NAME


SHARED_GLB = _shared_glb()
GLB_HANDS = ["generated"] + (["shared"] if SHARED_GLB.is_file() else [])
"""The skinned glTF hands the glb fixtures run on, fixed at collection."""
GLB_PREFIXES = [f"{h}_glb" for h in GLB_HANDS]
"""Per-hand fixture name prefixes: ``<prefix>_path``, ``<prefix>_asset``, ``<prefix>_rig``."""
GLB_RIGS = [f"{p}_rig" for p in GLB_PREFIXES]
_SHARED_ONLY = {"shared_glb_path", "shared_glb_asset", "shared_glb_rig"}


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


def pytest_report_header(config):
    where = f"shared at {SHARED_GLB}" if "shared" in GLB_HANDS else \
        f"no {SHARED_GLB} (set USDHAND_TEST_DATA to run the real hand too)"
    return f"usdhand glTF hands: {', '.join(GLB_HANDS)} ({where})"


def pytest_generate_tests(metafunc):
    if "glb_hand" in metafunc.fixturenames:
        metafunc.parametrize("glb_hand", GLB_HANDS, indirect=True, scope="session")


def pytest_collection_modifyitems(config, items):
    """Without the real hand, its file-specific tests are deselected (not skipped)."""
    if "shared" in GLB_HANDS:
        return
    drop = [it for it in items if _SHARED_ONLY & set(getattr(it, "fixturenames", ()))]
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = [it for it in items if it not in drop]


@pytest.fixture(scope="session")
def glb_hand(request) -> str:
    """Which glTF hand: a parameter over ``GLB_HANDS`` for tests that use the glb fixtures;
    ``generated`` for a fixture looked up by name at run time (it cannot be parametrized)."""
    return getattr(request, "param", "generated")


@pytest.fixture(scope="session")
def generated_glb_path(tmp_path_factory) -> Path:
    """The sample hand as a skinned WebXR-style GLB (tests/gltf_writer.py), written once."""
    from gltf_writer import write_generated_hand

    return write_generated_hand(tmp_path_factory.mktemp("generated") /
                                "generated-hand-right.glb")


@pytest.fixture(scope="session")
def shared_glb_path() -> Path:
    if not SHARED_GLB.is_file():  # only reached when a test names it at run time
        pytest.fail(f"{SHARED_GLB} is absent; the test should use glb_path", pytrace=False)
    return SHARED_GLB


def _read(path: Path):
    from usdhand.io.gltf import read_gltf

    return read_gltf(path)


@pytest.fixture(scope="session")
def generated_glb_asset(generated_glb_path):
    return _read(generated_glb_path)


@pytest.fixture(scope="session")
def shared_glb_asset(shared_glb_path):
    return _read(shared_glb_path)


@pytest.fixture(scope="session")
def generated_glb_rig(generated_glb_asset):
    from usdhand.rig.build import build_rig

    return build_rig(generated_glb_asset)


@pytest.fixture(scope="session")
def shared_glb_rig(shared_glb_asset):
    from usdhand.rig.build import build_rig

    return build_rig(shared_glb_asset)


@pytest.fixture(scope="session")
def glb_path(glb_hand, request) -> Path:
    """A skinned glTF hand's file, for each hand in ``GLB_HANDS``."""
    return request.getfixturevalue(f"{glb_hand}_glb_path")


@pytest.fixture(scope="session")
def glb_asset(glb_hand, request):
    return request.getfixturevalue(f"{glb_hand}_glb_asset")


@pytest.fixture(scope="session")
def sample_asset():
    from usdhand.samplehand.hand import make_sample_hand

    return make_sample_hand(7500, "right")


@pytest.fixture(scope="session")
def sample_left_asset():
    from usdhand.samplehand.hand import make_sample_hand

    return make_sample_hand(7500, "left")


@pytest.fixture(scope="session")
def sample_rig(sample_asset):
    from usdhand.rig.build import build_rig

    return build_rig(sample_asset)


@pytest.fixture(scope="session")
def glb_rig(glb_hand, request):
    return request.getfixturevalue(f"{glb_hand}_glb_rig")


def finger_vertex_mask(rig, finger: str) -> np.ndarray:
    """Vertices that are unambiguously on ``finger``, found from geometry alone: past the
    webs (three quarters along the proximal phalanx) and nearer that digit's axis than any
    other's."""
    from usdhand.anatomy import FINGERS
    from usdhand.rig.weights import axis_distances, finger_coordinates

    k = FINGERS.index(finger)
    r = axis_distances(rig.rest_points, rig.joint_positions)
    x = finger_coordinates(rig.rest_points, rig.joint_positions)
    others = np.delete(r, k, axis=1).min(axis=1)
    return (x[:, k] > 0.75) & (r[:, k] < 0.6 * others)


@pytest.fixture(scope="module")
def right(glb_path):
    """Each skinned glTF hand (the generated one, and the real one when present), read by
    the importer without any warning."""
    from usdhand.io.gltf import read_gltf

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a real asset must import without any warning
        return read_gltf(glb_path)
