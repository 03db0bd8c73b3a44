"""The diagnostics the core exposes (per-sensor whitened residuals, the joint covariance of
parameters) and the observability check built on them.

The check must say that a diff-drive baseline L is not determined by a straight drive (ω = 0:
L does not enter the predicted wheel speeds) and must not say it for an eight; and that only
the sum of two parameters is determined when the readings see only their sum. The diagnostics
are checked against independent references: the per-parameter covariance of another code path,
the closed-form posterior of a linear-Gaussian problem, and residuals whitened by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
import roamfree as rf
from roamfree import sim
from roamfree.config import load_config
from roamfree.config.observability import check, estimated_parameters
from roamfree.config.schema import Observability
from test_config import TRUE_L, TRUE_R, diff_drive_config, encoders_of, write_diff_drive_log


def _calibrate(folder, scenario, encoders=None):
    write_diff_drive_log(folder, scenario, encoders=encoders)
    session = load_config(diff_drive_config(folder), folder)
    for r in session.readings():
        session.feed(r)
    session.problem.estimate(60)
    estimated, varying = estimated_parameters(session)
    assert [e.name for e in estimated] == ["Odo_r", "Odo_L"] and varying == []
    return session, check(session.problem, estimated, session.config.observability)


def test_baseline_of_a_straight_drive_is_reported_undetermined(tmp_path):
    """20 s straight at 0.5 m/s: the wheel radius is determined (the GPS sees the distance), the
    baseline is not (its default tolerance: 10 % of the initial 0.5 m)."""
    scenario = sim.PlanarTwistScenario(twist=lambda t: (0.5 + 0 * t, 0 * t, 0 * t), duration=20.0, rate=50.0, seed=2)
    session, report = _calibrate(tmp_path, scenario, encoders_of(scenario, TRUE_R, TRUE_L, std=0.05))
    assert report.undetermined == {"Odo_L"}, [f.message for f in report.findings]
    (finding,) = [f for f in report.findings if "Odo_L" in f.parameters]
    assert finding.message.startswith("Odo_L is not determined by the data")
    assert finding.sigma_in_tolerances > 1
    # the radius is known to well within its tolerance, and near the truth
    sigma_r = report.sigmas["Odo_r"][0]
    assert sigma_r < 0.1 * 0.150
    assert abs(session.problem.get_parameter("Odo_r")[0] - TRUE_R) < 4 * sigma_r


def test_baseline_of_an_eight_is_determined(tmp_path):
    scenario = sim.DiffDriveScenario(duration=20.0, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=3)
    session, report = _calibrate(tmp_path, scenario)
    assert report.findings == [], [f.message for f in report.findings]
    for name, truth in (("Odo_r", TRUE_R), ("Odo_L", TRUE_L)):
        sigma = report.sigmas[name][0]
        assert abs(session.problem.get_parameter(name)[0] - truth) < 4 * sigma


# --- the joint covariance ------------------------------------------------------------------


def _field_problem(prior_h: float | None, prior_b: float | None, n: int = 40, std: float = 0.1):
    """A magnetometer at the fixed first pose (R = I) reading z = h + b + noise: only h + b is seen."""
    problem = rf.FusionProblem(None, t0=0.0, solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    problem.add_sensor("Odo", rf.SensorType.GENERIC_ODOMETER, master=True)
    problem.add_sensor("Mag", rf.SensorType.VECTOR_FIELD)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Mag_h", [0.2, 0.0, -0.4], fixed=False)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Mag_b", [0.0, 0.0, 0.0], fixed=False)
    if prior_h is not None:
        problem.add_prior("Mag_h", [0.2, 0.0, -0.4], [prior_h**2] * 3)
    if prior_b is not None:
        problem.add_prior("Mag_b", [0.0, 0.0, 0.0], [prior_b**2] * 3)
    rng = np.random.default_rng(0)
    for _k in range(n):
        problem.add_measurement("Mag", 0.0, np.array([0.25, 0.05, -0.35]) + std * rng.standard_normal(3), [std**2] * 3)
    problem.add_measurement("Odo", 0.1, np.zeros(6), [1e-4] * 6)
    problem.estimate(20)
    return problem


def test_joint_covariance_is_the_closed_form_posterior_of_a_linear_problem():
    """z = h + b + noise (N readings, σ), priors σ_h, σ_b: per axis the posterior information is
    [[1/σ_h² + N/σ², N/σ²], [N/σ², 1/σ_b² + N/σ²]]; its inverse is the joint covariance, and its
    diagonal blocks are what get_parameter_covariance gives by another code path."""
    sh, sb, n, std = 0.3, 0.05, 40, 0.1
    problem = _field_problem(sh, sb, n, std)
    joint = problem.get_joint_parameter_covariance(["Mag_h", "Mag_b"])
    assert not joint.regularized and joint.unconstrained == []
    info = np.array([[1 / sh**2 + n / std**2, n / std**2], [n / std**2, 1 / sb**2 + n / std**2]])
    expected = np.linalg.inv(info)
    h, b = joint.blocks["Mag_h"], joint.blocks["Mag_b"]
    np.testing.assert_allclose(joint.covariance[h, h], expected[0, 0] * np.eye(3), rtol=1e-6, atol=1e-14)
    np.testing.assert_allclose(joint.covariance[b, b], expected[1, 1] * np.eye(3), rtol=1e-6, atol=1e-14)
    np.testing.assert_allclose(joint.covariance[h, b], expected[0, 1] * np.eye(3), rtol=1e-6, atol=1e-14)
    np.testing.assert_allclose(joint.covariance[h, h], problem.get_parameter_covariance("Mag_h"), rtol=1e-9)


def test_only_the_sum_is_determined_and_the_check_says_so():
    """Without priors the information is singular along h − b: the joint covariance is computed
    regularized, and the check reports the combination; with a tight prior on b, h is determined."""
    problem = _field_problem(None, None)
    joint = problem.get_joint_parameter_covariance(["Mag_h", "Mag_b"])
    assert joint.regularized
    from roamfree.config.observability import Estimated

    # tolerance 0.05: above the 1σ of the sum (0.1/√40 ≈ 0.016), far below the free difference's
    est = [Estimated(n, [f"{n}[{a}]" for a in "xyz"], [0.05] * 3) for n in ("Mag_h", "Mag_b")]
    report = check(problem, est, Observability())
    combos = [f for f in report.findings if f.kind == "undetermined"]
    assert len(combos) == 3  # one free direction h − b per axis
    for f in combos:
        assert f.message.startswith("only a combination of") and set(f.parameters) == {"Mag_h", "Mag_b"}
        assert "singular" in f.message
    determined = check(_field_problem(None, 1e-3), est, Observability())
    assert determined.findings == [], [f.message for f in determined.findings]


def test_unconstrained_parameter_is_named():
    problem = _field_problem(0.3, 0.05)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Unused", [1.0], fixed=False)
    joint = problem.get_joint_parameter_covariance(["Mag_h", "Unused"])
    assert joint.unconstrained == ["Unused"]
    np.testing.assert_array_equal(joint.covariance[joint.blocks["Unused"], :], 0.0)
    with pytest.raises(KeyError):
        problem.get_joint_parameter_covariance(["NoSuchParameter"])


# --- residuals -----------------------------------------------------------------------------


def test_sensor_residuals_are_the_whitened_errors_at_the_estimate():
    """For a GPS on a lever arm with a full covariance, r = L⁻¹ (p + R S − z) from the estimated
    poses (computed here by hand), the Cauchy weight 1/(1 + ‖r‖²/k²), and a disabled sensor's
    edges are reported out of the cost."""
    from roamfree.quaternions import quat_to_rot

    scenario = sim.DiffDriveScenario(duration=6.0, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=1)
    enc = scenario.encoders()
    gps = scenario.gps(rate=5.0, displacement=(0.3, 0.1, 0.0), std=0.02)
    cov = np.array([[4e-4, 1e-4, 0.0], [1e-4, 3e-4, 0.0], [0.0, 0.0, 5e-4]])
    problem = rf.FusionProblem(None, t0=0.0, solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    problem.add_sensor("Odo", rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [TRUE_R], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [TRUE_L], fixed=True)
    problem.add_sensor("GPS", rf.SensorType.ABSOLUTE_POSITION)
    problem.set_sensor_displacement("GPS", [0.3, 0.1, 0.0])
    problem.set_robust_kernel("GPS", rf.RobustKernel.CAUCHY, 2.0)
    events = sorted([(t, 0, "Odo", z, enc.cov) for t, z in zip(enc.t, enc.z)]
                    + [(t, 1, "GPS", z, cov) for t, z in zip(gps.t, gps.z)], key=lambda e: e[:2])  # fmt: skip
    for t, _, name, z, c in events:
        problem.add_measurement(name, t, z, c)
    problem.estimate(20)
    res = problem.get_sensor_residuals("GPS")
    assert res.residuals.shape == (len(gps.t), 3)
    np.testing.assert_array_equal(res.t, gps.t)
    times, poses = problem.get_trajectory()
    L = np.linalg.cholesky(cov)
    for k, (t, z) in enumerate(zip(gps.t, gps.z)):
        pose = poses[np.argmin(np.abs(times - t))]
        e = pose[:3] + quat_to_rot(pose[3:7]) @ np.array([0.3, 0.1, 0.0]) - z
        np.testing.assert_allclose(res.residuals[k], np.linalg.solve(L, e), rtol=1e-7, atol=1e-9)
    s = np.sum(res.residuals**2, axis=1)
    np.testing.assert_allclose(res.weight, 1.0 / (1.0 + s / 4.0), rtol=1e-12)
    assert res.active.all() and not res.outlier.any()
    odo = problem.get_sensor_residuals("Odo")
    assert odo.residuals.shape == (len(enc.t), 6)  # two wheel speeds, four no-slip constraints
    problem.set_sensor_enabled("GPS", False)
    assert not problem.get_sensor_residuals("GPS").active.any()
