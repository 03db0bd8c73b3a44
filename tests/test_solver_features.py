"""The solve layer's features through the Python API: PCG, robust kernels, covariances.

Judged against the simulator's ground truth and against the other solvers, on the demo robot
(true r = 0.159 m, L = 0.545 m; 50 Hz encoders, 1 Hz GPS 0.3 m ahead with 2 cm noise):

* PCG reaches the minimum Levenberg-Marquardt finds (r, L, trajectory, cost) — on the 20 s
  demo run, since block-Jacobi CG needs about as many iterations per step as the run has poses
  (a pose chain is the hard case for it; see bench/RESULTS.md);
* a GPS with gross outliers (10 % of fixes 5 m off) biases least squares far beyond the demo's
  tolerances (r 1 mm, L 5 mm, position RMSE 2 cm); Huber or Cauchy on the GPS bring the estimate
  back within them, whether the kernel is set before or after the readings;
* the reported standard deviation of r and L explains the actual error over several seeds
  (|error| < 4σ each, and the sum of squared normalized errors within the χ² 99.9 % bound),
  and σ is of a plausible size (well below the tolerances every seed meets);
  pose covariances are 6×6, symmetric positive definite, zero at the fixed x0;
* bad inputs raise an error that names the culprit and change nothing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import roamfree as rf
from conftest import (
    GPS,
    GPS_LEVER_ARM,
    GPS_RATE,
    GPS_STD,
    MASTER,
    TRUE_L,
    TRUE_R,
    assert_same_state,
    encoder_gps_events,
    feed,
    new_encoder_gps_problem,
    position_rmse,
    snapshot,
    time_ordered,
)
from roamfree import sim

R_TOLERANCE = 1e-3  # m, as for the diff-drive calibration
L_TOLERANCE = 5e-3  # m
RMSE_BOUND = 0.02  # m


def _demo(seed: int, duration: float = 60.0) -> sim.DiffDriveScenario:
    return sim.DiffDriveScenario(duration=duration, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=seed)


def _errors(problem, scenario):
    return (
        problem.get_parameter("Odo_r")[0] - TRUE_R,
        problem.get_parameter("Odo_L")[0] - TRUE_L,
        position_rmse(problem, scenario),
    )


# --- PCG -----------------------------------------------------------------------------------


def test_pcg_reaches_the_levenberg_marquardt_minimum_of_the_demo(short_scenario):
    events = encoder_gps_events(short_scenario)
    solved = {}
    for method in (rf.SolverMethod.LEVENBERG_MARQUARDT, rf.SolverMethod.PCG):
        problem = new_encoder_gps_problem(solver=method)
        feed(problem, events)
        problem.estimate(iterations=50)
        solved[method] = problem
    lm, pcg = solved[rf.SolverMethod.LEVENBERG_MARQUARDT], solved[rf.SolverMethod.PCG]
    s = pcg.stats
    assert s.method == "PCG" and s.termination in {"cost_converged", "step_converged"}, s
    assert s.cg_iterations > s.iterations > 0, s
    assert lm.stats.cg_iterations == 0
    for name in ("Odo_r", "Odo_L"):
        np.testing.assert_allclose(pcg.get_parameter(name), lm.get_parameter(name), rtol=0, atol=1e-8, err_msg=name)
    _, x_pcg = pcg.get_trajectory()
    _, x_lm = lm.get_trajectory()
    assert np.max(np.abs(x_pcg[:, :3] - x_lm[:, :3])) < 1e-6
    assert s.final_cost == pytest.approx(lm.stats.final_cost, rel=1e-9)
    r_err, L_err, rmse = _errors(pcg, short_scenario)
    assert abs(r_err) < R_TOLERANCE and abs(L_err) < L_TOLERANCE and rmse < RMSE_BOUND


def test_pcg_iteration_cap_and_tolerance_are_options(short_scenario):
    events = encoder_gps_events(short_scenario)
    problem = new_encoder_gps_problem(solver=rf.SolverMethod.PCG)
    feed(problem, events)
    problem.set_pcg_options(relative_tolerance=1e-4, max_iterations=5)
    problem.estimate(iterations=3)
    s = problem.stats
    assert s.cg_iterations <= 3 * 5, s
    assert s.final_cost < s.initial_cost  # a truncated CG step still descends


# --- robust kernels --------------------------------------------------------------------------


def _gps_with_outliers(scenario, fraction=0.1, offset=5.0, seed=0):
    """The demo's GPS with `fraction` of the fixes moved `offset` metres horizontally."""
    gps = scenario.gps(rate=GPS_RATE, displacement=GPS_LEVER_ARM, std=GPS_STD)
    z = gps.z.copy()
    rng = np.random.default_rng([seed, 4])
    bad = rng.choice(len(z), size=int(round(fraction * len(z))), replace=False)
    heading = rng.uniform(0.0, 2.0 * np.pi, size=len(bad))
    z[bad, 0] += offset * np.cos(heading)
    z[bad, 1] += offset * np.sin(heading)
    return sim.Readings(gps.t, z, gps.cov, None, gps.name)


