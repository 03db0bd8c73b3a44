"""Regression tests for the defects a demanding user found (crashes, hangs, corrupted problems,
silent divergence, NaN outputs, silently coerced input), one test or group per defect.

Each test fails on the code the defects were found on (commit 05914a2, before the solver round
and this hardening) and passes now. Fork safety has its own module (``test_fork.py``), the random
call sequences theirs (``test_fuzz_api.py``), and a panicking sensor model inside a reading's
call is driven from Rust (``crates/roamfree-core/tests/fuzz_atomicity.rs``), since no built-in
model panics any more.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import roamfree as rf
from conftest import (
    GPS,
    MASTER,
    TRUE_L,
    TRUE_R,
    assert_same_state,
    encoder_gps_events,
    feed,
    new_encoder_gps_problem,
    snapshot,
)
from roamfree import sim

E1, E3, QUAT = rf.ParameterType.EUCLIDEAN_1D, rf.ParameterType.EUCLIDEAN_3D, rf.ParameterType.QUATERNION
LB, LI = rf.TimeDependency.LIMITED_BANDWIDTH, rf.TimeDependency.LINEAR_INTERPOLATION
ODO_COV = np.eye(2) * 0.05**2
GPS_COV = np.eye(3) * 0.02**2


def _odometry_problem(**kwargs) -> rf.FusionProblem:
    """Encoders as master (r, L fixed at the truth) and a GPS, no readings."""
    problem = rf.FusionProblem(solver=rf.SolverMethod.LEVENBERG_MARQUARDT, **kwargs)
    problem.add_sensor(MASTER, type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(E1, f"{MASTER}_r", [TRUE_R], fixed=True)
    problem.add_parameter(E1, f"{MASTER}_L", [TRUE_L], fixed=True)
    problem.add_sensor(GPS, type=rf.SensorType.ABSOLUTE_POSITION)
    return problem


def _drive(problem, t_from, t_to, rate=50.0):
    """Master readings of straight driving at 1 rad/s per wheel from t_from (exclusive) to t_to."""
    results = []
    n = int(round((t_to - t_from) * rate))
    for k in range(1, n + 1):
        results.append(problem.add_measurement(MASTER, t_from + k / rate, [1.0, 1.0], ODO_COV))
    return results


def _assert_usable(problem):
    """The problem takes the next master reading and solves."""
    t_newest = problem.get_newest_pose()[0]
    assert problem.add_measurement(MASTER, t_newest + 0.02, [1.0, 1.0], ODO_COV) == rf.MeasurementStatus.ATTACHED
    pose = problem.estimate(iterations=5)
    assert np.all(np.isfinite(pose))


def _total(counts):
    return counts["attached"] + counts["waiting"] + counts["rejected"]


# ---------------------------------------------------------------------------
# Aborts: a huge Lanczos kernel size allocated 32 GB; 2**62, 2**63 panicked
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("a", [10**9, 10**5, 2**62, 2**63, 2**64, 17, 0, -1])
def test_a_lanczos_size_out_of_range_is_refused_with_the_range(a):
    problem = _odometry_problem()
    _drive(problem, 0.0, 1.0)
    before = snapshot(problem)
    with pytest.raises(ValueError) as raised:
        problem.add_parameter(E3, "Gyro_bias", [0, 0, 0], time=LB, bandwidth=1.0, a=a)
    message = str(raised.value)
    assert "Gyro_bias" in message and "Lanczos" in message and "from 1 to 16" in message, message
    assert_same_state(before, snapshot(problem))
    _assert_usable(problem)


@pytest.mark.parametrize("a", [2.5, 3.0, True, "3", None])
def test_a_lanczos_size_that_is_not_an_integer_is_refused_not_truncated(a):
    problem = _odometry_problem()
    with pytest.raises(ValueError, match=r"Gyro_bias.*Lanczos kernel size a must be an integer"):
        problem.add_parameter(E3, "Gyro_bias", [0, 0, 0], time=LB, bandwidth=1.0, a=a)
    assert "Gyro_bias" not in problem.parameters


@pytest.mark.parametrize("a", [2**64, -1, 1 + 2j, "3"])
def test_a_bad_lanczos_size_is_refused_with_linear_interpolation_too(a):
    """Found by make fuzz: LINEAR_INTERPOLATION does not use a, but passed it on unchecked, and
    2**64 or a complex number raised OverflowError or TypeError from the conversion."""
    problem = _odometry_problem()
    with pytest.raises(ValueError, match=r"Gyro_bias.*Lanczos kernel size a must be an integer from 1 to 16"):
        problem.add_parameter(E3, "Gyro_bias", [0, 0, 0], time=LI, spacing=1.0, a=a)
    assert "Gyro_bias" not in problem.parameters


@pytest.mark.parametrize(
    "time, kwargs, field, limits",
    [
        (LB, {"bandwidth": 1e-300}, "bandwidth", "between 1e-6 and 5e3"),
        (LB, {"bandwidth": 0.0}, "bandwidth", "between 1e-6 and 5e3"),
        (LB, {"bandwidth": 1e9}, "bandwidth", "between 1e-6 and 5e3"),
        (LB, {"bandwidth": math.nan}, "bandwidth", "between 1e-6 and 5e3"),
        (LB, {"bandwidth": math.inf}, "bandwidth", "between 1e-6 and 5e3"),
        (LI, {"spacing": 1e-300}, "spacing", "between 1e-4 and 1e6"),
        (LI, {"spacing": 1e300}, "spacing", "between 1e-4 and 1e6"),
        (LI, {"spacing": -1.0}, "spacing", "between 1e-4 and 1e6"),
    ],
)
def test_a_bandwidth_or_spacing_out_of_range_is_refused_with_the_range(time, kwargs, field, limits):
    problem = _odometry_problem()
    with pytest.raises(ValueError) as raised:
        problem.add_parameter(E3, "Gyro_bias", [0, 0, 0], time=time, **kwargs)
    message = str(raised.value)
    assert "Gyro_bias" in message and field in message and limits in message, message
    # a short message: 1e-300 is not printed as three hundred zeros
    assert len(message) < 200, message


# ---------------------------------------------------------------------------
# Panics and corruption: share_parameter and time-varying placements of the wrong domain
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "ptype, value, target",
    [
        (E1, [0.3], "GPS_displacement"),
        (QUAT, [1, 0, 0, 0], "GPS_displacement"),
        (E3, [0.1, 0, 0], "GPS_misalignment"),
        (E1, [0.3], "GPS_misalignment"),
    ],
)
def test_sharing_a_parameter_of_the_wrong_domain_into_a_placement_is_refused(ptype, value, target):
    problem = _odometry_problem()
    _drive(problem, 0.0, 1.0)
    problem.add_parameter(ptype, "other", value, fixed=True)
    before = snapshot(problem)
    with pytest.raises(ValueError) as raised:
        problem.share_parameter("other", target)
    assert target in str(raised.value), str(raised.value)
    assert_same_state(before, snapshot(problem))
    # the placement kept its domain: a GPS reading attaches and the problem solves
    assert problem.add_measurement(GPS, 1.0, [1.0 * TRUE_R, 0.0, 0.0], GPS_COV) == rf.MeasurementStatus.ATTACHED
    _assert_usable(problem)
    assert problem.get_counts(GPS) == {"attached": 1, "waiting": 0, "rejected": 0, "rejected_reasons": {}}


@pytest.mark.parametrize(
    "ptype, value, target",
    [(E3, [0, 0, 0], "GPS_misalignment"), (QUAT, [1, 0, 0, 0], "GPS_displacement"), (E1, [0.0], "GPS_displacement")],
)
@pytest.mark.parametrize("time, kwargs", [(LB, {"bandwidth": 1.0}), (LI, {"spacing": 1.0})])
def test_a_time_varying_placement_of_the_wrong_domain_is_refused(ptype, value, target, time, kwargs):
    problem = _odometry_problem()
    _drive(problem, 0.0, 1.0)
    before = snapshot(problem)
    with pytest.raises(ValueError, match=target):
        problem.add_parameter(ptype, target, value, fixed=False, time=time, **kwargs)
    assert_same_state(before, snapshot(problem))
    assert not problem.is_time_varying(target)
    assert problem.add_measurement(GPS, 1.0, [1.0 * TRUE_R, 0.0, 0.0], GPS_COV) == rf.MeasurementStatus.ATTACHED
    _assert_usable(problem)


def test_a_time_varying_placement_of_the_right_domain_is_accepted_and_keeps_it():
    problem = _odometry_problem()
    problem.add_parameter(QUAT, "GPS_misalignment", [1, 0, 0, 0], fixed=True, time=LB, bandwidth=1.0)
    problem.add_parameter(E3, "GPS_displacement", [0.3, 0, 0], fixed=True, time=LI, spacing=1.0)
    _drive(problem, 0.0, 2.0)
    assert problem.add_measurement(GPS, 1.0, [TRUE_R + 0.3, 0.0, 0.0], GPS_COV) == rf.MeasurementStatus.ATTACHED
    np.testing.assert_allclose(problem.get_parameter("GPS_misalignment", t=1.0), [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(problem.get_parameter("GPS_displacement", t=1.0), [0.3, 0, 0], atol=1e-12)


# ---------------------------------------------------------------------------
# The parameters property raised as soon as a time-varying parameter existed
# ---------------------------------------------------------------------------


def test_parameters_property_gives_time_varying_parameters_at_the_newest_pose():
    problem = _odometry_problem()
    problem.add_parameter(E3, "GPS_displacement", [0.3, 0.0, 0.0], fixed=True, time=LI, spacing=0.5)
    _drive(problem, 0.0, 1.0)
    problem.add_measurement(GPS, 1.0, [TRUE_R + 0.3, 0.0, 0.0], GPS_COV)
    values = problem.parameters
    assert set(values) >= {"GPS_displacement", "Odo_r", "Odo_L", "GPS_misalignment"}
    np.testing.assert_allclose(values["GPS_displacement"], [0.3, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(values["Odo_r"], [TRUE_R], atol=0)


# ---------------------------------------------------------------------------
# One bad timestamp killed a filter; readings of a sensor whose clock is ahead waited forever
# ---------------------------------------------------------------------------


def test_a_master_reading_far_ahead_is_rejected_and_the_filter_goes_on():
    problem = _odometry_problem(fixed_lag_length=1.0, keep_history=False)
    _drive(problem, 0.0, 0.5)
    problem.estimate(iterations=5)
    result = problem.add_measurement(MASTER, 1e12, [1.0, 1.0], ODO_COV)
    assert result == rf.MeasurementStatus.REJECTED and result.reason == rf.RejectReason.TOO_FAR_AHEAD
    assert problem.get_newest_pose()[0] == pytest.approx(0.5)
    later = _drive(problem, 0.5, 3.0)
    assert all(r == rf.MeasurementStatus.ATTACHED for r in later), {r.reason for r in later}
    problem.estimate(iterations=5)
    assert problem.window_start == pytest.approx(2.0)


@pytest.mark.parametrize("gap", [None, 10.0])
def test_the_readings_of_a_sensor_whose_clock_is_ahead_stay_bounded_in_a_fixed_lag_filter(gap):
    """A GPS whose clock is 1000 s ahead: its readings must not pile up in the queue; one whose
    clock is 2 s ahead waits and is attached once the master catches up. With the default
    maximum time gap (a minute for this 1 s window) and a chosen one."""
    kwargs = {} if gap is None else {"max_time_gap": gap}
    problem = _odometry_problem(fixed_lag_length=1.0, keep_history=False, **kwargs)
    t, waiting_max = 0.0, 0
    for _ in range(60):
        _drive(problem, t, t + 1.0)
        t += 1.0
        for k in range(10):  # 10 Hz
            problem.add_measurement(GPS, t + 1000.0 + k / 10, [t * TRUE_R, 0.0, 0.0], GPS_COV)
            problem.add_measurement(GPS, t + 2.0 + k / 10, [(t + 2.0) * TRUE_R, 0.0, 0.0], GPS_COV)
        problem.estimate(iterations=3)
        waiting_max = max(waiting_max, problem.get_counts(GPS)["waiting"])
    # the readings 2 s ahead wait at most ~3 s of the 10 Hz GPS, never those 1000 s ahead
    assert waiting_max <= 40, waiting_max
    counts = problem.get_counts(GPS)
    assert counts["rejected_reasons"].get(rf.RejectReason.TOO_FAR_AHEAD) == 600
    assert counts["attached"] >= 600 - 40
    assert _total(counts) == 1200


# ---------------------------------------------------------------------------
# NaN returned: predict(1e300), a set-point of 1e300
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["KINEMATIC", "CONSTANT_ACCELERATION"])
def test_predict_further_ahead_than_the_time_gap_is_refused(method):
    problem = _odometry_problem()  # batch: readings more than 60 s ahead are rejected
    _drive(problem, 0.0, 1.0)
    problem.estimate(iterations=5)
    with pytest.raises(ValueError, match=r"predict: t=1e300 .*maximum time gap \(60 s\)"):
        problem.predict(1e300, method=method)
    assert np.all(np.isfinite(problem.predict(30.0, method=method)))


@pytest.mark.parametrize("method", ["KINEMATIC", "CONSTANT_ACCELERATION"])
@pytest.mark.parametrize("wheels", [[1.0, 1.0], [1.0, 1.3], [-3.0, 40.0]])
@pytest.mark.parametrize("t", [1e300, 1e200, 1e20, math.ldexp(1.0, 1000)])
def test_predict_far_ahead_without_a_time_gap_is_finite_or_refused(method, wheels, t):
    problem = _odometry_problem(max_time_gap=math.inf)
    for k in range(1, 11):
        problem.add_measurement(MASTER, k * 0.02, wheels, ODO_COV)
    problem.estimate(iterations=5)
    try:
        x = problem.predict(t, method=method)
    except ValueError as refusal:
        assert "predict" in str(refusal) and "not finite" in str(refusal)
    else:
        assert np.all(np.isfinite(x)), x


def test_predict_from_a_huge_set_point_raises_instead_of_returning_nan():
    problem = _odometry_problem()
    _drive(problem, 0.0, 1.0)
    assert problem.add_control(MASTER, 1.0, [1e308, 1e308])  # finite, so accepted
    with pytest.raises(ValueError, match=r"predict.*not finite"):
        problem.predict(30.0)
    # a sane set-point afterwards predicts again: 1 rad/s per wheel is r m/s straight ahead
    problem.add_control(MASTER, 1.0, [1.0, 1.0])
    x_newest = problem.get_newest_pose()[1]
    np.testing.assert_allclose(problem.predict(2.0)[:3], x_newest[:3] + [TRUE_R, 0.0, 0.0], atol=1e-9)


# ---------------------------------------------------------------------------
# Silently coerced input, and errors that did not say what was wrong
# ---------------------------------------------------------------------------


BAD_ARGUMENTS = [
    (lambda p: p.add_measurement(GPS, "1.0", [0.1, 0, 0], GPS_COV), ["GPS", "timestamp", "'1.0'"]),
    (lambda p: p.add_measurement(GPS, True, [0.1, 0, 0], GPS_COV), ["GPS", "timestamp", "True"]),
    (lambda p: p.add_measurement(GPS, 1.0, ["0.1", "0", "0"], GPS_COV), ["GPS", r"\bz\b", "'0.1'"]),
    (lambda p: p.add_measurement(GPS, 1.0, [True, 0.0, 0.0], GPS_COV), ["GPS", r"\bz\b", "True"]),
    (lambda p: p.add_measurement(GPS, 1.0, np.array(["1", "2", "3"]), GPS_COV), ["GPS", r"\bz\b", "strings"]),
    (lambda p: p.add_measurement(GPS, 1.0, [0.1, 0, 0], ["4e-4"] * 3), ["GPS", "cov"]),
    (lambda p: p.add_measurement(GPS, 2**1100, [0.1, 0, 0], GPS_COV), ["GPS", "timestamp", "float"]),
    (lambda p: p.add_measurement(MASTER, 1.0, [[1.0, True], [0, 1]][0], ODO_COV), ["Odo", r"\bz\b"]),
    (lambda p: p.estimate(iterations=2**70), ["iterations", "from 1 to"]),
    (lambda p: p.estimate(iterations=2.0), ["iterations", "integer"]),
    (lambda p: p.estimate(iterations=True), ["iterations", "integer"]),
    (lambda p: p.set_tolerances(math.nan), ["function_tolerance"]),
    (lambda p: p.set_tolerances("1e-3"), ["function_tolerance", "number"]),
    (lambda p: p.set_tolerances(1e-6, -1.0), ["step_tolerance"]),
    (lambda p: p.set_pcg_options(1e-8, -1), ["PCG max_iterations", "from 1"]),
    (lambda p: p.set_pcg_options(1e-8, 2**70), ["PCG max_iterations"]),
    (lambda p: p.set_pcg_options("1e-8"), ["relative_tolerance", "number"]),
    (lambda p: p.set_sensor_misalignment(GPS, [math.inf, 0, 0]), ["GPS misalignment", "finite"]),
    (lambda p: p.set_sensor_misalignment(GPS, ["0", "0", "90"]), ["GPS misalignment"]),
    (lambda p: p.set_gate(GPS, "3"), ["GPS", "gate", "number"]),
    (lambda p: p.set_gate(GPS, True), ["GPS", "gate", "number"]),
    (lambda p: p.set_consensus(GPS, "25"), ["GPS", "consensus", "number"]),
    (lambda p: p.set_robust_kernel(GPS, "HUBER", k="2"), ["GPS", "kernel scale k"]),
    (lambda p: p.get_parameter("Odo_r", t="1"), ["Odo_r", "time t"]),
    (lambda p: p.add_pose_prior(2**1100, [0, 0, 0, 1, 0, 0, 0], [1.0] * 6), ["pose prior", "time t"]),
    (lambda p: p.add_pose_prior("0", [0, 0, 0, 1, 0, 0, 0], [1.0] * 6), ["pose prior", "time t"]),
    (lambda p: p.add_control(MASTER, "1.5", [1.0, 1.0]), ["Odo", "timestamp"]),
    (lambda p: p.predict("2.0"), ["predict", "timestamp"]),
    (lambda p: p.get_pose_covariance("1"), ["pose covariance", "time"]),
    (lambda p: p.set_sensor_enabled(GPS, "no"), ["GPS", "enabled", "True or False"]),
    (lambda p: p.set_parameter_fixed("Odo_r", 0), ["Odo_r", "fixed", "True or False"]),
    (lambda p: p.set_sensor_displacement(GPS, [0.1, 0, 0], fixed="yes"), ["GPS displacement", "fixed"]),
    (lambda p: p.add_parameter(E1, "Odo_x", [1.0], fixed=1), ["Odo_x", "fixed"]),
    (lambda p: p.add_parameter(E1, "Odo_x", ["1.0"]), ["Odo_x", "'1.0'"]),
    (lambda p: p.add_parameter(E1, 5, [1.0]), ["parameter name", "string"]),
    (lambda p: p.add_sensor(7, type=rf.SensorType.ABSOLUTE_POSITION), ["sensor name", "string"]),
    (lambda p: p.add_sensor("Mag", type=rf.SensorType.VECTOR_FIELD, master="no"), ["Mag", "master"]),
    (
        lambda p: p.add_parameter(E3, "Gyro_bias", [0, 0, 0], time=LB, bandwidth="1"),
        ["Gyro_bias", "bandwidth", "number"],
    ),
    (
        lambda p: p.add_parameter(E3, "Gyro_bias", [0, 0, 0], time=LI, spacing=True),
        ["Gyro_bias", "spacing", "number"],
    ),
    (
        lambda p: p.add_parameter(
            E3,
            "Gyro_bias",
            [0, 0, 0],
            time=LB,
            bandwidth=1.0,
            process=rf.ProcessModel.GAUSS_MARKOV,
            process_cov=[1e-6] * 3,
            tau="10",
        ),
        ["Gyro_bias", "tau", "number"],
    ),
    (lambda p: p.set_constraint_std(MASTER, [1e-200] * 4), ["Odo", "constraint", "between 1e-12 and 1e12"]),
    (lambda p: p.set_constraint_std(MASTER, [1e200] * 4), ["Odo", "constraint", "between 1e-12 and 1e12"]),
]


@pytest.mark.parametrize(
    "call, culprits", BAD_ARGUMENTS, ids=[f"{k}-{'-'.join(c[:2])}" for k, (_, c) in enumerate(BAD_ARGUMENTS)]
)
def test_bad_argument_is_refused_naming_it_and_changes_nothing(call, culprits):
    problem = _odometry_problem()
    _drive(problem, 0.0, 1.0)
    before = snapshot(problem)
    with pytest.raises(ValueError) as raised:
        call(problem)
    message = str(raised.value)
    for culprit in culprits:
        assert re.search(culprit, message), f"{message!r} does not name {culprit!r}"
    assert_same_state(before, snapshot(problem))
    _assert_usable(problem)


@pytest.mark.parametrize(
    "kwargs, culprits",
    [
        ({"fixed_lag_length": True}, ["fixed_lag_length", "number", "True"]),
        ({"fixed_lag_length": "10"}, ["fixed_lag_length", "number"]),
        ({"fixed_lag_length": 1e-300}, ["fixed_lag_length", "between 1e-3 and 1e9", "1e-300"]),
        ({"fixed_lag_length": 1e300}, ["fixed_lag_length", "between 1e-3 and 1e9"]),
        ({"t0": None}, ["t0", "number", "None"]),
        ({"t0": "0"}, ["t0", "number"]),
        ({"t0": 2**1100}, ["t0", "float"]),
        ({"x0": ["0", 0, 0, 1, 0, 0, 0]}, ["x0"]),
        ({"x0_fixed": "yes"}, ["x0_fixed", "True or False"]),
        ({"keep_history": 0}, ["keep_history", "True or False"]),
        ({"max_time_gap": 1e-300}, ["max_time_gap", "at least 1e-3"]),
        ({"max_time_gap": "60"}, ["max_time_gap", "number"]),
        ({"solver": "NEWTON"}, ["solver", "NEWTON"]),
    ],
)
def test_bad_construction_argument_is_refused_naming_it(kwargs, culprits):
    with pytest.raises(ValueError) as raised:
        rf.FusionProblem(**kwargs)
    message = str(raised.value)
    for culprit in culprits:
        assert re.search(culprit, message), f"{message!r} does not name {culprit!r}"


def test_a_bad_constraint_std_is_refused_where_it_is_set_not_at_every_later_reading():
    problem = _odometry_problem()
    with pytest.raises(ValueError, match="constraint"):
        problem.set_constraint_std(MASTER, [1e-200] * 4)
    results = _drive(problem, 0.0, 1.0)
    assert all(r == rf.MeasurementStatus.ATTACHED for r in results)


def test_numpy_numbers_and_arrays_are_numbers():
    """Strictness must not refuse what numbers are: numpy scalars, integer arrays, float32."""
    problem = _odometry_problem(t0=np.float32(0.0), fixed_lag_length=np.int64(10))
    for k in range(1, 6):
        result = problem.add_measurement(MASTER, np.float64(k * 0.02), np.array([1, 1]), np.array([0.0025, 0.0025]))
        assert result == rf.MeasurementStatus.ATTACHED
    assert problem.add_measurement(GPS, np.int32(0), np.float32([0, 0, 0]), GPS_COV.astype(np.float32)) == "ATTACHED"
    assert np.all(np.isfinite(problem.estimate(iterations=np.int64(5))))


# ---------------------------------------------------------------------------
# Silent divergence and a wrong answer instead of an error (the solver layer's safeguards)
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def calibration_events():
    scenario = sim.DiffDriveScenario(duration=20.0, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=0)
    return encoder_gps_events(scenario)


def test_an_online_gauss_newton_filter_from_the_first_reading_does_not_diverge(calibration_events):
    """Estimate after every reading from the first one, r and L free from the paper's guesses:
    every estimate either lowers the cost or raises SolverError and leaves r and L as they were;
    r and L stay physical all along, and end at the truth (the LM run on the same data does)."""
    problem = new_encoder_gps_problem(solver=rf.SolverMethod.GAUSS_NEWTON)
    failures = 0
    for event in calibration_events[:600]:  # the first 12 s
        problem.add_measurement(event.sensor, event.t, event.z, event.cov)
        before = (problem.get_parameter("Odo_r").copy(), problem.get_parameter("Odo_L").copy())
        try:
            problem.estimate(iterations=5)
        except rf.SolverError:
            failures += 1
            np.testing.assert_array_equal(problem.get_parameter("Odo_r"), before[0])
            np.testing.assert_array_equal(problem.get_parameter("Odo_L"), before[1])
            continue
        assert problem.stats.final_cost <= problem.stats.initial_cost * (1 + 1e-9)
        r, L = problem.get_parameter("Odo_r")[0], problem.get_parameter("Odo_L")[0]
        assert 0.1 < r < 0.2 and 0.3 < L < 0.8, (event.t, r, L)
    assert failures < 60
    # at 12 s with the 2 cm GPS at 1 Hz, r and L are known to a few mm (LM's result)
    assert abs(problem.get_parameter("Odo_r")[0] - TRUE_R) < 0.005
    assert abs(problem.get_parameter("Odo_L")[0] - TRUE_L) < 0.02


def _undetermined_scale_problem(calibration_events, solver):
    """Encoders only, r and L free: the scale of r (and so the trajectory) is not determined."""
    problem = new_encoder_gps_problem(solver=solver)
    feed(problem, [e for e in calibration_events if e.sensor == MASTER])
    return problem


def test_gauss_newton_raises_on_an_undetermined_parameter(calibration_events):
    """The reference for the PCG tests below: GN refuses the rank-deficient problem."""
    problem = _undetermined_scale_problem(calibration_events, rf.SolverMethod.GAUSS_NEWTON)
    with pytest.raises(rf.SolverError, match="not determined"):
        problem.estimate(iterations=20)
    with pytest.raises(rf.SolverError):
        problem.get_parameter_covariance("Odo_r")


@pytest.mark.parametrize("solver", [rf.SolverMethod.GAUSS_NEWTON, rf.SolverMethod.PCG])
def test_a_solver_raises_on_an_undetermined_parameter_and_rolls_the_state_back(calibration_events, solver):
    """PCG raises as GN does (CG alone converges on a singular system and hides it), and the
    failed solve leaves every pose and parameter bit for bit where it was."""
    problem = _undetermined_scale_problem(calibration_events, solver)
    before = snapshot(problem)
    with pytest.raises(rf.SolverError, match="not determined"):
        problem.estimate(iterations=20)
    assert_same_state(before, snapshot(problem))


def test_no_covariance_for_an_undetermined_parameter_after_pcg(calibration_events):
    problem = _undetermined_scale_problem(calibration_events, rf.SolverMethod.PCG)
    try:
        problem.estimate(iterations=20)
    except rf.SolverError:
        pass
    with pytest.raises(rf.SolverError):
        problem.get_parameter_covariance("Odo_r")
