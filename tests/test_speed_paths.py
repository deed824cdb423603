"""The fast paths against the reference evaluations they replace.

- the sweep stage's sparse sampled operator vs eq. (1) evaluated exactly in float64;
- the batched normals (numpy, and the backend that runs) vs per-frame float64 normals
  (numba against numpy, kernel by kernel: tests/test_kernels.py);
- the streamed (chunked, incremental-save) .usdc bake vs the in-memory layer path, and vs
  the deformer and normals evaluated directly;
- the bake deforming in a forked child (usdhand.ahead) vs in-process: the same bytes.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
from conftest import GLB_RIGS
from pxr import Usd, UsdGeom

import usdhand
from usdhand import ahead
from usdhand.deformers.stack import DeformerStack
from usdhand.deformers.sweep_stage import SweepBlend
from usdhand.geometry.kernels import vertex_normals
from usdhand.geometry.mesh import VertexNormals, face_normals, vertex_face_matrix, weld
from usdhand.geometry.sweep import orientation_at, reconstruct_rest
from usdhand.rig.pose import clamp_angles, pose_skeleton
from usdhand.rig.presets import preset_angles

POSED_TOLERANCE = 1e-3
"""Max deviation of the sampled sweep from exact eq. (1), in hand lengths, over the presets
(measured: 4.2e-4 at the fist on the sample and glTF hands with 8 samples per segment)."""


@pytest.fixture(params=["sample_rig", *GLB_RIGS])
def rig(request):
    return request.getfixturevalue(request.param)


def _poses(rig, preset: str, frames: int = 12):
    angles = clamp_angles(rig.dofs, preset_angles(preset, frames))
    return pose_skeleton(rig, angles)


def _blend(rig, **kw) -> SweepBlend:
    return SweepBlend(rig.sweeps, rig.parents, rig.bind_t, rig.bind_tdh, rig.weights, **kw)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_sampled_sweep_is_exact_at_rest(rig, dtype):
    blend = _blend(rig, dtype=dtype)
    rot, trans = _poses(rig, "fist", 2)
    rot[:], trans[:] = np.eye(3), 0.0
    fast = blend(rot, trans)
    assert np.abs(fast - blend.exact(rot, trans)).max() <= 1e-6 * rig.frame.length
    assert np.abs(fast[0] - rig.rest_points).max() <= 1e-5 * rig.frame.length


@pytest.mark.filterwarnings("ignore:.*outside its limits")
@pytest.mark.parametrize("preset", ["fist", "grasp", "wave"])
def test_sampled_sweep_follows_exact_eq1(rig, preset):
    blend = _blend(rig, dtype=np.float32)
    rot, trans = _poses(rig, preset)
    err = np.abs(blend(rot, trans) - blend.exact(rot, trans)).max()
    assert err <= POSED_TOLERANCE * rig.frame.length


def test_finer_sampling_converges_to_exact(sample_rig):
    rot, trans = _poses(sample_rig, "fist", 2)
    errs = []
    for per in (2, 4, 8):
        blend = _blend(sample_rig, per_segment=per)
        errs.append(np.abs(blend(rot, trans) - blend.exact(rot, trans)).max())
    # hat interpolation: the error falls ~4x per halving of the spacing
    assert errs[1] < errs[0] / 2.5 and errs[2] < errs[1] / 2.5


@pytest.mark.filterwarnings("ignore:.*outside its limits")
def test_axis_blend_follows_the_position_curves(rig):
    """bind_tdh=None: the blended points on the sweeps' axes (the volume stage's), i.e. eq. (1)
    with zero offsets, up to the chords between samples; 2 operator entries per pair."""
    zeros = np.zeros_like(rig.bind_tdh)
    on_axis = SweepBlend(rig.sweeps, rig.parents, rig.bind_t, zeros, rig.weights)
    axis = SweepBlend(rig.sweeps, rig.parents, rig.bind_t, None, rig.weights)
    assert axis.operator.nnz * 4 == _blend(rig).operator.nnz
    for preset in ("rest", "fist", "grasp"):
        rot, trans = _poses(rig, "fist" if preset == "rest" else preset, 3)
        if preset == "rest":
            rot[:], trans[:] = np.eye(3), 0.0
        # measured: 1.3e-4 (rest, the chords) and 3.3e-4 (fist) of the hand length
        err = np.abs(axis(rot, trans) - on_axis.exact(rot, trans)).max()
        assert err <= POSED_TOLERANCE * rig.frame.length


def test_threaded_batches_equal_one_thread(sample_rig):
    """Consecutive batches deformed on two threads give the same points, in order (and by
    default in batches of 32 frames instead of 16: the same points within float32 rounding,
    since BLAS may sum a taller product in another order, as OpenBLAS does on AMD Zen 2)."""
    stack = DeformerStack(sample_rig)
    angles = clamp_angles(sample_rig.dofs, preset_angles("fist", 40))
    one = list(stack.batches(angles, threads=1))
    two = list(stack.batches(angles, batch=16, threads=2))
    assert [sl for sl, _ in one] == [sl for sl, _ in two] == [slice(0, 16), slice(16, 32),
                                                              slice(32, 40)]
    for (_, a), (_, b) in zip(one, two):
        np.testing.assert_array_equal(a, b)
    default = list(stack.batches(angles, threads=2))
    assert [sl for sl, _ in default] == [slice(0, 32), slice(32, 40)]
    size = np.ptp(sample_rig.rest_points, axis=0).max()
    np.testing.assert_allclose(np.concatenate([p for _, p in default]),
                               np.concatenate([p for _, p in one]), rtol=0, atol=1e-6 * size)


def test_sweep_stage_output_layout(sample_rig):
    stack = DeformerStack(sample_rig)
    angles = clamp_angles(sample_rig.dofs, preset_angles("fist", 5))
    out = stack.evaluate(angles)
    assert out.shape == (5, sample_rig.n_points, 3)
    (_, pts), = list(stack.batches(angles))
    # the stage returns a transposed view of a frames-innermost array (no copy needed)
    assert np.ascontiguousarray(pts.transpose(1, 2, 0)).base is not None


def test_orientation_at_matches_slerp(sample_rig):
    from usdhand.geometry.rotations import slerp_matrices

    keys = sample_rig.sweeps[2]
    t = np.linspace(0, 1, 301)
    seg = np.clip(np.searchsorted(keys.params, t, side="right") - 1, 0, len(keys.params) - 2)
    s = np.clip((t - keys.params[seg]) / np.diff(keys.params)[seg], 0, 1)
    ref = slerp_matrices(keys.frames[seg], keys.frames[seg + 1], s)
    np.testing.assert_allclose(orientation_at(keys.frames, keys.params, t), ref, atol=1e-12)


def test_rest_reconstruction_matches_rest_points(sample_rig):
    k = 1
    idx = np.nonzero(sample_rig.weights[:, k] > 0)[0]
    keys = sample_rig.sweeps[k]
    rest = reconstruct_rest(keys.params, keys.positions, keys.frames,
                            sample_rig.bind_t[idx, k], sample_rig.bind_tdh[idx, k])
    assert np.abs(rest - sample_rig.rest_points[idx]).max() <= 1e-5 * sample_rig.frame.length


def _reference_normals(points: np.ndarray, triangles: np.ndarray, seam: np.ndarray):
    """Per-frame float64 normals the straightforward way (faces -> vertices -> welded)."""
    n = points.shape[-2]
    fn = face_normals(points, triangles)
    vn = np.einsum("nt,ftc->fnc", vertex_face_matrix(triangles, n).toarray(), fn)
    groups = np.zeros((points.shape[0], seam.max() + 1, 3))
    np.add.at(groups, (slice(None), seam), vn)
    vn = groups[:, seam]
    return vn / np.linalg.norm(vn, axis=-1, keepdims=True)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_batched_normals_match_reference(glb_rig, glb_asset, dtype):
    stack = DeformerStack(glb_rig)
    pts = stack.evaluate(clamp_angles(glb_rig.dofs, preset_angles("fist", 6)))
    tris = glb_asset.triangles
    seam, _ = weld(glb_rig.rest_points)
    ref = _reference_normals(pts, tris, seam)
    vn = VertexNormals(tris, glb_rig.n_points, seam, dtype)
    layout = np.ascontiguousarray(pts.transpose(1, 2, 0), dtype=dtype)
    tol = 1e-5 if dtype == np.float32 else 1e-10
    np.testing.assert_allclose(vertex_normals.numpy_body(layout, vn.sums()), ref, atol=tol)
    np.testing.assert_allclose(vn(layout), ref, atol=tol)


def _samples(path):
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))
    out = {}
    for attr in (mesh.GetPointsAttr(), mesh.GetNormalsAttr(), mesh.GetExtentAttr()):
        out[attr.GetName()] = {t: np.array(attr.Get(t)) for t in attr.GetTimeSamples()}
    return stage, out


def test_streamed_bake_equals_in_memory_bake(tmp_path, sample_asset, sample_rig):
    src = tmp_path / "hand.usdc"
    usdhand.write_sample(sample_asset, str(src))
    usdhand.rig_file(str(src), str(tmp_path / "rig.usdc"))
    usdhand.animate_file(str(tmp_path / "rig.usdc"), "fist", str(tmp_path / "fist.usdc"),
                         frames="1:40")  # 40 frames: several batches and saves
    usdhand.bake(str(tmp_path / "fist.usdc"), str(tmp_path / "streamed.usdc"))
    usdhand.bake(str(tmp_path / "fist.usdc"), str(tmp_path / "memory.usda"))
    stage, streamed = _samples(tmp_path / "streamed.usdc")
    _, memory = _samples(tmp_path / "memory.usda")
    assert list(streamed["points"]) == [float(t) for t in range(1, 41)]
    for name in ("points", "normals", "extent"):
        assert list(streamed[name]) == list(memory[name])
        for t in streamed[name]:
            np.testing.assert_array_equal(streamed[name][t], memory[name][t])
    assert stage.GetRootLayer().subLayerPaths[0] == "./fist.usdc"
    # and both hold what the deformer and the normals give directly
    from usdhand.usd.rig_check import read_rig
    from usdhand.usd.rigio import find_rigged_mesh

    rig_stage = Usd.Stage.Open(str(tmp_path / "rig.usdc"))
    rig = read_rig(find_rigged_mesh(rig_stage))
    angles = clamp_angles(rig.dofs, preset_angles("fist", 40))
    pts = DeformerStack(rig).evaluate(angles)
    seam, _ = weld(rig.rest_points)
    nrm = _reference_normals(pts[[0, 20, 39]], sample_asset.triangles, seam)
    for i, f in enumerate((0, 20, 39)):
        t = float(f + 1)
        np.testing.assert_allclose(streamed["points"][t], pts[f], atol=1e-5 * 20)
        np.testing.assert_allclose(streamed["normals"][t], nrm[i], atol=1e-5)
        np.testing.assert_allclose(streamed["extent"][t],
                                   [pts[f].min(0), pts[f].max(0)], atol=1e-4)


def test_forked_bake_is_byte_identical_to_in_process(tmp_path, sample_asset, monkeypatch):
    """The bake's deforming child process (usdhand.ahead) changes nothing in the file."""
    src = tmp_path / "hand.usdc"
    usdhand.write_sample(sample_asset, str(src))
    usdhand.rig_file(str(src), str(tmp_path / "rig.usdc"))
    usdhand.animate_file(str(tmp_path / "rig.usdc"), "fist", str(tmp_path / "fist.usdc"),
                         frames="1:40")
    monkeypatch.setenv("USDHAND_BAKE_PROCESSES", "2")
    forked = ahead.parallel()
    usdhand.bake(str(tmp_path / "fist.usdc"), str(tmp_path / "forked.usdc"))
    monkeypatch.setenv("USDHAND_BAKE_PROCESSES", "1")
    assert not ahead.parallel()
    usdhand.bake(str(tmp_path / "fist.usdc"), str(tmp_path / "serial.usdc"))
    assert forked == (hasattr(os, "fork") and (os.cpu_count() or 1) > 1)
    assert (tmp_path / "forked.usdc").read_bytes() == (tmp_path / "serial.usdc").read_bytes()


