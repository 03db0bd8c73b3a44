"""Rotation helpers at the boundaries: quaternion orders, matrix ↔ quaternion, and the ROS
roll/pitch/yaw covariance → body rotation vector map E, checked by finite differences."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from roamfree import rpy_degrees_to_quaternion
from roamfree.io.rotations import (
    quat_from_xyzw,
    quat_mul,
    quat_to_rot,
    quat_to_xyzw,
    rot_to_quat,
    rpy_covariance_to_body,
    rpy_from_quat,
    rpy_rate_matrix,
)

unit_quats = (
    st.lists(st.floats(-1, 1), min_size=4, max_size=4)
    .filter(lambda v: np.linalg.norm(v) > 0.1)
    .map(lambda v: np.asarray(v) / np.linalg.norm(v))
)


def rot_log(R) -> np.ndarray:
    """Rotation vector of R (angle < π), from the axis-angle formulas."""
    angle = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1) / 2)))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w / 2 if angle < 1e-12 else w * angle / (2 * math.sin(angle))


def test_orders():
    np.testing.assert_array_equal(quat_from_xyzw([1, 2, 3, 4]), [4, 1, 2, 3])
    np.testing.assert_array_equal(quat_to_xyzw([4, 1, 2, 3]), [1, 2, 3, 4])
    np.testing.assert_array_equal(quat_from_xyzw([[1, 2, 3, 4], [5, 6, 7, 8]])[1], [8, 5, 6, 7])


@settings(max_examples=100, deadline=None)
@given(q=unit_quats)
def test_matrix_round_trip(q):
    back = rot_to_quat(quat_to_rot(q))
    # q and −q are the same rotation; the canonical one has w ≥ 0 (either, when w = 0)
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-12
    assert back[0] >= 0


def test_matrix_to_quaternion_vectorized_near_every_pivot():
    # rotations by π − ε about each axis make each of x, y, z the pivot; identity makes w
    qs = [[1, 0, 0, 0]] + [
        [math.cos((math.pi - 1e-3) / 2)] + list(math.sin((math.pi - 1e-3) / 2) * np.eye(3)[i]) for i in range(3)
    ]
    qs = np.array(qs)
    np.testing.assert_allclose(rot_to_quat(quat_to_rot(qs)), qs, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(roll=st.floats(-3, 3), pitch=st.floats(-1.4, 1.4), yaw=st.floats(-3, 3))
def test_rpy_round_trip_and_rate_matrix_by_finite_differences(roll, pitch, yaw):
    q = rpy_degrees_to_quaternion(*np.degrees([roll, pitch, yaw]))
    np.testing.assert_allclose(rpy_from_quat(q), [roll, pitch, yaw], atol=1e-9)
    E = rpy_rate_matrix(roll, pitch)
    R = quat_to_rot(q)
    h = 1e-6
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        plus = quat_to_rot(rpy_degrees_to_quaternion(*np.degrees(np.array([roll, pitch, yaw]) + d)))
        minus = quat_to_rot(rpy_degrees_to_quaternion(*np.degrees(np.array([roll, pitch, yaw]) - d)))
        # R(a ± h e_k) = R exp(±h E e_k): the body rotation vector per unit angle
        column = (rot_log(R.T @ plus) - rot_log(R.T @ minus)) / (2 * h)
        np.testing.assert_allclose(column, E[:, k], atol=1e-6)


def test_rpy_covariance_to_body_matches_sampling():
    """Push angle samples through R(a) and read the body rotation vectors: their covariance is
    E Σ Eᵀ up to sampling error (20 000 samples: relative error ~1 %) and the second order."""
    rng = np.random.default_rng(0)
    a0 = np.array([0.4, -0.3, 1.0])
    cov = np.array([[4e-4, 1e-4, 0], [1e-4, 9e-4, 2e-4], [0, 2e-4, 1e-4]])
    samples = rng.multivariate_normal(a0, cov, size=20000)
    q0 = rpy_degrees_to_quaternion(*np.degrees(a0))
    R0T = quat_to_rot(q0).T
    dtheta = np.array([rot_log(R0T @ quat_to_rot(rpy_degrees_to_quaternion(*np.degrees(s)))) for s in samples])
    expected = rpy_covariance_to_body(cov, q0)
    np.testing.assert_allclose(np.cov(dtheta.T), expected, atol=0.03 * np.abs(expected).max())
    # level attitude: unchanged
    np.testing.assert_allclose(rpy_covariance_to_body(cov, rpy_degrees_to_quaternion(0, 0, 70)), cov, atol=1e-15)


def test_quat_mul_is_hamilton():
    i, j, k = [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]
    np.testing.assert_array_equal(quat_mul(i, j), k)
    np.testing.assert_array_equal(quat_mul(j, i), -np.asarray(k))
