"""The kernels (usdhand.geometry.kernels): every numba body against its numpy body, and the choice
between them (USDHAND_NUMBA, long bakes, numba imported only when a compiled body runs).

Each kernel is run through the code that calls it, once with ``USDHAND_NUMBA=0`` and once
with ``=1``, and the two results held within the kernel's tolerance."""
from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pytest
from conftest import GLB_RIGS, ROOT

import usdhand
from usdhand.deformers.stack import DeformerStack
from usdhand.deformers.sweep_stage import SweepBlend
from usdhand.geometry.kernels import backend, vertex_normals
from usdhand.geometry.kernels.sparse_dense import sparse_dense
from usdhand.geometry.mesh import VertexNormals, weld
from usdhand.rig.pose import clamp_angles, pose_keys, pose_skeleton
from usdhand.rig.presets import preset_angles

needs_numba = pytest.mark.skipif(not backend.installed(),
                                 reason="numba not installed (optional extra)")

KERNEL_TOLERANCE = 1e-6
"""Max difference between the numba and numpy stacks, in hand lengths (the kernels sum the
bones' volumes in another order)."""
VOLUME_TOLERANCE = 4e-6
"""The same for the stack with the volume stage, in hand lengths (measured: 1.4e-6 at the
fist and the random poses on the 7,500-vertex sample hand; see :func:`volume_case`)."""
RIGS = ["sample_rig", *GLB_RIGS]


class Agreement(NamedTuple):
    """A numpy result, the numba one, and how close they must be (np.testing.assert_allclose:
    |numba - numpy| <= atol + rtol |numpy|)."""

    what: str
    numpy: np.ndarray
    numba: np.ndarray
    rtol: float
    atol: float


def _both(monkeypatch, compute: Callable[[], object]) -> tuple:
    """``compute()`` with the numpy bodies, then with the numba bodies."""
    got = []
    for flag, name in (("0", "numpy"), ("1", "numba")):
        monkeypatch.setenv("USDHAND_NUMBA", flag)
        assert backend.backend() == name
        got.append(compute())
    return tuple(got)


def _angles(rig, preset: str, frames: int) -> np.ndarray:
    return clamp_angles(rig.dofs, preset_angles(preset, frames))


def vertex_normals_case(rig, preset, asset, monkeypatch) -> list[Agreement]:
    seam, _ = weld(rig.rest_points)
    vn = VertexNormals(asset.triangles, rig.n_points, seam, np.float32)
    pts = DeformerStack(rig).evaluate(_angles(rig, preset, 4))
    layout = np.ascontiguousarray(pts.transpose(1, 2, 0), dtype=np.float32)
    ref, got = _both(monkeypatch, lambda: vn(layout))
    return [Agreement("normals", ref, got, 1e-7, 1e-5)]


def sparse_dense_case(rig, preset, asset, monkeypatch) -> list[Agreement]:
    """The sweep stage's own operator, with its empty rows, and a random one."""
    import scipy.sparse as sp

    op = SweepBlend(rig.sweeps, rig.parents, rig.bind_t, rig.bind_tdh, rig.weights,
                    dtype=np.float32).operator
    rng = np.random.default_rng(3)
    x = rng.standard_normal((op.shape[1], 48)).astype(np.float32)
    cases = [(op, x, 1), (op, x, 8),  # its entries come in groups of 8 (one per pair)
             (sp.random(300, 90, density=0.05, format="csr", random_state=4),
              rng.standard_normal((90, 7)), 1)]
    out = []
    for matrix, x, block in cases:
        ref, got = _both(monkeypatch, lambda: sparse_dense(matrix, x, block))
        assert got.dtype == ref.dtype and got.shape == ref.shape
        scale = np.abs(ref).max()
        assert scale > 0
        tol = 1e-6 if x.dtype == np.float32 else 1e-12
        out.append(Agreement(f"{matrix.shape}, block {block}", ref, got, 1e-7, tol * scale))
    return out


