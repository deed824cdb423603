"""The whole-process bake: the deforming work shared by several forked children
(the same bytes as one process, items in order, errors raised), and the volume stage's
per-bone volumes against the quality report's."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import usdhand
from usdhand import ahead
from usdhand.rig.pose import clamp_angles
from usdhand.rig.presets import preset_angles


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


def test_volume_kernel_measures_the_reports_bone_volumes(sample_rig):
    """The kernel's per-bone volumes (6 V, its blocked sums over the triangles and the caps'
    fans) are the quality report's (PartVolumes, float64 per triangle), at rest and at a posed
    frame; and the chord step's sums, which measure again only the triangles with a corner in
    the moving set (about the frame's origin before the push), are the whole mesh's after a
    push of those vertices."""
    from usdhand.deformers.stack import DeformerStack
    from usdhand.deformers.volume import bone_pieces
    from usdhand.geometry.kernels import bone_volume
    from usdhand.metrics import QualityMeter

    rig = sample_rig
    fist = clamp_angles(rig.dofs, preset_angles("fist", 2))[-1:]
    posed = DeformerStack(rig, [n for n in rig.deformers if n != "volume"]).evaluate(fist)[0]
    pieces = bone_pieces(rig)
    meter = QualityMeter(rig, rig.triangles)
    n_bones = len(pieces.rest_volume)
    g = len(pieces.triangles) - pieces.n_guard
    t, labels = pieces.triangles, pieces.labels

    def kernel_sums(points, about=None):
        p = np.ascontiguousarray(points[:, :, None], dtype=np.float64)
        about = points if about is None else about
        origin = (pieces.mean @ about.astype(np.float64)).reshape(3, 1)
        planes = bone_volume._planes(p, origin, pieces)
        head = bone_volume._dets(planes, t[:g], labels[:g], n_bones)[:, 0]
        tail = bone_volume._faces(planes, t[g:], labels[g:] - n_bones, n_bones)[1][:, 0]
        return head, tail

    for points in (rig.rest_points, posed):
        head, tail = kernel_sums(points)
        reference = 6.0 * meter.parts(meter.mesh.points(points.astype(np.float64)))
        np.testing.assert_allclose(head + tail, reference, rtol=1e-9)
    np.testing.assert_allclose(pieces.rest_volume, 6.0 * meter.rest_parts, rtol=1e-9)
    pushed = posed.astype(np.float64).copy()
    rng = np.random.default_rng(0)
    pushed[pieces.targets] += 1e-2 * rig.frame.length * rng.standard_normal(
        (len(pieces.share), 3))[pieces.slots]
    head, _ = kernel_sums(posed)
    _, tail = kernel_sums(pushed, about=posed)  # the kernel keeps the frame's origin
    whole = kernel_sums(pushed, about=posed)
    np.testing.assert_allclose(head + tail, whole[0] + whole[1], rtol=1e-9)
    assert np.abs(head + tail - 6.0 * meter.parts(meter.mesh.points(posed))).max() > 1e-6 * \
        np.abs(head + tail).max()  # the push did change the volumes
