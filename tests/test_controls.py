"""Actuator set-points and prediction ahead of the newest pose (``add_control``, ``predict``;
the paper's section 3.3), judged against roamfree.sim's ground truth.

* Set-points equal to the true wheel speeds (or speed and steering) of the intervals ahead make
  ``predict(t)`` land on the true pose, for every kinematic vehicle: the sim holds each
  interval's command from its start, exactly what a set-point given then means.
* Without set-points the master's last reading carries on at constant twist: checked against the
  closed-form arc of that reading's twist, written here.
* Memory stays bounded while streaming; bad input raises naming the culprit and changes nothing.
"""

from __future__ import annotations

import numpy as np
import pytest
import roamfree as rf
from conftest import assert_same_state, snapshot
from roamfree import sim

NEWEST = 10.0  # s: the master's readings stop here, the set-points go on


def _problem(sensor_type, parameters):
    problem = rf.FusionProblem(t0=0.0)
    problem.add_sensor("K", type=sensor_type, master=True)
    for suffix, v in parameters.items():
        problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, f"K_{suffix}", [v], fixed=True)
    return problem


def _vehicles():
    car = sim.AckermannScenario(duration=15.0)
    skid = sim.SkidSteerScenario(duration=15.0)
    mecanum = sim.OmniScenario(duration=15.0, layout="mecanum")
    omni3 = sim.OmniScenario(duration=15.0, layout="omni3", geometry=0.25)
    diff = sim.DiffDriveScenario(duration=15.0, encoder_rate=20.0)
    return [
        (
            "ackermann",
            car,
            rf.SensorType.ACKERMANN_KINEMATIC,
            car.true_readings(),
            dict(kv=car.kv, ks=car.ks, delta0=car.delta0, wheelbase=car.wheelbase),
        ),
        (
            "skid",
            skid,
            rf.SensorType.SKID_STEER_KINEMATIC,
            skid.true_wheel_speeds(),
            dict(r=skid.r, B=skid.B, slip=skid.slip),
        ),
        (
            "mecanum",
            mecanum,
            rf.SensorType.OMNIDIRECTIONAL_KINEMATIC,
            mecanum.true_wheel_speeds(),
            dict(r=mecanum.r, geometry=mecanum.geometry),
        ),
        (
            "omni3",
            omni3,
            rf.SensorType.OMNIDIRECTIONAL_KINEMATIC,
            omni3.true_wheel_speeds(),
            dict(r=omni3.r, geometry=omni3.geometry),
        ),
        ("diff", diff, rf.SensorType.DIFF_DRIVE_KINEMATIC, diff.true_wheel_speeds().z, dict(r=diff.r, L=diff.L)),
    ]


def _canonical(pose):
    """The pose with its quaternion's sign chosen qw >= 0, as the simulator gives it (q and -q
    are the same rotation)."""
    pose = np.array(pose, dtype=float)
    if pose[3] < 0:
        pose[3:] = -pose[3:]
    return pose


def _tick_times(scenario):
    return scenario.ground_truth().t


def _drive_until_newest(problem, scenario, readings):
    """Noise-free master readings up to NEWEST (true parameters: the poses are the truth)."""
    ticks = _tick_times(scenario)
    n = int(np.searchsorted(ticks, NEWEST))
    for k in range(1, n + 1):
        assert problem.add_measurement("K", ticks[k], readings[k - 1], np.eye(readings.shape[1]) * 1e-4) == "ATTACHED"
    return ticks, n


@pytest.mark.parametrize(
    "name,scenario,sensor_type,readings,parameters", _vehicles(), ids=lambda v: v if isinstance(v, str) else ""
)
def test_set_points_equal_to_the_true_commands_predict_the_true_pose_ahead(
    name, scenario, sensor_type, readings, parameters
):
    problem = _problem(sensor_type, parameters)
    ticks, n = _drive_until_newest(problem, scenario, readings)
    assert problem.get_newest_pose()[0] == ticks[n]
    # the command of interval k+1, (t_k, t_{k+1}], is set at t_k; here for 4 s ahead
    for k in range(n, n + 80):
        assert problem.add_control("K", ticks[k], readings[k]) is True
    for ahead in (0.0, 0.37, 1.0, 3.96):
        t = ticks[n] + ahead
        np.testing.assert_allclose(
            _canonical(problem.predict(t)), scenario.pose_at(t), atol=1e-9, err_msg=f"{name} at {t}"
        )
    assert problem.get_trajectory()[0][-1] == ticks[n], "predict adds no pose"