def _posing(rig, preset, monkeypatch) -> tuple:
    """Skeleton, sweep keys and the sampled sweep motions, numpy's then numba's, in float64."""
    blend = SweepBlend(rig.sweeps, rig.parents, rig.bind_t, rig.bind_tdh, rig.weights)
    angles = _angles(rig, preset, 8)

    def compute():
        rot, trans = pose_skeleton(rig, angles)
        pos, frames = pose_keys(blend.keys, rig.parents, rot, trans)
        return {"rotations": rot, "translations": trans, "key positions": pos,
                "key frames": frames, "motions": blend.motions(rot, trans)}

    return _both(monkeypatch, compute)


def _posing_agreements(ref: dict, got: dict, names: list[str]) -> list[Agreement]:
    out = []
    for name in names:
        assert ref[name].shape == got[name].shape
        out.append(Agreement(name, ref[name], got[name], 1e-7,
                             1e-12 * max(1.0, np.abs(ref[name]).max())))
    return out


def posed_bones_case(rig, preset, asset, monkeypatch) -> list[Agreement]:
    ref, got = _posing(rig, preset, monkeypatch)
    rot = got["rotations"]
    np.testing.assert_allclose(np.swapaxes(rot, -1, -2) @ rot, np.broadcast_to(np.eye(3),
                               rot.shape), atol=1e-12)
    assert np.abs(rot - np.eye(3)).max() > 0.1  # the pose really turns the bones
    return _posing_agreements(ref, got, ["rotations", "translations"])


def posed_keys_case(rig, preset, asset, monkeypatch) -> list[Agreement]:
    ref, got = _posing(rig, preset, monkeypatch)
    return _posing_agreements(ref, got, ["key positions", "key frames"])


def sampled_rotations_case(rig, preset, asset, monkeypatch) -> list[Agreement]:
    """The slerp basis and the sampled rotations through the sweep motions (the basis itself
    may differ where a key pair does not turn: its axis is then arbitrary, and multiplied by
    sin 0)."""
    ref, got = _posing(rig, preset, monkeypatch)
    return _posing_agreements(ref, got, ["motions"])


def _stages(rig, preset, monkeypatch, names: list[str]) -> list[Agreement]:
    """The stack up to the kernel's stage, numpy against numba; and that stage did move the
    skin in the pose."""
    angles = _angles(rig, preset, 6)
    stack = DeformerStack(rig, names)
    ref, got = _both(monkeypatch, lambda: stack.evaluate(angles))
    length = rig.frame.length
    before = DeformerStack(rig, ["sweep", "palm", "crease"]).evaluate(angles)
    assert np.abs(got - before).max() > 1e-3 * length
    return [Agreement(f"stages {names}", ref, got, 0.0, KERNEL_TOLERANCE * length)]


def fold_case(rig, preset, asset, monkeypatch) -> list[Agreement]:
    return _stages(rig, preset, monkeypatch, ["sweep", "palm", "crease", "selfIntersection"])


def volume_case(rig, preset, asset, monkeypatch) -> list[Agreement]:
    """The whole stack: the volume kernel's numpy body measures the bones' volumes from
    float32 determinants, so its pushes carry float32's rounding of the volumes' residual
    (:data:`VOLUME_TOLERANCE`)."""
    agreements = _stages(rig, preset, monkeypatch, DeformerStack(rig).names)
    return [a._replace(atol=VOLUME_TOLERANCE * rig.frame.length) for a in agreements]


KERNELS = {
    "vertex_normals": (vertex_normals_case, ["sample_rig"], ["grasp"]),
    "sparse_dense": (sparse_dense_case, ["sample_rig"], [None]),
    "posed_bones": (posed_bones_case, RIGS, ["fist", "grasp", "wave"]),
    "posed_keys": (posed_keys_case, RIGS, ["fist", "grasp", "wave"]),
    "slerp_basis+sampled_rotations": (sampled_rotations_case, RIGS, ["fist", "grasp", "wave"]),
    "fold_rule": (fold_case, RIGS, ["fist", "grasp"]),
    "bone_volume": (volume_case, RIGS, ["fist", "grasp"]),
}
"""Kernel -> (its agreements, the rigs and presets it runs on)."""