def _outlier_events(scenario, seed):
    return time_ordered([(MASTER, scenario.encoders()), (GPS, _gps_with_outliers(scenario, seed=seed))])


def _solve(events, kernel=None, k=1.345, kernel_after_readings=False):
    problem = new_encoder_gps_problem()
    if not kernel_after_readings:
        problem.set_robust_kernel(GPS, kernel, k=k)
    feed(problem, events)
    if kernel_after_readings:
        problem.set_robust_kernel(GPS, kernel, k=k)
    problem.estimate(iterations=100)
    return problem


@pytest.fixture(scope="module", params=[0, 1])
def outlier_run(request):
    scenario = _demo(request.param)
    return scenario, _outlier_events(scenario, request.param)


def test_gross_gps_outliers_bias_least_squares(outlier_run):
    scenario, events = outlier_run
    r_err, L_err, rmse = _errors(_solve(events), scenario)
    assert rmse > 5 * RMSE_BOUND, f"RMSE {rmse:.3f} m"
    assert abs(r_err) > R_TOLERANCE or abs(L_err) > L_TOLERANCE, (r_err, L_err)


@pytest.mark.parametrize("kernel,k", [(rf.RobustKernel.HUBER, 1.345), (rf.RobustKernel.CAUCHY, 2.385), ("HUBER", 2.8)])
def test_a_robust_kernel_on_the_gps_recovers_the_demo_tolerances(outlier_run, kernel, k):
    scenario, events = outlier_run
    problem = _solve(events, kernel, k)
    r_err, L_err, rmse = _errors(problem, scenario)
    assert abs(r_err) < R_TOLERANCE, f"r error {r_err * 1e3:.3f} mm"
    assert abs(L_err) < L_TOLERANCE, f"L error {L_err * 1e3:.3f} mm"
    assert rmse < RMSE_BOUND, f"RMSE {rmse:.4f} m"
    assert problem.get_robust_kernel(GPS) == (rf.RobustKernel(kernel), k)
    assert problem.get_robust_kernel(MASTER) == (None, None)


def test_a_kernel_set_after_the_readings_reaches_the_attached_edges(outlier_run):
    scenario, events = outlier_run
    before = _solve(events, "CAUCHY", 2.385)
    after = _solve(events, "CAUCHY", 2.385, kernel_after_readings=True)
    np.testing.assert_array_equal(after.get_trajectory()[1], before.get_trajectory()[1])
    assert after.stats.final_cost == before.stats.final_cost
    # and None takes it away again: least squares, biased
    after.set_robust_kernel(GPS, None)
    after.estimate(iterations=100)
    assert position_rmse(after, scenario) > 5 * RMSE_BOUND
    assert after.get_robust_kernel(GPS) == (None, None)


# --- covariances -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def calibrated_runs():
    runs = []
    for seed in range(5):
        scenario = _demo(seed)
        problem = new_encoder_gps_problem()
        feed(problem, encoder_gps_events(scenario))
        problem.estimate(iterations=50)
        runs.append((scenario, problem))
    return runs


def test_parameter_covariance_explains_the_calibration_error(calibrated_runs):
    normalized = {"Odo_r": [], "Odo_L": []}
    for _scenario, problem in calibrated_runs:
        for name, truth, tolerance in (("Odo_r", TRUE_R, R_TOLERANCE), ("Odo_L", TRUE_L, L_TOLERANCE)):
            cov = problem.get_parameter_covariance(name)
            assert cov.shape == (1, 1)
            sigma = math.sqrt(cov[0, 0])
            # every seed meets the tolerance, so σ must be well below it, and not absurdly small
            assert tolerance / 1000 < sigma < tolerance / 2, f"{name}: σ = {sigma}"
            error = problem.get_parameter(name)[0] - truth
            assert abs(error) < 4 * sigma, f"{name}: error {error:.2e} vs σ {sigma:.2e}"
            normalized[name].append(error / sigma)
    # Σ (error/σ)² over 5 seeds is χ²(5) if σ is right: below 20.5 with probability 99.9 %
    # (over 16 other seeds the sample spread was 0.248 mm for r and 0.91 mm for L against
    # reported σ of 0.236 mm and 1.00 mm)
    for name, z in normalized.items():
        assert np.sum(np.square(z)) < 20.5, (name, z)


