"""The diff-drive + GPS calibration end to end: calibrating a differential-drive robot.

The simulated robot has the paper's true wheel radius r = 0.159 m and baseline L = 0.545 m
(Table 2) and drives two eights in 60 s; it has 50 Hz wheel encoders (sim default noise,
0.05 rad/s per wheel) and a 1 Hz GPS 0.3 m ahead of its centre with 2 cm noise. Starting from
the paper's guesses r = 0.150 m, L = 0.500 m, Levenberg-Marquardt must recover r within 1 mm
and L within 5 mm and a trajectory close to the truth, for several noise
seeds; Gauss-Newton from the same start must reach the same minimum. Everything is judged
against the simulator's ground truth.

Position RMSE bound: the fused trajectory must be better than the GPS alone. A single fix has
2 cm noise per axis (3.5 cm in 3-D), so we ask for < 2 cm: better than one axis of one fix.
(The encoders carry the position between fixes; the errors seen are about 1 cm.)
"""

from __future__ import annotations

import numpy as np
import pytest
import roamfree as rf
from conftest import (
    GUESS_L,
    GUESS_R,
    TRUE_L,
    TRUE_R,
    encoder_gps_events,
    feed,
    new_encoder_gps_problem,
    position_rmse,
)
from roamfree import sim

ITERATIONS = 50
R_TOLERANCE = 1e-3  # m
L_TOLERANCE = 5e-3  # m
RMSE_BOUND = 0.02  # m, see the module docstring
#: how much worse than the calibrated fit the fit at the true r, L may be: a few mm, since
#: the calibrated values differ from the true ones by well under a millimetre in r
TRUE_PARAMETERS_MARGIN = 2e-3


def _scenario(seed):
    return sim.DiffDriveScenario(duration=60.0, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=seed)


def _calibrate(scenario, solver, r=GUESS_R, L=GUESS_L, fixed=False):
    problem = new_encoder_gps_problem(r=r, L=L, fixed=fixed, solver=solver)
    results = feed(problem, encoder_gps_events(scenario))
    assert all(result == rf.MeasurementStatus.ATTACHED for result in results)
    problem.estimate(iterations=ITERATIONS)
    return problem


@pytest.fixture(scope="module")
def lm_seed0():
    scenario = _scenario(0)
    return scenario, _calibrate(scenario, rf.SolverMethod.LEVENBERG_MARQUARDT)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_levenberg_marquardt_recovers_wheel_radius_and_baseline(seed, lm_seed0):
    scenario = _scenario(seed)
    problem = lm_seed0[1] if seed == 0 else _calibrate(scenario, rf.SolverMethod.LEVENBERG_MARQUARDT)
    r, L = problem.get_parameter("Odo_r")[0], problem.get_parameter("Odo_L")[0]
    assert abs(r - TRUE_R) < R_TOLERANCE, f"r = {r:.5f} m, true {TRUE_R}"
    assert abs(L - TRUE_L) < L_TOLERANCE, f"L = {L:.5f} m, true {TRUE_L}"
    rmse = position_rmse(problem, scenario)
    assert rmse < RMSE_BOUND, f"position RMSE {rmse:.4f} m"
    stats = problem.stats
    assert stats.termination in {"cost_converged", "step_converged"}, stats
    assert stats.iterations < ITERATIONS
    assert stats.final_cost < stats.initial_cost


@pytest.mark.parametrize("method", [rf.SolverMethod.GAUSS_NEWTON, rf.SolverMethod.DOGLEG])
def test_the_other_methods_from_the_same_start_reach_the_same_minimum(lm_seed0, method):
    scenario, lm = lm_seed0
    other = _calibrate(scenario, method)
    assert other.stats.method == method.value
    assert other.stats.termination in {"cost_converged", "step_converged"}, other.stats
    r, L = other.get_parameter("Odo_r")[0], other.get_parameter("Odo_L")[0]
    assert abs(r - TRUE_R) < R_TOLERANCE and abs(L - TRUE_L) < L_TOLERANCE
    assert position_rmse(other, scenario) < RMSE_BOUND
    # one minimum: both methods stop on it (to their stopping tolerance)
    np.testing.assert_allclose([r, L], [lm.get_parameter("Odo_r")[0], lm.get_parameter("Odo_L")[0]], atol=1e-6)
    assert other.stats.final_cost == pytest.approx(lm.stats.final_cost, rel=1e-6)


def test_true_parameters_held_fixed_fit_no_worse_than_calibrated_ones(lm_seed0):
    scenario, calibrated = lm_seed0
    at_truth = _calibrate(scenario, rf.SolverMethod.LEVENBERG_MARQUARDT, r=TRUE_R, L=TRUE_L, fixed=True)
    np.testing.assert_array_equal(at_truth.get_parameter("Odo_r"), [TRUE_R])
    np.testing.assert_array_equal(at_truth.get_parameter("Odo_L"), [TRUE_L])
    assert position_rmse(at_truth, scenario) <= position_rmse(calibrated, scenario) + TRUE_PARAMETERS_MARGIN
    # the calibrated fit explains the readings at least as well as the truth (it is the minimum)
    assert calibrated.stats.final_cost <= at_truth.stats.final_cost * (1 + 1e-9)


def test_calibration_matters_wrong_parameters_held_fixed_fit_much_worse(lm_seed0):
    """Guards the RMSE bound against being trivially met: with r, L held at the guesses
    (6 % and 8 % off) the GPS cannot make up for the biased odometry."""
    scenario, calibrated = lm_seed0
    uncalibrated = _calibrate(scenario, rf.SolverMethod.LEVENBERG_MARQUARDT, fixed=True)
    assert position_rmse(uncalibrated, scenario) > 3 * RMSE_BOUND
    assert position_rmse(uncalibrated, scenario) > 5 * position_rmse(calibrated, scenario)