@pytest.mark.parametrize("processes", ["1", "2"])
def test_ahead_items_and_errors(monkeypatch, processes):
    """Items come back equal (arrays through the shared slots, or pickled when too big for
    them), in order; a producer's exception is raised in the consumer."""
    monkeypatch.setenv("USDHAND_BAKE_PROCESSES", processes)
    rng = np.random.default_rng(0)
    items = [(i, {"a": rng.normal(size=(5, 3)).astype(np.float32), "b": [rng.normal(size=7)]},
              rng.normal(size=(300, 3)) if i == 2 else None) for i in range(5)]

    def produce():
        yield from items

    with ahead.Ahead(produce, slot_bytes=1024) as received:
        got = [(i, {"a": d["a"].copy(), "b": [d["b"][0].copy()]},
                None if big is None else big.copy()) for i, d, big in received]
    assert [g[0] for g in got] == list(range(5))
    for (_, d, big), (_, e, big2) in zip(items, got):
        np.testing.assert_array_equal(d["a"], e["a"])
        np.testing.assert_array_equal(d["b"][0], e["b"][0])
        assert (big is None) == (big2 is None) and (big is None or np.array_equal(big, big2))

    def failing():
        yield np.zeros(3)
        raise ValueError("/Hand/Mesh: the deformer produced non-finite points")

    with pytest.raises(ValueError, match="non-finite points"):
        with ahead.Ahead(failing, slot_bytes=1024) as received:
            list(received)


