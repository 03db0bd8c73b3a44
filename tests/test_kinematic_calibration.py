"""Calibrating the wheeled kinematic masters (Ackermann, skid-steer, omnidirectional) against roamfree.sim's true parameters.

Each vehicle drives 30 s (20 Hz kinematic readings, sim default noise) with a 5 Hz GPS on a
known lever arm (2 cm per axis); Levenberg-Marquardt starts from wrong guesses and is judged
against the simulator's true values, which the estimator never sees.

What the data can and cannot determine (see the sensors' top comments in the core):

* Ackermann: ``kv`` (distance travelled), ``delta0`` and ``ks / wheelbase`` (yaw rate) are
  observable. At small steering angles ``omega ~ v (ks steer + delta0) / l``: ``ks`` and ``l``
  separate only through the curvature of tan, so we recover ``kv, ks, delta0`` with the
  wheelbase known, the wheelbase with ``ks`` known, and with both free only their ratio.
* Skid-steer: only ``slip r`` and ``r / B`` are observable. With ``slip`` at its nominal 1 the
  estimates are the effective ``slip r`` and ``slip B``; with ``r`` known, ``slip`` and ``B``.
* Mecanum / three-wheel omni: ``r`` (from v_x, v_y) and ``geometry`` (from omega, given r).

Tolerances: three to eight times the largest error seen over seeds 0-3 with these settings,
and each well inside the initial error, so a solver that stalled at the guess, or a model with
a wrong factor, fails:

=================  ===========  =========  =============
parameter          worst seen   tolerance  initial error
=================  ===========  =========  =============
Ackermann kv       5.9e-4       3e-3       0.04
Ackermann ks       2.4e-3       1.5e-2     0.08
Ackermann delta0   3.8e-4 rad   2e-3       0.015
wheelbase          7.1e-3 m     3e-2       0.3
ks / wheelbase     0.35 %       1 %        (ratio)
skid-steer r       1.3e-4 m     1e-3       0.02
skid-steer B       2.3e-3 m     1e-2       0.22
skid-steer slip    1.0e-3       5e-3       0.07
omni r             8.9e-5 m     5e-4       0.005
omni geometry      1.1e-3 m     5e-3       0.04-0.07
=================  ===========  =========  =============
"""

from __future__ import annotations

import numpy as np
import pytest
import roamfree as rf
from roamfree import sim

GPS_LEVER_ARM = (0.8, 0.1, 1.2)
GPS_RATE = 5.0
GPS_STD = 0.02
DURATION = 30.0
ITERATIONS = 100


def calibrate(scenario, sensor_type, readings, parameters: dict[str, tuple[float, bool]]) -> rf.FusionProblem:
    """Master ``K`` of ``sensor_type`` with ``parameters`` {suffix: (guess, fixed)} and a GPS."""
    gps = scenario.gps(rate=GPS_RATE, displacement=GPS_LEVER_ARM, std=GPS_STD)
    problem = rf.FusionProblem(t0=scenario.t0, solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    problem.add_sensor("K", type=sensor_type, master=True)
    for suffix, (guess, fixed) in parameters.items():
        problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, f"K_{suffix}", [guess], fixed=fixed)
    problem.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    problem.set_sensor_displacement("GPS", GPS_LEVER_ARM)
    # master first at equal times, so a fix on a reading time finds its pose
    events = sorted([(t, 0, i) for i, t in enumerate(readings.t)] + [(t, 1, i) for i, t in enumerate(gps.t)])
    for t, which, i in events:
        if which == 0:
            result = problem.add_measurement("K", t, readings.z[i], readings.cov)
        else:
            result = problem.add_measurement("GPS", t, gps.z[i], gps.cov)
        assert result == rf.MeasurementStatus.ATTACHED, result
    problem.estimate(iterations=ITERATIONS)
    assert problem.stats.termination in {"cost_converged", "step_converged"}, problem.stats
    return problem


def value(problem, suffix):
    return float(problem.get_parameter(f"K_{suffix}")[0])


def position_rmse(problem, scenario):
    t, poses = problem.get_trajectory()
    return float(np.sqrt(np.mean(np.sum((poses[:, :3] - scenario.pose_at(t)[:, :3]) ** 2, axis=1))))


# --- Ackermann ----------------------------------------------------------------------------


def _car(seed):
    return sim.AckermannScenario(duration=DURATION, seed=seed)


