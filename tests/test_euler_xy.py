"""The closed-form rotation helpers behind SkelAnimation -> DOF angles
(usdhand.geometry.rotations: euler_xy, quat_multiply, quat_conjugate, nearest_rotations)."""
from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from usdhand.geometry.rotations import (
    euler_xy,
    nearest_rotations,
    quat_conjugate,
    quat_multiply,
)


def test_euler_xy_is_scipys_xyz_decomposition():
    r = Rotation.random(5000, random_state=4)
    a, b = euler_xy(r.as_quat(scalar_first=True))
    e = r.as_euler("XYZ")
    assert np.abs(a - e[:, 0]).max() <= 1e-9
    assert np.abs(b - e[:, 1]).max() <= 1e-12
    # the sign of a quaternion does not matter
    a2, b2 = euler_xy(-r.as_quat(scalar_first=True))
    assert np.array_equal(a, a2) and np.array_equal(b, b2)


def test_euler_xy_recovers_the_first_two_angles_whatever_the_twist():
    rng = np.random.default_rng(8)
    ang = np.column_stack([rng.uniform(-np.pi, np.pi, 2000),
                           rng.uniform(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3, 2000),
                           rng.uniform(-np.pi, np.pi, 2000)])
    q = Rotation.from_euler("XYZ", ang).as_quat(scalar_first=True)
    a, b = euler_xy(q)
    assert np.abs(np.angle(np.exp(1j * (a - ang[:, 0])))).max() <= 1e-9
    assert np.abs(b - ang[:, 1]).max() <= 1e-12


def test_euler_xy_at_gimbal_lock_takes_the_twist_as_zero():
    rng = np.random.default_rng(9)
    ang = np.column_stack([rng.uniform(-3, 3, 50), np.repeat([np.pi / 2, -np.pi / 2], 25),
                           rng.uniform(-3, 3, 50)])
    r = Rotation.from_euler("XYZ", ang)
    a, b = euler_xy(r.as_quat(scalar_first=True))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy: "Gimbal lock detected"
        e = r.as_euler("XYZ")
    assert np.abs(b - e[:, 1]).max() <= 1e-7
    assert np.abs(np.angle(np.exp(1j * (a - e[:, 0])))).max() <= 1e-6
    # and with c = 0 the two angles rebuild the rotation
    back = Rotation.from_euler("XYZ", np.column_stack([a, b, np.zeros(50)]))
    assert np.abs((back.inv() * r).magnitude()).max() <= 1e-6


def test_quat_multiply_composes_like_matrices():
    a, b = Rotation.random(300, random_state=1), Rotation.random(300, random_state=2)
    qa, qb = a.as_quat(scalar_first=True), b.as_quat(scalar_first=True)
    m = Rotation.from_quat(quat_multiply(qa, qb), scalar_first=True).as_matrix()
    assert np.abs(m - a.as_matrix() @ b.as_matrix()).max() <= 1e-12
    ident = quat_multiply(quat_conjugate(qa), qa)
    assert np.abs(ident - [1.0, 0.0, 0.0, 0.0]).max() <= 1e-12
    # broadcasting: one quaternion against many
    one = quat_multiply(qa[:1], qb)
    assert np.abs(one - quat_multiply(np.repeat(qa[:1], 300, axis=0), qb)).max() == 0.0


def test_nearest_rotations():
    r = Rotation.random(50, random_state=5).as_matrix()
    assert np.array_equal(nearest_rotations(r), r)  # rotations come back bit for bit
    rng = np.random.default_rng(3)
    scaled = r * rng.uniform(0.5, 2.0, (50, 1, 1))  # uniform scale: the rotation
    assert np.abs(nearest_rotations(scaled) - r).max() <= 1e-12
    skewed = r @ (np.eye(3) + 0.05 * rng.standard_normal((50, 3, 3)))
    n = nearest_rotations(skewed)
    assert np.abs(np.swapaxes(n, 1, 2) @ n - np.eye(3)).max() <= 1e-12
    assert np.all(np.linalg.det(n) > 0)
    mirrored = r * np.array([1.0, 1.0, -1.0])  # a reflection: still a proper rotation
    assert np.all(np.linalg.det(nearest_rotations(mirrored)) > 0)
