"""The whole-process bake: the deforming work shared by several forked children
(the same bytes as one process, items in order, errors raised), and the volume stage's
edge-wise cone sums against the per-triangle determinants they replace."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import usdhand
from usdhand import ahead
from usdhand.deformers.volume import LATERAL, VolumeDeformer
from usdhand.geometry.falloff import smoothstep
from usdhand.rig.pose import clamp_angles, pose_skeleton
from usdhand.rig.presets import preset_angles
from usdhand.stages.base import FrameBatch


@pytest.fixture(scope="module")
def fist_file(tmp_path_factory, sample_asset) -> Path:
    d = tmp_path_factory.mktemp("bakeproc")
    usdhand.write_sample(sample_asset, str(d / "hand.usdc"))
    usdhand.rig_file(str(d / "hand.usdc"), str(d / "rig.usdc"))
    usdhand.animate_file(str(d / "rig.usdc"), "fist", str(d / "fist.usdc"), frames="1:70")
    return d / "fist.usdc"


def test_shared_children_bake_byte_identical(fist_file, tmp_path, monkeypatch):
    """Two deforming children (batches round-robin) write the same bytes as one process."""
    outputs = {}
    for procs in ("3", "1"):
        monkeypatch.setenv("USDHAND_BAKE_PROCESSES", procs)
        if procs == "3":
            assert ahead.deforming_processes(5) == 2
        outputs[procs] = tmp_path / f"p{procs}.usdc"
        usdhand.bake(str(fist_file), str(outputs[procs]))
    assert outputs["3"].read_bytes() == outputs["1"].read_bytes()


def test_deforming_processes_policy(monkeypatch):
    monkeypatch.delenv("USDHAND_BAKE_PROCESSES", raising=False)
    cpus = os.cpu_count() or 1
    assert ahead.deforming_processes(1) == 1  # one batch: one child
    assert ahead.deforming_processes(100) == max(1, min(cpus, 50))
    monkeypatch.setenv("USDHAND_BAKE_PROCESSES", "4")
    assert ahead.deforming_processes(1) == 3


@pytest.mark.parametrize("processes", ["1", "3"])
def test_ahead_shares_interleave_and_raise(monkeypatch, processes):
    """Items of two shares come back in the order of the whole sequence; an exception in
    either share is raised when its turn comes, after the items before it."""
    monkeypatch.setenv("USDHAND_BAKE_PROCESSES", processes)

    def produce(share, shares):
        for n in range(share, 9, shares):
            yield {"n": n, "a": np.full((4, 3), n, dtype=np.float32)}

    with ahead.Ahead(produce, slot_bytes=4096, shares=2) as items:
        got = [(x["n"], x["a"].copy()) for x in items]
    assert [n for n, _ in got] == list(range(9))
    assert all(np.all(a == n) for n, a in got)

    def failing(share, shares):
        for n in range(share, 9, shares):
            if n == 5:
                raise ValueError("frame 5: non-finite points")
            yield n

    seen = []
    with pytest.raises(ValueError, match="frame 5"):
        with ahead.Ahead(failing, slot_bytes=1024, shares=2) as items:
            for n in items:
                seen.append(n)
    assert seen == [0, 1, 2, 3, 4]


def _cone_coefficients(level, out, axis, origins, frames) -> np.ndarray:
    """Straightforward float64 reference of a level's cubic: 6 V(beta) summed over each
    triangle's cone from its joint centre, in world axes (np.cross), coefficients (4, J, F)
    found by evaluating V at four betas."""
    here = out[level.vertex].astype(np.float64)  # (Q, 3, F)
    ax = frames[level.ids][:, :, 0][level.joint]  # (Q, 3, F)
    ay = frames[level.ids][:, :, 1][level.joint]
    r = here - axis.astype(np.float64)
    rx, ry = np.einsum("qcf,qcf->qf", r, ax), np.einsum("qcf,qcf->qf", r, ay)
    g = level.gate[:, None]
    move = g[:, None] * (LATERAL * ry[:, None] * ay
                         + (rx * smoothstep(rx / (level.ramp[:, None])))[:, None] * ax)
    p = here - origins[level.ids][level.joint]
    betas = np.array([0.0, 1.0, -1.0, 2.0])
    vals = []
    for b in betas:
        q = p + b * move
        a, bb, c = (q[level.corners[k]] for k in range(3))  # (T, 3, F)
        det = np.einsum("tcf,tcf->tf", a, np.cross(bb, c, axis=1))
        sums = np.zeros((len(level.ids), det.shape[1]))
        np.add.at(sums, level.tri_joint, level.tri_weight[:, None] * det)
        vals.append(sums)
    vander = betas[:, None] ** np.arange(4)[None]
    return np.einsum("ij,jkf->ikf", np.linalg.inv(vander), np.array(vals))


def test_volume_numpy_cubic_matches_reference(sample_rig, monkeypatch):
    """The numpy path's edge-wise sums give the same cubic as summing every triangle's cone
    determinant in world axes (float64), to float32 rounding; the last coefficient is 0
    because the moves lie in the joint planes."""
    monkeypatch.setenv("USDHAND_NUMBA", "0")
    from usdhand.deformers.stack import DeformerStack

    stack = DeformerStack(sample_rig)
    names = stack.names
    angles = clamp_angles(sample_rig.dofs, preset_angles("fist", 6))
    rot, trans = pose_skeleton(sample_rig, angles)
    rest = sample_rig.rest_points
    fb = FrameBatch(angles, rot, trans, np.broadcast_to(rest, (6,) + rest.shape))
    for name, st in zip(names, stack.stages):
        if name == "volume":
            break
        fb.points = st.deform(fb)
    vol = stack.stages[names.index("volume")]
    assert isinstance(vol, VolumeDeformer)
    out = np.ascontiguousarray(np.asarray(fb.points).transpose(1, 2, 0), dtype=np.float32)
    origins, frames = vol.joints.posed(fb)
    axis = np.ascontiguousarray(vol.axis(fb.rotations, fb.translations, fb).transpose(1, 2, 0))
    level = vol.levels[0]
    captured = {}
    import usdhand.geometry.kernels.volume_level as volume_module

    real = volume_module.solve_cubic

    def spy(coef, target, bounds):
        captured["coef"] = coef.copy()
        return real(coef, target, bounds)

    monkeypatch.setattr(volume_module, "solve_cubic", spy)
    ref = _cone_coefficients(level, out.copy(), axis[vol.axis_rows[0]], origins, frames)
    volume_module.numpy_body(
        volume_module.LevelBatch(out, axis, vol.axis_rows[0], origins, frames), level)
    scale = np.abs(ref[0]).max()
    assert np.abs(captured["coef"][3]).max() == 0
    assert np.abs(ref[3]).max() < 1e-9 * scale  # the reference's own cubic term: rounding
    for k in range(3):  # float32 sums over thousands of cones against float64
        np.testing.assert_allclose(captured["coef"][k], ref[k], rtol=0,
                                   atol=1e-4 * np.abs(ref[k]).max())
