"""The fixed operators the deformer stages build at load, against straightforward references
on the sample and glTF hands: the sweep blend's CSR operator (the sweep stage's, and the
volume stage's sweep axis), the joint gates and the joint radii. The constructors are
vectorized for speed (benchmarks/bench_setup.py); these say they still build the same
numbers."""
from __future__ import annotations

import numpy as np
import pytest
from conftest import GLB_RIGS

from usdhand.deformers.joints import RADIUS_SPAN, FoldJoints
from usdhand.deformers.sweep_stage import SweepBlend
from usdhand.deformers.volume import VolumeDeformer
from usdhand.geometry.bspline import interpolating_spline
from usdhand.geometry.falloff import smoothstep
from usdhand.geometry.joint_planes import GATE_RADIUS, GATE_SPAN, joint_gate
from usdhand.geometry.sweep import hat_weights, local_offsets, orientation_at


@pytest.fixture(params=["sample_rig", *GLB_RIGS])
def rig(request):
    return request.getfixturevalue(request.param)


def _reference_operator(blend: SweepBlend, bind_t, bind_tdh, weights) -> np.ndarray:
    """The blend operator as a dense (M, 4 Q) matrix, one sweep at a time: V from eq. (1)
    with R(t) formed as a matrix, then each hat node's weighted rest offset R0(u)^T (V - T0(u))
    and weight in the node's 4 columns."""
    dense = np.zeros((len(bind_t), 4 * blend.n_samples))
    for k, keys in enumerate(blend.sweeps):
        idx = np.nonzero(weights[:, k] > 0)[0]
        t = bind_t[idx, k]
        curve = interpolating_spline(keys.params, keys.positions)
        v = np.einsum("nij,nj->ni", orientation_at(keys.frames, keys.params, t),
                      local_offsets(bind_tdh[idx, k])) + curve(t)
        u = blend.grid.samples[k]
        rot_u, pos_u = orientation_at(keys.frames, keys.params, u), curve(u)
        j, lam = hat_weights(u, t)
        for node, h in ((j, 1.0 - lam), (j + 1, lam)):
            w = weights[idx, k] * h
            offset = np.einsum("nji,nj->ni", rot_u[node], v - pos_u[node])
            col = 4 * (blend.grid.sample_start[k] + node)
            for c in range(3):
                dense[idx, col + c] = w * offset[:, c]
            dense[idx, col + 3] = w
    return dense


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_sweep_blend_operator_matches_the_reference(rig, dtype):
    blend = SweepBlend(rig.sweeps, rig.parents, rig.bind_t, rig.bind_tdh, rig.weights,
                       dtype=dtype)
    op = blend.operator
    assert op.dtype == dtype and op.has_sorted_indices
    pairs = (rig.weights > 0).sum(axis=1)
    assert np.array_equal(np.diff(op.indptr), 8 * pairs)  # 8 entries per (point, sweep)
    dense = _reference_operator(blend, rig.bind_t, rig.bind_tdh, rig.weights)
    rel = 1e-6 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(op.toarray(), dense, rtol=rel, atol=rel * np.abs(dense).max())


def test_axis_operator_matches_the_reference(sample_rig):
    """A sweep blend on the sweep axes (bind_tdh None): the hat nodes' T(u) columns only."""
    rig = sample_rig
    ids = np.arange(0, rig.n_points, 3)
    axis = SweepBlend(rig.sweeps, rig.parents, rig.bind_t[ids], None, rig.weights[ids],
                      dtype=np.float32)
    weights = rig.weights[ids]
    zeros = np.zeros((len(ids),) + rig.bind_tdh.shape[1:])
    dense = _reference_operator(axis, rig.bind_t[ids], zeros, weights)
    dense[:, np.arange(dense.shape[1]) % 4 != 3] = 0.0  # no offsets: no rotation columns
    op = axis.operator
    assert np.array_equal(np.diff(op.indptr), 2 * (weights > 0).sum(axis=1))
    np.testing.assert_allclose(op.toarray(), dense, rtol=1e-6,
                               atol=1e-6 * np.abs(dense).max())


def test_volume_pieces(sample_rig):
    """The volume stage's fixed parts: memberships a partition of unity over the 16 bones,
    shares in [0, 1] (less on the palm side), 16 rest volumes, the moving set's input
    vertices all mapped, and the triangles with a corner in it last."""
    rig = sample_rig
    pieces = VolumeDeformer(rig).pieces
    w = pieces.membership
    np.testing.assert_allclose(np.asarray(w.sum(axis=1)).ravel(), 1.0, rtol=1e-12)
    assert w.shape == (len(pieces.share), 16) and len(pieces.rest_volume) == 16
    assert pieces.share.min() > 0.0 and pieces.share.max() <= 1.0
    share = np.zeros(rig.n_points)
    share[pieces.targets] = pieces.share[pieces.slots]
    rest = rig.rest_points - rig.frame.origin
    palm_side = rest @ rig.frame.palm_normal > 0
    assert share[palm_side].mean() < 0.5 * share[~palm_side].mean()
    assert set(pieces.slots) == set(range(len(pieces.share)))
    moving = np.zeros(rig.n_points + len(pieces.loop_starts), dtype=bool)
    moving[pieces.targets] = True
    g = len(pieces.triangles) - pieces.n_guard
    assert not moving[pieces.triangles[:g]].any()
    assert np.all(np.diff(pieces.labels) >= 0)


def _reference_gate(rest, t, weight, t_joint, t_prev, t_next, center, radius):
    """joint_gate's formula evaluated at every vertex."""
    near = 1.0 - smoothstep((np.linalg.norm(rest - center, axis=1) - GATE_RADIUS[0] * radius)
                            / ((GATE_RADIUS[1] - GATE_RADIUS[0]) * radius))
    span = np.where(t < t_joint, (t - t_prev) / (t_joint - t_prev),
                    (t_next - t) / (t_next - t_joint))
    return weight * near * smoothstep(span / GATE_SPAN)


def test_joint_gates_and_radii_match_the_reference(rig):
    joints = FoldJoints(rig)
    assert len(joints) == 14
    for j in joints.joints:
        t, w = rig.bind_t[:, j.sweep], rig.weights[:, j.sweep]
        args = (j.t_joint, j.t_prev, j.t_next, j.center)
        ref = _reference_gate(rig.rest_points, t, w, *args, j.radius)
        assert np.array_equal(j.gate(rig), ref)
        assert np.array_equal(joint_gate(rig.rest_points, t, np.sqrt(w), *args, j.radius),
                              _reference_gate(rig.rest_points, t, np.sqrt(w), *args, j.radius))
        reach = RADIUS_SPAN * min(j.t_joint - j.t_prev, j.t_next - j.t_joint)
        ring = (w >= 0.5) & (np.abs(t - j.t_joint) < reach)
        assert j.radius == float(np.median(np.linalg.norm(rig.rest_points[ring] - j.center,
                                                          axis=1)))