def test_ahead_child_starts_at_construction_and_stops_when_left(tmp_path, monkeypatch):
    """The bake forks its deforming child as soon as the rig is read (it builds the stages
    while the parent prepares the output): the producer runs before anything is asked for,
    and leaving the context early stops an endless producer."""
    import time

    monkeypatch.setenv("USDHAND_BAKE_PROCESSES", "2")
    if not ahead.parallel():
        pytest.skip("needs fork and 2 CPUs")
    marker = tmp_path / "started"

    def produce():
        marker.write_text("1")
        n = 0
        while True:
            yield np.full(3, n)
            n += 1

    with ahead.Ahead(produce, slot_bytes=1024) as items:
        deadline = time.monotonic() + 30
        while not marker.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert marker.exists()
        got = []
        for x in items:
            got.append(x.tolist())
            if len(got) == 3:
                break
    assert got == [[0, 0, 0], [1, 1, 1], [2, 2, 2]]
    assert items.pid is None  # reaped



def test_vec3f_array_copies_exactly():
    """The bake's Vt conversion gives FromNumpy's array, bit for bit, and owns its values."""
    from pxr import Vt

    from usdhand.usd.vtarray import vec3f_array

    rng = np.random.default_rng(3)
    x = rng.normal(size=(1000, 3)).astype(np.float32)
    x[0] = [np.inf, -0.0, np.finfo(np.float32).tiny]
    a = vec3f_array(x)
    assert isinstance(a, Vt.Vec3fArray) and a == Vt.Vec3fArray.FromNumpy(x)
    kept = x.copy()
    x[:] = 0  # the source changes after the conversion: the array does not
    np.testing.assert_array_equal(np.asarray(a), kept)
    # other layouts and types: a contiguous float32 copy first (empty: FromNumpy), same values
    for other in (kept[::2], kept.astype(np.float64), kept.T.copy().T, kept[:0]):
        np.testing.assert_array_equal(np.asarray(vec3f_array(other)),
                                      np.asarray(other, dtype=np.float32))
