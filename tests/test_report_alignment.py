"""Trajectory alignment (Umeyama) and ATE on hand-made cases with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from roamfree.report.alignment import absolute_trajectory_error, align, associate, umeyama


def rot(axis, angle) -> np.ndarray:
    """Rodrigues' formula."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1.0]], dtype=float)


def test_a_rigid_copy_is_aligned_exactly():
    R, t = rot([1, 2, 3], 0.8), np.array([4.0, -2.0, 0.5])
    y = SQUARE @ R.T + t
    R_hat, t_hat, s = umeyama(SQUARE, y)
    np.testing.assert_allclose(R_hat, R, atol=1e-12)
    np.testing.assert_allclose(t_hat, t, atol=1e-12)
    assert s == 1.0
    # and with scale
    R_hat, t_hat, s = umeyama(SQUARE, 2.5 * SQUARE @ R.T + t, with_scale=True)
    assert s == pytest.approx(2.5, abs=1e-12)
    np.testing.assert_allclose(R_hat, R, atol=1e-12)


def test_reflection_is_never_returned():
    """A mirrored copy: the best rotation is not the reflection (det R = +1 via S)."""
    y = SQUARE * [1, 1, -1]
    R, _, _ = umeyama(SQUARE, y)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


def test_symmetric_offsets_cannot_be_aligned_away():
    """Square corners pushed out radially by ±0.1 alternately in z: the centroid and the
    principal directions are unchanged, so the best SE(3) is the identity and the ATE is 0.1."""
    x = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], dtype=float)
    y = x + np.array([[0, 0, 0.1], [0, 0, -0.1], [0, 0, 0.1], [0, 0, -0.1]])
    err = absolute_trajectory_error(np.arange(4.0), x, np.arange(4.0), y, alignment="se3")
    assert err.rmse == pytest.approx(0.1, abs=1e-12)
    np.testing.assert_allclose(err.alignment.rotation, np.eye(3), atol=1e-12)


def test_se2_rotates_about_z_and_leaves_z_alone():
    x = SQUARE.copy()
    R = rot([0, 0, 1], -1.2)
    y = x @ R.T + [3.0, 4.0, 0.0]
    y[:, 2] += 0.7  # a height offset SE(2) must not remove
    T = align(x, y, "se2")
    np.testing.assert_allclose(T.rotation, R, atol=1e-12)
    np.testing.assert_allclose(T.translation, [3.0, 4.0, 0.0], atol=1e-12)
    err = absolute_trajectory_error(np.arange(5.0), x, np.arange(5.0), y, alignment="se2")
    np.testing.assert_allclose(err.errors, 0.7, atol=1e-12)
    # SE(3) removes it
    assert absolute_trajectory_error(np.arange(5.0), x, np.arange(5.0), y, alignment="se3").max < 1e-12


def test_no_alignment_and_known_errors():
    t = np.arange(4.0)
    gt = np.zeros((4, 3))
    est = np.array([[0.3, 0, 0], [0, 0.4, 0], [0, 0, 0], [0, 0, 1.2]])
    err = absolute_trajectory_error(t, est, t, gt)
    np.testing.assert_allclose(err.errors, [0.3, 0.4, 0.0, 1.2])
    assert err.rmse == pytest.approx(math.sqrt((0.09 + 0.16 + 1.44) / 4))
    assert err.max == 1.2 and err.mean == pytest.approx(0.475) and err.median == pytest.approx(0.35)


def test_association_interpolates_or_pairs_the_nearest():
    t_gt = np.array([0.0, 1.0, 2.0])
    p_gt = np.array([[0, 0, 0], [1, 0, 0], [1, 2, 0]], dtype=float)
    t_est = np.array([-0.5, 0.25, 1.5, 2.5])
    p_est = np.zeros((4, 3))
    ts, _, y = associate(t_est, p_est, t_gt, p_gt)
    np.testing.assert_array_equal(ts, [0.25, 1.5])
    np.testing.assert_allclose(y, [[0.25, 0, 0], [1, 1, 0]])
    ts, _, y = associate(t_est, p_est, t_gt, p_gt, max_dt=0.3)
    np.testing.assert_array_equal(ts, [0.25])
    np.testing.assert_allclose(y, [[0, 0, 0]])
    err = absolute_trajectory_error(t_est, p_est, t_gt, p_gt)
    assert err.unmatched == 2
    with pytest.raises(ValueError, match="no estimate pose has ground truth"):
        absolute_trajectory_error([5.0], [[0, 0, 0]], t_gt, p_gt)


def test_degenerate_inputs_are_errors():
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=float)
    with pytest.raises(ValueError, match="collinear"):
        umeyama(line, line + 1)
    with pytest.raises(ValueError, match="cannot determine"):
        umeyama(line[:2], line[:2])
    with pytest.raises(ValueError, match="alignment must be"):
        align(line, line, "affine")


@settings(max_examples=60, deadline=None)
@given(
    axis=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1),
    angle=st.floats(-3.1, 3.1),
    t=st.lists(st.floats(-100, 100), min_size=3, max_size=3),
    seed=st.integers(0, 10_000),
)
def test_random_rigid_transforms_are_recovered(axis, angle, t, seed):
    x = np.random.default_rng(seed).normal(size=(12, 3)) * 5
    R = rot(axis, angle)
    R_hat, t_hat, _ = umeyama(x, x @ R.T + t)
    np.testing.assert_allclose(R_hat, R, atol=1e-9)
    np.testing.assert_allclose(t_hat, t, atol=1e-8)
