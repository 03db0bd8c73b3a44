"""A logical sensor defined in Python: a range-only beacon (UWB-like) whose position is
calibrated from simulated readings, through the same graph management as a built-in sensor,
including marginalization in a fixed-lag window."""

import numpy as np
import pytest
import roamfree as rf
from roamfree import sim

BEACON = np.array([3.0, -2.0, 1.5])
RANGE_STD = 0.05
RATE = 5.0


def beacon_range(state, parameters, z):
    return [np.linalg.norm(parameters["beacon"] - state.position) - z[0]]


RANGE = rf.CustomSensorType(
    "RANGE_TO_BEACON",
    beacon_range,
    reading_dims=[1],
    order="POSE",
    parameters=[rf.CustomParameter("beacon", dim=3, doc="beacon position in the world frame (m)")],
)


def _problem(lag=None, guess=(0.0, 0.0, 2.5)):
    problem = rf.FusionProblem(fixed_lag_length=lag, solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    problem.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.159], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.545], fixed=True)
    problem.add_sensor("UWB", type=RANGE)
    problem.set_sensor_displacement("UWB", [0.1, 0.0, 0.3], fixed=True)
    # a planar robot cannot tell the beacon from its mirror image in the antenna plane (z = 0.3):
    # the guess is on the right side, as a user who knows it is on the ceiling would give
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "UWB_beacon", list(guess), fixed=False)
    return problem


def _feed(problem, scenario, estimate_every=None):
    rng = np.random.default_rng(3)
    enc = scenario.encoders()
    ranges = []
    for t in np.arange(1.0 / RATE, scenario.duration, 1.0 / RATE):
        pose = scenario.pose_at(t)
        x, y, z, qw, qx, qy, qz = pose
        R = np.array(
            [
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
            ]
        )
        antenna = np.array([x, y, z]) + R @ [0.1, 0.0, 0.3]
        ranges.append((t, np.linalg.norm(BEACON - antenna) + RANGE_STD * rng.standard_normal()))
    events = sorted([(t, 0, k) for k, t in enumerate(enc.t)] + [(t, 1, k) for k, (t, _) in enumerate(ranges)])
    next_estimate = estimate_every
    for t, kind, k in events:
        if kind == 0:
            problem.add_measurement("Odo", t, enc.z[k], enc.cov)
            if next_estimate is not None and t >= next_estimate:
                problem.estimate(iterations=5)
                next_estimate += estimate_every
        else:
            problem.add_measurement("UWB", t, [ranges[k][1]], [RANGE_STD**2])
    return len(ranges)


def test_a_python_defined_beacon_is_calibrated_within_its_noise():
    scenario = sim.DiffDriveScenario(duration=40.0, seed=5)
    problem = _problem()
    n = _feed(problem, scenario)
    problem.estimate(iterations=60)
    assert problem.get_counts("UWB")["attached"] == n
    estimate = problem.get_parameter("UWB_beacon")
    sigma = np.sqrt(np.diag(problem.get_parameter_covariance("UWB_beacon")))
    error = np.abs(estimate - BEACON)
    # within 4 σ per axis of its own uncertainty, which the 200 ranges of 5 cm make a few cm
    assert np.all(error < 4 * sigma) and np.all(sigma < 0.2), (estimate, sigma)


def test_a_python_defined_sensor_is_marginalized_in_a_fixed_lag_window():
    scenario = sim.DiffDriveScenario(duration=40.0, seed=5)
    # online, from the first readings on: a guess within a metre (a range-only beacon seen from a
    # short stretch of path is ambiguous, and the window freezes what it marginalizes)
    problem = _problem(lag=5.0, guess=(2.5, -1.5, 2.0))
    _feed(problem, scenario, estimate_every=0.5)
    problem.estimate(iterations=20)
    assert problem.marginalizations > 0
    # the beacon's information from readings that left the window is kept in the prior
    assert np.linalg.norm(problem.get_parameter("UWB_beacon") - BEACON) < 0.15


def test_a_failing_function_is_named_and_leaves_the_problem_usable():
    calls = {"n": 0}

    def flaky(state, parameters, z):
        calls["n"] += 1
        if calls["n"] > 30:
            raise RuntimeError("sensor model bug")
        return [np.linalg.norm(parameters["beacon"] - state.position) - z[0]]

    flaky_type = rf.CustomSensorType("FLAKY", flaky, parameters=[rf.CustomParameter("beacon", dim=3)])
    problem = rf.FusionProblem()
    problem.add_sensor("Odo", type=rf.SensorType.GENERIC_ODOMETER, master=True)
    problem.add_sensor("B", type=flaky_type)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "B_beacon", [1.0, 1.0, 1.0], fixed=False)
    for k in range(1, 30):
        problem.add_measurement("Odo", 0.1 * k, [1, 0, 0, 0, 0, 0.1], [1e-4] * 6)
    for k in range(1, 10):
        problem.add_measurement("B", 0.3 * k, [2.0], [1e-2])
    with pytest.raises(rf.SolverError, match="FLAKY.*sensor model bug"):
        problem.estimate(iterations=5)
    assert isinstance(flaky_type.last_error, RuntimeError)


def test_bad_custom_definitions_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="order"):
        rf.CustomSensorType("X", beacon_range, order="SIDEWAYS")
    with pytest.raises(ValueError, match="reading_dims"):
        rf.CustomSensorType("X", beacon_range, reading_dims=[0])
    with pytest.raises(TypeError, match="callable"):
        rf.CustomSensorType("X", "not a function")
    problem = rf.FusionProblem()
    twice = rf.CustomSensorType("TWICE", beacon_range, parameters=[rf.CustomParameter("b"), rf.CustomParameter("b")])
    with pytest.raises(ValueError, match="listed twice"):
        problem.add_sensor("S", type=twice)