@pytest.mark.parametrize("seed", [0, 1])
def test_ackermann_recovers_speed_gain_steering_gain_and_offset(seed):
    car = _car(seed)
    guesses = {"kv": (1.0, False), "ks": (1.0, False), "delta0": (0.0, False), "wheelbase": (car.wheelbase, True)}
    problem = calibrate(car, rf.SensorType.ACKERMANN_KINEMATIC, car.readings(), guesses)
    assert abs(value(problem, "kv") - car.kv) < 3e-3
    assert abs(value(problem, "ks") - car.ks) < 1.5e-2
    assert abs(value(problem, "delta0") - car.delta0) < 2e-3
    assert position_rmse(problem, car) < GPS_STD


def test_ackermann_calibration_is_not_misled_by_the_steering_of_a_car_at_rest():
    """A 6 s stop with the steering still moving: at rest the steering says nothing about the
    motion (the low-speed form of the error only keeps the car from turning on the spot), so the
    estimates stay within the same tolerances."""
    car = sim.AckermannScenario(duration=DURATION + 6.0, seed=2, stop=(12.0, 6.0))
    guesses = {"kv": (1.0, False), "ks": (1.0, False), "delta0": (0.0, False), "wheelbase": (car.wheelbase, True)}
    problem = calibrate(car, rf.SensorType.ACKERMANN_KINEMATIC, car.readings(), guesses)
    assert abs(value(problem, "kv") - car.kv) < 3e-3
    assert abs(value(problem, "ks") - car.ks) < 1.5e-2
    assert abs(value(problem, "delta0") - car.delta0) < 2e-3
    assert position_rmse(problem, car) < GPS_STD
    # and the car at rest does not turn with its steering (which sweeps 0.2 rad meanwhile). The
    # sim's speed noise at rest (0.05 m/s, real encoders would read 0) makes the estimate creep
    # ~2.5 mm per step, and a creeping car with steered wheels turns: sqrt(100 steps) x 0.05 m/s
    # x 0.05 s x tan(0.3)/2.6 m ~ 0.2 degrees over the stop. Allow 0.5 degrees.
    t, poses = problem.get_trajectory()
    standing = (t > 12.5) & (t < 17.5)
    psi = 2 * np.arctan2(poses[standing, 6], poses[standing, 3])
    truth = car.pose_at(t[standing])
    true_psi = 2 * np.arctan2(truth[:, 6], truth[:, 3])
    assert np.abs(np.angle(np.exp(1j * (psi - true_psi)))).max() < np.radians(0.5)


def test_ackermann_calibration_matters():
    """The guesses held fixed (4 % speed, 9 % steering gain, 0.9 degree offset) drift off by far
    more than the calibrated fit: the bound above is not met trivially."""
    car = _car(0)
    wrong = {"kv": (1.0, True), "ks": (1.0, True), "delta0": (0.0, True), "wheelbase": (car.wheelbase, True)}
    fixed = calibrate(car, rf.SensorType.ACKERMANN_KINEMATIC, car.readings(), wrong)
    assert position_rmse(fixed, car) > 5 * GPS_STD


def test_ackermann_recovers_the_wheelbase_when_the_steering_gain_is_known():
    car = _car(0)
    guesses = {"kv": (1.0, False), "ks": (car.ks, True), "delta0": (0.0, False), "wheelbase": (2.3, False)}
    problem = calibrate(car, rf.SensorType.ACKERMANN_KINEMATIC, car.readings(), guesses)
    assert abs(value(problem, "wheelbase") - car.wheelbase) < 0.03


def test_ackermann_steering_gain_and_wheelbase_free_together_give_only_their_ratio():
    car = _car(1)
    guesses = {"kv": (1.0, False), "ks": (1.0, False), "delta0": (0.0, False), "wheelbase": (2.4, False)}
    problem = calibrate(car, rf.SensorType.ACKERMANN_KINEMATIC, car.readings(), guesses)
    ratio = value(problem, "ks") / value(problem, "wheelbase")
    assert ratio == pytest.approx(car.ks / car.wheelbase, rel=0.01)
    assert abs(value(problem, "kv") - car.kv) < 3e-3


# --- skid-steer ---------------------------------------------------------------------------


def test_skid_steer_recovers_radius_and_effective_baseline():
    robot = sim.SkidSteerScenario(duration=DURATION, seed=0, slip=1.0)
    problem = calibrate(
        robot, rf.SensorType.SKID_STEER_KINEMATIC, robot.encoders(), {"r": (0.10, False), "B": (0.6, False)}
    )
    assert abs(value(problem, "r") - robot.r) < 1e-3
    assert abs(value(problem, "B") - robot.B) < 1e-2
    assert position_rmse(problem, robot) < GPS_STD