def test_pose_covariance_is_a_6x6_spd_matrix_of_plausible_size(calibrated_runs):
    scenario, problem = calibrated_runs[0]
    times, _ = problem.get_trajectory()
    cov = problem.get_pose_covariance(30.004)
    assert cov.shape == (6, 6)
    np.testing.assert_array_equal(cov, cov.T)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    position_sigma = np.sqrt(np.diag(cov)[:3])
    # fused: better than one GPS fix (2 cm per axis), worse than a micrometre
    assert np.all(position_sigma < GPS_STD) and np.all(position_sigma > 1e-6), position_sigma
    # the nearest node's covariance: t = 30.004 lies between the nodes at 30.00 and 30.02
    np.testing.assert_array_equal(cov, problem.get_pose_covariance(30.0))
    # x0 is held fixed: no uncertainty
    np.testing.assert_array_equal(problem.get_pose_covariance(0.0), np.zeros((6, 6)))
    np.testing.assert_array_equal(problem.get_pose_covariance(times[0] - 5.0), np.zeros((6, 6)))
    # a fixed parameter (the GPS lever arm) has zero covariance
    np.testing.assert_array_equal(problem.get_parameter_covariance("GPS_displacement"), np.zeros((3, 3)))


# --- bad inputs ------------------------------------------------------------------------------


@pytest.fixture
def fed_problem(short_scenario):
    problem = new_encoder_gps_problem()
    feed(problem, encoder_gps_events(short_scenario))
    problem.set_robust_kernel(GPS, rf.RobustKernel.HUBER, k=2.0)
    problem.estimate(iterations=3)
    return problem


@pytest.mark.parametrize(
    "call,error,culprit",
    [
        (lambda p: p.set_robust_kernel(GPS, "TUKEY"), ValueError, "TUKEY"),
        (lambda p: p.set_robust_kernel(GPS, "huber"), ValueError, "huber"),
        (lambda p: p.set_robust_kernel(GPS, rf.RobustKernel.HUBER, k=0.0), ValueError, "k"),
        (lambda p: p.set_robust_kernel(GPS, rf.RobustKernel.CAUCHY, k=-1.0), ValueError, "-1"),
        (lambda p: p.set_robust_kernel(GPS, rf.RobustKernel.CAUCHY, k=float("nan")), ValueError, "nan"),
        (lambda p: p.set_robust_kernel(GPS, rf.RobustKernel.CAUCHY, k=float("inf")), ValueError, "inf"),
        (lambda p: p.set_robust_kernel(GPS, rf.RobustKernel.CAUCHY, k="2"), ValueError, "'2'"),
        (lambda p: p.set_robust_kernel("Lidar", rf.RobustKernel.HUBER), KeyError, "Lidar"),
        (lambda p: p.get_parameter_covariance("Odo_radius"), KeyError, "Odo_radius"),
        (lambda p: p.get_pose_covariance(float("nan")), ValueError, "nan"),
        (lambda p: p.get_pose_covariance(float("inf")), ValueError, "inf"),
        (lambda p: p.get_pose_covariance("soon"), ValueError, "soon"),
        (lambda p: p.set_pcg_options(relative_tolerance=0.0), ValueError, "relative_tolerance"),
        (lambda p: p.set_pcg_options(max_iterations=0), ValueError, "max_iterations"),
        (lambda p: p.set_solver("CONJUGATE"), ValueError, "CONJUGATE"),
    ],
)
def test_bad_inputs_name_the_culprit_and_change_nothing(fed_problem, call, error, culprit):
    before = snapshot(fed_problem)
    kernels = {s: fed_problem.get_robust_kernel(s) for s in fed_problem.sensors}
    with pytest.raises(error) as info:
        call(fed_problem)
    assert culprit.lower() in str(info.value).lower(), str(info.value)
    assert_same_state(before, snapshot(fed_problem))
    assert {s: fed_problem.get_robust_kernel(s) for s in fed_problem.sensors} == kernels


def test_an_undetermined_or_time_varying_parameter_has_no_covariance(fed_problem):
    fed_problem.add_parameter(rf.ParameterType.EUCLIDEAN_2D, "Unused_bias", [0.0, 0.0])
    with pytest.raises(rf.SolverError, match="Unused_bias.*no reading constrains it"):
        fed_problem.get_parameter_covariance("Unused_bias")
    fed_problem.add_parameter(
        rf.ParameterType.EUCLIDEAN_1D, "Drift", [0.0], time=rf.TimeDependency.LINEAR_INTERPOLATION, spacing=1.0
    )
    with pytest.raises(NotImplementedError, match="'Drift'"):
        fed_problem.get_parameter_covariance("Drift")


def test_gauss_newton_names_the_parameter_the_readings_leave_undetermined():
    # standing still, the wheel radius changes no error: its column of J is zero, and the
    # Cholesky factorization of JᵀJ breaks down there
    RF = rf.FusionProblem(t0=0.0, solver=rf.SolverMethod.GAUSS_NEWTON)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.1], fixed=False)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.5], fixed=True)
    for k in range(1, 6):
        RF.add_measurement("Odo", 0.1 * k, [0.0, 0.0], np.eye(2) * 1e-4)
    with pytest.raises(rf.SolverError, match="parameter 'Odo_r' is not determined by the readings"):
        RF.estimate(iterations=5)
    assert RF.get_parameter("Odo_r")[0] == 0.1