def _arc(x, y, psi, vx, w, dt):
    """Closed-form planar arc of a forward speed vx turning at w for dt."""
    return (
        x + vx / w * (np.sin(psi + w * dt) - np.sin(psi)),
        y - vx / w * (np.cos(psi + w * dt) - np.cos(psi)),
        psi + w * dt,
    )


def test_without_set_points_the_last_reading_carries_on():
    robot = sim.DiffDriveScenario(duration=15.0, encoder_rate=20.0)
    wheels = robot.true_wheel_speeds().z
    problem = _problem(rf.SensorType.DIFF_DRIVE_KINEMATIC, dict(r=robot.r, L=robot.L))
    ticks, n = _drive_until_newest(problem, robot, wheels)
    left, right = wheels[n - 1]
    v, w = robot.r / 2 * (right + left), robot.r / robot.L * (right - left)
    x = robot.pose_at(ticks[n])
    want = _arc(x[0], x[1], 2 * np.arctan2(x[6], x[3]), v, w, 2.0)
    got = problem.predict(ticks[n] + 2.0)
    np.testing.assert_allclose(got[:2], want[:2], atol=1e-9)
    assert np.angle(np.exp(1j * (2 * np.arctan2(got[6], got[3]) - want[2]))) == pytest.approx(0.0, abs=1e-9)
    # coasting is not the truth on a curving path: the set-points matter
    assert np.linalg.norm(got[:2] - robot.pose_at(ticks[n] + 2.0)[:2]) > 0.05


def test_prediction_after_calibration_tracks_the_truth_on_set_points():
    """The honest use: noisy readings and a GPS, calibrated, then 1 s ahead on set-points."""
    car = sim.AckermannScenario(duration=15.0, seed=4)
    noisy, gps = car.readings(), car.gps(rate=5.0, displacement=(0.8, 0.0, 1.2))
    problem = rf.FusionProblem(t0=0.0, solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    problem.add_sensor("K", type=rf.SensorType.ACKERMANN_KINEMATIC, master=True)
    for suffix, guess in dict(kv=1.0, ks=1.0, delta0=0.0).items():
        problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, f"K_{suffix}", [guess])
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "K_wheelbase", [car.wheelbase], fixed=True)
    problem.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    problem.set_sensor_displacement("GPS", (0.8, 0.0, 1.2))
    ticks = _tick_times(car)
    n = int(np.searchsorted(ticks, NEWEST))
    events = sorted(
        [(ticks[k], 0, k - 1) for k in range(1, n + 1)] + [(t, 1, i) for i, t in enumerate(gps.t) if t <= NEWEST]
    )
    for t, which, i in events:
        if which == 0:
            problem.add_measurement("K", t, noisy.z[i], noisy.cov)
        else:
            problem.add_measurement("GPS", t, gps.z[i], gps.cov)
    problem.estimate(iterations=50)
    for k in range(n, n + 20):
        problem.add_control("K", ticks[k], car.true_readings()[k])
    error = np.linalg.norm(problem.predict(ticks[n] + 1.0)[:3] - car.pose_at(ticks[n] + 1.0)[:3])
    # the newest pose is known to ~1 cm (GPS 2 cm, fused); a calibrated model adds little in 1 s
    assert error < 0.05, error


def test_set_point_memory_stays_bounded_while_streaming():
    robot = sim.SkidSteerScenario(duration=30.0)
    wheels = robot.true_wheel_speeds()
    problem = _problem(rf.SensorType.SKID_STEER_KINEMATIC, dict(r=robot.r, B=robot.B))
    ticks = _tick_times(robot)
    for k in range(1, len(ticks)):
        # the controller runs 3 ticks ahead of the encoders
        if k + 2 < len(wheels):
            problem.add_control("K", ticks[k + 2], wheels[k + 2])
        problem.add_measurement("K", ticks[k], wheels[k - 1], np.eye(2) * 1e-4)
        assert problem.get_control_count("K") <= 4
    # superseded before it could apply: not kept
    assert problem.add_control("K", 1.0, [0.0, 0.0]) is False


# --- bad input ------------------------------------------------------------------------------


@pytest.fixture()
def car_problem():
    problem = _problem(rf.SensorType.ACKERMANN_KINEMATIC, dict(wheelbase=2.6))
    problem.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    problem.add_measurement("K", 0.1, [1.0, 0.1], [1e-4, 1e-4])
    return problem