def test_skid_steer_with_nominal_slip_estimates_the_effective_radius_and_baseline():
    robot = sim.SkidSteerScenario(duration=DURATION, seed=1, slip=0.93)
    problem = calibrate(
        robot, rf.SensorType.SKID_STEER_KINEMATIC, robot.encoders(), {"r": (0.10, False), "B": (0.6, False)}
    )
    # only slip·r and r/B are observable: the slip folds into both
    assert abs(value(problem, "r") - robot.slip * robot.r) < 1e-3
    assert abs(value(problem, "B") - robot.slip * robot.B) < 1e-2
    assert value(problem, "slip") == 1.0 and problem.is_parameter_fixed("K_slip")


def test_skid_steer_with_a_known_radius_recovers_slip_and_baseline():
    robot = sim.SkidSteerScenario(duration=DURATION, seed=2, slip=0.93)
    guesses = {"r": (robot.r, True), "B": (0.6, False), "slip": (1.0, False)}
    problem = calibrate(robot, rf.SensorType.SKID_STEER_KINEMATIC, robot.encoders(), guesses)
    assert abs(value(problem, "slip") - robot.slip) < 5e-3
    assert abs(value(problem, "B") - robot.B) < 1e-2


# --- mecanum and three-wheel omni -------------------------------------------------------------


@pytest.mark.parametrize("layout,geometry", [("mecanum", 0.45), ("omni3", 0.25)])
def test_omnidirectional_recovers_wheel_radius_and_geometry(layout, geometry):
    base = sim.OmniScenario(duration=DURATION, seed=0, layout=layout, geometry=geometry)
    guesses = {"r": (0.045, False), "geometry": (0.85 * geometry, False)}
    problem = calibrate(base, rf.SensorType.OMNIDIRECTIONAL_KINEMATIC, base.encoders(), guesses)
    assert abs(value(problem, "r") - base.r) < 5e-4
    assert abs(value(problem, "geometry") - geometry) < 5e-3
    assert position_rmse(problem, base) < GPS_STD


def test_the_new_types_are_kinematic_in_the_core_and_named_alike_in_python():
    from roamfree import _core

    order = {"POSE": 0, "VELOCITY": 1, "ACCELERATION": 2, "RELATIVE": 0}
    core = {
        d["name"]: (d["reading_dims"][0], order[d["order"]], [p["suffix"] for p in d["parameters"]], d["kinematic"])
        for d in _core.sensor_types()
    }
    assert {t.value for t in rf.SensorType} == set(core), "api.SensorType and the core's sensor registry differ"
    assert core["ACKERMANN_KINEMATIC"] == (2, 1, ["kv", "ks", "delta0", "wheelbase"], True)
    assert core["SKID_STEER_KINEMATIC"] == (2, 1, ["r", "B", "slip"], True)
    assert core["OMNIDIRECTIONAL_KINEMATIC"] == (4, 1, ["r", "geometry"], True)
    # nominal parameters exist as soon as the sensor does, fixed at their nominal value
    problem = rf.FusionProblem()
    problem.add_sensor("Car", type=rf.SensorType.ACKERMANN_KINEMATIC, master=True)
    assert {n: float(v[0]) for n, v in problem.parameters.items() if n.startswith("Car_") and v.size == 1} == {
        "Car_kv": 1.0,
        "Car_ks": 1.0,
        "Car_delta0": 0.0,
    }
    with pytest.raises(ValueError, match="Car_wheelbase"):
        problem.add_measurement("Car", 0.1, [1.0, 0.0], [1e-4, 1e-4])
    # both omni reading lengths are accepted, others refused
    base = rf.FusionProblem()
    base.add_sensor("Base", type=rf.SensorType.OMNIDIRECTIONAL_KINEMATIC, master=True)
    base.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Base_r", [0.05])
    base.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Base_geometry", [0.4])
    assert base.add_measurement("Base", 0.1, [1.0, 1.0, 1.0, 1.0], [1e-4] * 4) == "ATTACHED"
    assert base.add_measurement("Base", 0.2, [1.0, 1.0, 1.0], [1e-4] * 3) == "ATTACHED"
    with pytest.raises(ValueError, match="z must have 4 or 3 values"):
        base.add_measurement("Base", 0.3, [1.0, 1.0], [1e-4] * 2)