@needs_numba
@pytest.mark.filterwarnings("ignore:.*outside its limits")
@pytest.mark.parametrize("kernel, rig_name, preset", [
    pytest.param(k, r, p, id="-".join(filter(None, (k, r, p))))
    for k, (_, rigs, presets) in KERNELS.items() for r in rigs for p in presets])
def test_numba_body_matches_numpy(kernel, rig_name, preset, request, sample_asset,
                                  monkeypatch):
    case = KERNELS[kernel][0]
    agreements = case(request.getfixturevalue(rig_name), preset, sample_asset, monkeypatch)
    assert agreements
    for a in agreements:
        np.testing.assert_allclose(a.numba, a.numpy, rtol=a.rtol, atol=a.atol, err_msg=a.what)


@needs_numba
def test_kernel_choice_env_and_long_bakes(tmp_path, sample_asset, monkeypatch):
    """USDHAND_NUMBA=1/0 decides; without it the kernels run only in a bake of
    backend.AUTO_WORK vertex-frames or more (the normals, computed in the writing process,
    show which body ran)."""
    monkeypatch.delenv("USDHAND_NUMBA", raising=False)
    assert not backend.available()
    with backend.preferred():
        assert backend.available()
        monkeypatch.setenv("USDHAND_NUMBA", "0")
        assert not backend.available()
    monkeypatch.setenv("USDHAND_NUMBA", "1")
    assert backend.available()

    src = tmp_path / "hand.usdc"
    usdhand.write_sample(sample_asset, str(src))
    usdhand.rig_file(str(src), str(tmp_path / "rig.usdc"))
    usdhand.animate_file(str(tmp_path / "rig.usdc"), "fist", str(tmp_path / "fist.usdc"),
                         frames="1:4")
    calls = []
    compiled = vertex_normals.numba_body

    def counting(*args):
        calls.append(1)
        return compiled(*args)

    monkeypatch.setattr(vertex_normals, "numba_body", counting)
    monkeypatch.setattr(backend, "AUTO_WORK", 4 * sample_asset.points.shape[0])  # this bake
    for env, expect in (("", True), ("0", False)):
        calls.clear()
        monkeypatch.setenv("USDHAND_NUMBA", env)
        out = tmp_path / f"baked{env or 'auto'}.usdc"
        report = usdhand.bake(str(tmp_path / "fist.usdc"), str(out))
        assert bool(calls) == expect
        assert report.kernels == ("numba" if expect else "numpy")


LAZY = """
import os, sys
import usdhand, usdhand.cli, usdhand.geometry.kernels.fold_rule, usdhand.geometry.kernels.posing
import usdhand.geometry.kernels.sampled_rotations, usdhand.geometry.kernels.sparse_dense
import usdhand.geometry.kernels.vertex_normals, usdhand.geometry.kernels.bone_volume
assert "numba" not in sys.modules, "imported with usdhand"
usdhand.bake(sys.argv[1], sys.argv[2] + "/numpy.usdc")
print("numba" in sys.modules)
os.environ["USDHAND_NUMBA"] = "1"
usdhand.bake(sys.argv[1], sys.argv[2] + "/numba.usdc")
print("numba" in sys.modules)
"""


def test_numba_is_imported_only_when_a_compiled_body_runs(tmp_path, sample_asset):
    """``import usdhand`` and the kernels' modules do not import numba, nor does a bake on
    the numpy bodies (the default for a short one); a bake with ``USDHAND_NUMBA=1`` does,
    when numba is installed."""
    src = tmp_path / "hand.usdc"
    usdhand.write_sample(sample_asset, str(src))
    usdhand.rig_file(str(src), str(tmp_path / "rig.usdc"))
    usdhand.animate_file(str(tmp_path / "rig.usdc"), "fist", str(tmp_path / "fist.usdc"),
                         frames="1:4")
    env = {k: v for k, v in os.environ.items() if k != "USDHAND_NUMBA"}
    run = subprocess.run([sys.executable, "-c", LAZY, str(tmp_path / "fist.usdc"),
                          str(tmp_path)], capture_output=True, text=True, env=env,
                         cwd=ROOT, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["False", str(backend.installed())]
