"""add_measurement takes a float t and float64 arrays as they are (the binding reads them in
place) and converts every other accepted form first: both ways must give the same result and
the same edges.

The reference for each reading is the same reading in the plain form (float t, C-contiguous
float64 arrays). The second test checks the sensor's cached factorization: GPS covariances
alternate between two matrices with repeats (served from the cache) and changes (factored anew),
and every edge's whitened residual must be L⁻¹ e for the Cholesky factor L of its own
covariance, with e from the same readings given unit covariance.
"""

from __future__ import annotations

import numpy as np
import pytest
import roamfree as rf
from conftest import GPS, MASTER, encoder_gps_events, new_encoder_gps_problem


def _diagonal(cov: np.ndarray) -> bool:
    return not np.any(cov - np.diag(np.diag(cov)))


def _form(k: int, e) -> tuple:
    """Reading ``e`` in another accepted form: (t, z, cov)."""
    t, z, cov = e.t, np.asarray(e.z, dtype=np.float64), np.asarray(e.cov, dtype=np.float64)
    if k == 0:  # numpy scalar t, lists
        return np.float64(t), z.tolist(), cov.tolist()
    if k == 1:  # tuple z, variances
        return float(t), tuple(z), np.diag(cov).copy() if _diagonal(cov) else cov
    # non-contiguous arrays of the same values
    return float(t), np.repeat(z, 2)[::2], np.asfortranarray(cov) if k == 2 else np.repeat(cov, 2, axis=1)[:, ::2]


@pytest.fixture(scope="module")
def events(short_scenario):
    return encoder_gps_events(short_scenario)[:400]


@pytest.mark.parametrize("form", range(4))
def test_every_accepted_form_gives_the_result_and_the_edges_of_the_plain_one(events, form):
    plain, other = new_encoder_gps_problem(), new_encoder_gps_problem()
    for e in events:
        z, cov = np.ascontiguousarray(e.z, dtype=np.float64), np.ascontiguousarray(e.cov, dtype=np.float64)
        expected = plain.add_measurement(e.sensor, float(e.t), z, cov)
        got = other.add_measurement(e.sensor, *_form(form, e))
        assert type(got) is rf.MeasurementResult
        assert (got.status, got.reason, got.pose_times) == (expected.status, expected.reason, expected.pose_times)
    for sensor in (MASTER, GPS):
        a, b = plain.get_sensor_residuals(sensor), other.get_sensor_residuals(sensor)
        assert len(a.t) > 0
        np.testing.assert_array_equal(b.t, a.t)
        np.testing.assert_array_equal(np.asarray(b.residuals), np.asarray(a.residuals))


def test_a_repeated_covariance_whitens_as_its_own_factorization_and_a_changed_one_too(events):
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 3))
    c1, c2 = 4e-4 * (a @ a.T / 3 + np.eye(3)), np.diag([1e-4, 9e-4, 4e-4])
    problem, unit = new_encoder_gps_problem(), new_encoder_gps_problem()
    covariances = []
    for e in events:
        cov = e.cov
        if e.sensor == GPS:
            cov = c2 if len(covariances) % 3 == 2 else c1  # c1, c1 (repeated), c2, c1, c1, c2, ...
            covariances.append(cov)
            unit.add_measurement(e.sensor, e.t, e.z, np.eye(3))
        else:
            unit.add_measurement(e.sensor, e.t, e.z, e.cov)
        problem.add_measurement(e.sensor, e.t, e.z, cov)
    got = problem.get_sensor_residuals(GPS)
    raw = np.asarray(unit.get_sensor_residuals(GPS).residuals)  # e: the unit covariance's L⁻¹ = I
    assert len(got.t) == len(covariances) >= 6
    # dead reckoning with the guessed r and L is off the GPS: errors far above rounding
    assert np.all(np.linalg.norm(raw, axis=1) > 1e-3)
    for k, (cov, e, r) in enumerate(zip(covariances, raw, np.asarray(got.residuals))):
        expected = np.linalg.solve(np.linalg.cholesky(cov), e)
        np.testing.assert_allclose(r, expected, rtol=1e-12, atol=1e-15, err_msg=f"GPS reading {k}")
