"""Calibration of the logical sensors' parameters from simulated noisy data.

Each test starts a calibration parameter from a wrong guess (nominal gain 1, bias 0, A = I,
identity misalignment, a feature half a metre or ten degrees off), estimates it with
Levenberg-Marquardt together with the trajectory, and compares it with the simulator's true
value. The guess must be much further off than the tolerance, or the test would prove nothing.

Tolerances come from the noise: for a sensor linear in its parameters (z = gain * x + bias,
z = A u + b) the least-squares standard deviation given the true regressors x or u is
``sigma_eff * sqrt(diag((X^T X)^-1))``, computed here from the ground truth, where sigma_eff
adds to the sensor's own noise the noise of the reference the estimator compares it with
(the wheel encoders' speed and turn rate, the motion-capture orientation). The tests allow 5
such standard deviations. Where the parameter is not linear (feature poses, misalignments)
the bound is written out at the test.

The robot is the diff-drive calibration robot (r = 0.159 m, L = 0.545 m, 50 Hz encoders at the sim's
0.05 rad/s noise) with its kinematics known (held fixed), driving the eight for 30 s; the
magnetometer, which needs rotations about every axis, is calibrated on
:class:`roamfree.sim.TumblingScenario` instead.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import roamfree as rf
from conftest import GPS_LEVER_ARM, GPS_STD, TRUE_L, TRUE_R, feed, time_ordered
from roamfree import sim
from roamfree.sim import TumblingScenario

DURATION = 30.0
ENCODER_STD = 0.05  # rad/s per wheel, the sim's default
#: what the encoders say about the robot's speed and turn rate, per 50 Hz reading:
#: v = r/2 (w_r + w_l), w = r/L (w_r - w_l)
ENCODER_SPEED_STD = TRUE_R / 2 * math.sqrt(2) * ENCODER_STD
ENCODER_TURN_STD = TRUE_R / TRUE_L * math.sqrt(2) * ENCODER_STD
ALLOWED_SIGMAS = 5.0


@pytest.fixture(scope="module")
def scenario():
    return sim.DiffDriveScenario(duration=DURATION, r=TRUE_R, L=TRUE_L, seed=3)


def diff_drive_problem(scenario, gps=False):
    """Encoders as the master with r, L known; optionally the 1 Hz lever-armed GPS."""
    problem = rf.FusionProblem(solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    problem.add_sensor("Odo", rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [TRUE_R], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [TRUE_L], fixed=True)
    streams = [("Odo", scenario.encoders())]
    if gps:
        problem.add_sensor("GPS", rf.SensorType.ABSOLUTE_POSITION)
        problem.set_sensor_displacement("GPS", GPS_LEVER_ARM, fixed=True)
        streams.append(("GPS", scenario.gps(displacement=GPS_LEVER_ARM, std=GPS_STD)))
    return problem, streams


def solve(problem, streams):
    results = feed(problem, time_ordered(streams))
    assert all(r.status != rf.MeasurementStatus.REJECTED for r in results)
    problem.estimate(iterations=60)
    # waiting readings are attached at the start of the estimate
    assert all(c["waiting"] == 0 for c in problem.counts.values()), problem.counts
    assert problem.stats.termination in {"cost_converged", "step_converged"}, problem.stats


def regression_std(regressors, sigma):
    """Standard deviations of least-squares coefficients of z = regressors @ c + noise(sigma)."""
    X = np.asarray(regressors, dtype=float)
    return sigma * np.sqrt(np.diag(np.linalg.inv(X.T @ X)))


def rotation_angle(q, p):
    """Angle (rad) of the rotation between unit quaternions q and p."""
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q, p)))))


def test_gyroscope_bias_and_gain(scenario):
    # tilted, so that each axis sees a share of the robot's turn rate (a level gyro's x and y
    # gains would multiply a zero rate: unobservable)
    q_os = rf.rpy_degrees_to_quaternion(30, 20, 10)
    gain, bias = np.array([1.08, 0.93, 1.06]), np.array([0.02, -0.015, 0.01])
    gyro = scenario.gyroscope(rate=50, misalignment=q_os, gain=gain, bias=bias, std=0.005)
    problem, streams = diff_drive_problem(scenario)
    problem.add_sensor("Gyro", rf.SensorType.ANGULAR_VELOCITY)
    problem.set_sensor_misalignment("Gyro", q_os, fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Gyro_gain", [1, 1, 1])
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Gyro_bias", [0, 0, 0])
    solve(problem, streams + [("Gyro", gyro)])

    # per axis z_i = gain_i c_i w + bias_i with w the robot's turn rate, which the estimator
    # knows from the encoders: sigma_eff combines both noises
    _, w = scenario.twist_at(gyro.t)
    share = sim.quat_to_rot(q_os).T @ [0.0, 0.0, 1.0]
    for i in range(3):
        sigma = math.hypot(0.005, share[i] * ENCODER_TURN_STD)
        std_gain, std_bias = regression_std(np.column_stack([share[i] * w, np.ones_like(w)]), sigma)
        got_gain, got_bias = problem.get_parameter("Gyro_gain")[i], problem.get_parameter("Gyro_bias")[i]
        assert abs(got_gain - gain[i]) < ALLOWED_SIGMAS * std_gain < abs(1.0 - gain[i]), (i, got_gain, std_gain)
        assert abs(got_bias - bias[i]) < ALLOWED_SIGMAS * std_bias < abs(bias[i]), (i, got_bias, std_bias)


def test_accelerometer_bias(scenario):
    lever_arm = (0.1, 0.05, 0.2)
    bias = np.array([0.08, -0.05, 0.12])
    accel = scenario.accelerometer(rate=50, displacement=lever_arm, bias=bias, std=0.05)
    problem, streams = diff_drive_problem(scenario)
    problem.add_sensor("Acc", rf.SensorType.LINEAR_ACCELERATION)
    problem.set_sensor_displacement("Acc", lever_arm, fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Acc_bias", [0, 0, 0])
    solve(problem, streams + [("Acc", accel)])
    np.testing.assert_array_equal(problem.get_parameter("gravity"), [sim.STANDARD_GRAVITY])

    # The accelerometer alone averages its noise to 0.05/sqrt(1499) = 1.3e-3 m/s^2. The
    # horizontal biases also trade against the slow tilt the no-slip constraints allow (roll
    # and pitch rates of sigma 0.01 rad/s: g * tilt), which seeds 0-3 put at up to 3.6e-3;
    # we allow 1e-2, 5 of those spreads and still an eighth of the smallest bias.
    floor = 0.05 / math.sqrt(len(accel))
    tolerance = 1e-2
    assert floor < tolerance < np.abs(bias).min() / 4
    np.testing.assert_allclose(problem.get_parameter("Acc_bias"), bias, atol=tolerance)


def test_magnetometer_hard_and_soft_iron_with_the_field_known():
    tumbling = TumblingScenario(duration=DURATION, seed=1)
    A = np.array([[1.10, 0.05, -0.03], [0.05, 0.92, 0.02], [-0.03, 0.02, 1.05]])
    b = np.array([5.0, -3.0, 8.0])
    h = np.array(sim.DEFAULT_MAGNETIC_FIELD)
    mag = tumbling.magnetometer(rate=50, A=A, b=b, h=h, std=0.3)
    mocap = tumbling.absolute_pose(rate=10, std_position=0.005, std_orientation=0.005)

    problem = rf.FusionProblem(solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    problem.add_sensor("VO", rf.SensorType.GENERIC_ODOMETER, master=True)
    problem.add_sensor("Mocap", rf.SensorType.ABSOLUTE_POSE)
    problem.add_sensor("Mag", rf.SensorType.VECTOR_FIELD)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Mag_h", h, fixed=True)
    problem.add_parameter(rf.ParameterType.MATRIX_3D, "Mag_A", np.eye(3).ravel())
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Mag_b", [0, 0, 0])
    solve(problem, [("VO", tumbling.odometer()), ("Mocap", mocap), ("Mag", mag)])

    # z = A u + b, u = R_WS^T h: every row of [A | b] is a regression on [u, 1]; the
    # orientation the estimator uses is off by about the mocap's 0.005 rad, i.e. |h| * 0.005
    # = 0.24 uT of extra noise
    R_ws = sim.quat_to_rot(tumbling.pose_at(mag.t)[:, 3:])
    u = np.einsum("nji,j->ni", R_ws, h)
    sigma = math.hypot(0.3, np.linalg.norm(h) * 0.005)
    std = regression_std(np.column_stack([u, np.ones(len(u))]), sigma)
    got_A = problem.get_parameter("Mag_A").reshape(3, 3)
    got_b = problem.get_parameter("Mag_b")
    assert np.all(np.abs(got_A - A) < ALLOWED_SIGMAS * std[:3]), (got_A - A, std)
    assert np.all(np.abs(got_b - b) < ALLOWED_SIGMAS * std[3]), (got_b - b, std)
    # the guess (identity, zero) was far outside those bounds
    assert np.abs(np.eye(3) - A).max() > 20 * std[:3].max() and np.abs(b).min() > 20 * std[3]


def test_linear_velocity_gain(scenario):
    # tilted and yawed so that every axis sees a share of the forward speed
    q_os = rf.rpy_degrees_to_quaternion(20, 15, 30)
    lever_arm = (0.2, 0.1, 0.3)
    gain = np.array([1.06, 0.94, 1.04])
    velocity = scenario.linear_velocity(rate=10, displacement=lever_arm, misalignment=q_os, gain=gain, std=0.02)
    problem, streams = diff_drive_problem(scenario)
    problem.add_sensor("DVL", rf.SensorType.LINEAR_VELOCITY)
    problem.set_sensor_displacement("DVL", lever_arm, fixed=True)
    problem.set_sensor_misalignment("DVL", q_os, fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "DVL_gain", [1, 1, 1])
    solve(problem, streams + [("DVL", velocity)])

    # z_i = gain_i v_S,i: a regression through the origin on the true sensor-frame speed,
    # with the encoders' speed noise (projected on the axis) added to the sensor's
    v_o, w_o = scenario.body_twist_at(velocity.t)
    R_os = sim.quat_to_rot(q_os)
    v_s = (v_o + np.cross(w_o, lever_arm)) @ R_os
    got = problem.get_parameter("DVL_gain")
    for i in range(3):
        sigma = math.hypot(0.02, R_os[0, i] * ENCODER_SPEED_STD)
        (std,) = regression_std(v_s[:, i : i + 1], sigma)
        assert abs(got[i] - gain[i]) < ALLOWED_SIGMAS * std < abs(1.0 - gain[i]), (i, got[i], std)
    np.testing.assert_array_equal(problem.get_parameter("DVL_bias"), [0, 0, 0])  # not enabled: nominal


def test_feature_pose(scenario):
    camera = dict(displacement=(0.2, 0.0, 0.3), misalignment=rf.rpy_degrees_to_quaternion(0, 10, 0))
    readings = scenario.feature_pose(rate=10, max_range=4.0, std_position=0.01, std_orientation=0.01, **camera)
    one = readings.ids == 0
    marker = sim.Readings(readings.t[one], readings.z[one], readings.cov, None, "marker")
    true_position = scenario.default_feature_positions()[0]
    true_orientation = scenario.default_feature_orientations()[0]
    guess_position = true_position + [0.3, -0.2, 0.1]
    guess_orientation = sim.quat_mul(true_orientation, rf.rpy_degrees_to_quaternion(5, -4, 8))

    problem, streams = diff_drive_problem(scenario, gps=True)
    problem.add_sensor("Cam", rf.SensorType.FIXED_FEATURE_POSE)
    problem.set_sensor_displacement("Cam", camera["displacement"], fixed=True)
    problem.set_sensor_misalignment("Cam", camera["misalignment"], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Cam_Fposition", guess_position)
    problem.add_parameter(rf.ParameterType.QUATERNION, "Cam_Forientation", guess_orientation)
    solve(problem, streams + [("Cam", marker)])

    # The marker is seen len(marker) times at 1 cm / 0.01 rad; what limits it is where the
    # robot is: the 1 Hz GPS fixes (2 cm) pin the trajectory to 2 cm/sqrt(30) = 4 mm per
    # axis, and its heading to a few mrad. We allow 2 cm and 0.01 rad (0.6 degrees).
    assert len(marker) > 100
    assert np.linalg.norm(problem.get_parameter("Cam_Fposition") - true_position) < 0.02
    assert rotation_angle(problem.get_parameter("Cam_Forientation"), true_orientation) < 0.01
    assert rotation_angle(guess_orientation, true_orientation) > 0.15


@pytest.mark.parametrize("with_elevation", [True, False])
def test_range_bearing_feature_positions(scenario, with_elevation):
    # a lidar 0.3 m up, one logical sensor per landmark, all sharing the lidar's placement
    lever_arm = (0.1, 0.0, 0.3)
    readings = scenario.range_bearing(with_elevation=with_elevation, rate=10, displacement=lever_arm, max_range=4.0)
    truth = scenario.default_feature_positions()
    problem, streams = diff_drive_problem(scenario, gps=True)
    landmarks = [i for i in range(len(truth)) if np.sum(readings.ids == i) > 50]
    assert len(landmarks) >= 4
    rng = np.random.default_rng(7)
    guesses = {}
    for n, i in enumerate(landmarks):
        name = f"LM{i}"
        problem.add_sensor(name, rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
        if n == 0:
            problem.set_sensor_displacement(name, lever_arm, fixed=True)
            first = name
        else:
            problem.share_geometric_parameters(name, first)
        # a guess half a metre off, as from a rough first sighting
        guesses[i] = truth[i] + rng.uniform(-0.5, 0.5, 3)
        problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, f"{name}_Fposition", guesses[i])
        seen = readings.ids == i
        streams.append((name, sim.Readings(readings.t[seen], readings.z[seen], readings.cov, None, name)))
    solve(problem, streams)

    # Across the ground: one sighting places a landmark 1-4 m away to 2 cm in range and
    # 0.01 rad * 4 m = 4 cm across, averaged over > 50 sightings to < 6 mm; the robot's own
    # position, from the GPS, is known to ~4 mm per axis. We allow 1 cm.
    # In height (spatial form only; a level planar scanner does not see it): the elevation
    # is read from the robot's tilt, which only the planar constraints hold (roll and pitch
    # rates of sigma 0.01 rad/s: a random walk of 0.01 * 0.02 * sqrt(1500) = 8 mrad over the
    # run, i.e. 3 cm at 4 m). We allow 3 cm.
    for i in landmarks:
        error = problem.get_parameter(f"LM{i}_Fposition") - truth[i]
        assert np.linalg.norm(error[:2]) < 0.01, (i, error)
        if with_elevation:
            assert abs(error[2]) < 0.03, (i, error)
        else:
            # not observed at all: Levenberg-Marquardt leaves it where it started
            assert problem.get_parameter(f"LM{i}_Fposition")[2] == pytest.approx(guesses[i][2], abs=1e-9)
        assert np.linalg.norm(guesses[i][:2] - truth[i][:2]) > 0.05


def test_orientation_sensor_misalignment(scenario):
    true_misalignment = rf.rpy_degrees_to_quaternion(4, -3, 8)
    ahrs = scenario.absolute_orientation(rate=10, misalignment=true_misalignment, std=0.005)
    problem, streams = diff_drive_problem(scenario, gps=True)
    problem.add_sensor("AHRS", rf.SensorType.ABSOLUTE_ORIENTATION)
    problem.set_sensor_misalignment("AHRS", [1, 0, 0, 0], fixed=False)
    solve(problem, streams + [("AHRS", ahrs)])

    # q_WS = q (x) q_OS: 300 readings at 0.005 rad average to 3e-4 rad; the robot's heading
    # (from encoders and GPS) and its tilt (held by the first pose and the planar
    # constraints) are known to a few mrad. We allow 0.01 rad (0.6 degrees) of a 9.8 degree
    # misalignment.
    got = problem.get_parameter("AHRS_misalignment")
    assert rotation_angle(got, true_misalignment) < 0.01
    assert rotation_angle([1, 0, 0, 0], true_misalignment) > 0.15


def test_gyroscope_misalignment_on_a_tumbling_body():
    # a planar robot turns about one axis only, which leaves the mount's rotation about it
    # free; a body turning about every axis shows all three
    tumbling = TumblingScenario(duration=DURATION, seed=4)
    true_misalignment = rf.rpy_degrees_to_quaternion(6, -4, 9)
    gyro = tumbling.gyroscope(rate=50, misalignment=true_misalignment, std=0.005)
    problem = rf.FusionProblem(solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    problem.add_sensor("VO", rf.SensorType.GENERIC_ODOMETER, master=True)
    problem.add_sensor("Gyro", rf.SensorType.ANGULAR_VELOCITY)
    problem.set_sensor_misalignment("Gyro", [1, 0, 0, 0], fixed=False)
    solve(problem, [("VO", tumbling.odometer(std_v=0.02, std_w=0.01)), ("Gyro", gyro)])

    # linearized, w_S = R_OS^T w + noise gives w_S - w = [w]x delta: a regression on the
    # cross-product matrices of the true rate, with the gyro's and the odometer's rate noise
    _, w = tumbling.body_twist_at(gyro.t)
    design = np.concatenate([[[0, -c, b], [c, 0, -a], [-b, a, 0]] for a, b, c in w])
    std = regression_std(design, math.hypot(0.005, 0.01)).max()
    got = problem.get_parameter("Gyro_misalignment")
    assert rotation_angle(got, true_misalignment) < ALLOWED_SIGMAS * std * math.sqrt(3)
    assert rotation_angle([1, 0, 0, 0], true_misalignment) > 20 * std