@pytest.mark.parametrize(
    "sensor,t,u,error,words",
    [
        ("nope", 0.2, [1.0, 0.0], KeyError, "nope"),
        ("GPS", 0.2, [1.0, 0.0, 0.0], ValueError, "'GPS' of type ABSOLUTE_POSITION takes no set-points"),
        ("K", 0.2, [1.0], ValueError, "'K' at t=0.2: set-point u must have 2 values"),
        ("K", 0.2, [1.0, float("nan")], ValueError, r"u\[1\] is not finite"),
        ("K", 0.2, [[1.0, 0.0]], ValueError, "set-point u"),
        ("K", -1.0, [1.0, 0.0], ValueError, "before t0"),
        ("K", float("inf"), [1.0, 0.0], ValueError, "'K': the timestamp t=inf is not finite"),
        ("K", True, [1.0, 0.0], ValueError, "not a number"),
        ("K", "soon", [1.0, 0.0], ValueError, "not a number"),
    ],
)
def test_bad_set_points_raise_naming_the_culprit_and_change_nothing(car_problem, sensor, t, u, error, words):
    before = snapshot(car_problem)
    with pytest.raises(error, match=words):
        car_problem.add_control(sensor, t, u)
    assert_same_state(before, snapshot(car_problem))
    assert car_problem.get_control_count("K") == 0
    car_problem.predict(0.5)  # still usable


def test_bad_predictions_raise_naming_the_culprit(car_problem):
    with pytest.raises(ValueError, match="t=-0.5 is before the oldest pose in the window, at 0"):
        car_problem.predict(-0.5)
    with pytest.raises(ValueError, match="predict: the timestamp t=NaN is not finite"):
        car_problem.predict(float("nan"))
    with pytest.raises(ValueError, match="not a number"):
        car_problem.predict(None)
    idle = _problem(rf.SensorType.SKID_STEER_KINEMATIC, dict(r=0.1, B=0.5))
    with pytest.raises(ValueError, match="master 'K' has neither a set-point in force at t=0 nor a reading"):
        idle.predict(1.0)
    no_master = rf.FusionProblem()
    no_master.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    with pytest.raises(ValueError, match="no master sensor"):
        no_master.predict(1.0)
    unready = rf.FusionProblem()
    unready.add_sensor("Car", type=rf.SensorType.ACKERMANN_KINEMATIC, master=True)
    unready.add_control("Car", 0.0, [1.0, 0.0])
    with pytest.raises(ValueError, match="Car_wheelbase"):
        unready.predict(1.0)


def test_predict_inside_the_window_interpolates_between_the_bracketing_poses(car_problem):
    times, poses = car_problem.get_trajectory()
    assert list(times) == [0.0, 0.1]
    middle = car_problem.predict(0.05)
    # position: the average of the two poses; rotation: half-way about the same axis (yaw here)
    assert middle[:3] == pytest.approx((poses[0, :3] + poses[1, :3]) / 2, abs=1e-12)
    yaw = lambda q: np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))  # noqa: E731
    assert yaw(middle[3:]) == pytest.approx((yaw(poses[0, 3:]) + yaw(poses[1, 3:])) / 2, abs=1e-12)
    assert car_problem.predict(0.1) == pytest.approx(poses[1])


def test_constant_acceleration_extrapolation_follows_a_speeding_up_robot():
    """A robot on a straight line speeding up at 0.5 m/s², read exactly by a generic odometer:
    constant acceleration lands on the truth half a second ahead, constant twist (the last
    reading) falls short by ½·a·Δt² plus the reading's half-interval lag."""
    a, dt = 0.5, 0.02
    problem = rf.FusionProblem(t0=0.0)
    problem.add_sensor("V", type=rf.SensorType.GENERIC_ODOMETER, master=True)
    for k in range(1, 101):  # readings: the mean speed over each interval (what a constant twist carries)
        mean_speed = a * (k - 0.5) * dt
        problem.add_measurement("V", k * dt, [mean_speed, 0, 0, 0, 0, 0], [1e-6] * 6)
    t_ahead = 2.0 + 0.5
    truth_x = 0.5 * a * t_ahead**2
    ca = problem.predict(t_ahead, method="CONSTANT_ACCELERATION")
    twist = problem.predict(t_ahead)
    assert ca[0] == pytest.approx(truth_x, abs=1e-6)
    # the last reading's speed, a·(99.5·dt), carried on for 0.5 s from x(2) = 1: ~6.5 cm short
    assert twist[0] == pytest.approx(1.0 + a * 99.5 * dt * 0.5, abs=1e-6)
    assert truth_x - twist[0] > 0.06
    with pytest.raises(ValueError, match="method"):
        problem.predict(t_ahead, method="GUESS")
