"""The paper's listing-style Python API (its listings 1-6), checked from the outside.

What is checked, and against what:

* the names and call shapes of listings 1-6 work as written in the paper (``FusionProblem`` /
  ``ROAMFREE``, ``add_sensor``, ``set_sensor_displacement``, ``set_sensor_misalignment`` in
  degrees or as a quaternion, ``add_parameter`` / ``get_parameter`` / ``set_parameter_fixed``,
  ``share_geometric_parameters``, ``add_measurement``, ``estimate``, ``get_trajectory``,
  ``stats``); angles are checked against quaternions built here from axis-angle products;
* the graph-management rules (order 0 → nearest pose, earlier on a tie; order 1 → the
  bracketing interval; newer readings wait, then attach; stale master readings are rejected
  with a reason and counted), against timestamps chosen by hand;
* estimation with each logical sensor of point 6, against the simulator's ground truth:
  a ``GENERIC_ODOMETER`` master reproduces the true path, ``FIXED_FEATURE_POSITION`` readings
  locate the landmarks, a misaligned laser odometer recovers its 90° yaw, a shared lever arm
  is estimated through a sensor that has readings. Every tolerance is derived from the
  simulated noise (or a closed-form discretization bound) in the test that uses it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import roamfree as rf
from conftest import (
    GPS,
    GPS_LEVER_ARM,
    MASTER,
    TRUE_L,
    TRUE_R,
    Event,
    encoder_gps_events,
    feed,
    new_encoder_gps_problem,
    position_errors,
    time_ordered,
)
from roamfree import sim

LM = rf.SolverMethod.LEVENBERG_MARQUARDT
GN = rf.SolverMethod.GAUSS_NEWTON


# ---------------------------------------------------------------------------
# Independent quaternion arithmetic (w, x, y, z), Hamilton convention
# ---------------------------------------------------------------------------


def hamilton(a, b):
    """a ⊗ b, in the scalar/vector form."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    w = a[0] * b[0] - a[1:] @ b[1:]
    v = a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])
    return np.concatenate([[w], v])


def axis_angle(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    half = math.radians(degrees) / 2
    return np.concatenate([[math.cos(half)], math.sin(half) * axis])


def conjugate(q):
    return np.asarray(q, float) * np.array([1, -1, -1, -1])


def rotation_vector_between(q_from, q_to):
    """The body-frame rotation vector δ with q_to = q_from ⊗ exp(δ) (radians)."""
    d = hamilton(conjugate(q_from), q_to)
    if d[0] < 0:
        d = -d
    s = np.linalg.norm(d[1:])
    if s == 0:
        return np.zeros(3)
    return 2 * math.atan2(s, d[0]) * d[1:] / s


def rotate(q, v):
    return hamilton(hamilton(q, np.concatenate([[0.0], v])), conjugate(q))[1:]


def assert_same_rotation(q, expected, atol=1e-12):
    """Quaternions q and -q are the same rotation."""
    q, expected = np.asarray(q, float), np.asarray(expected, float)
    sign = 1.0 if q @ expected >= 0 else -1.0
    np.testing.assert_allclose(sign * q, expected, atol=atol)


def yaw_of(pose):
    return 2 * math.atan2(pose[6], pose[3])


def wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


# ---------------------------------------------------------------------------
# Names and construction (listing 1)
# ---------------------------------------------------------------------------


def test_roamfree_is_the_paper_name_of_fusion_problem():
    assert rf.ROAMFREE is rf.FusionProblem


def test_listing_style_construction_starts_with_the_first_pose():
    x0 = [1.0, 2.0, 0.5, math.cos(0.3), 0.0, 0.0, math.sin(0.3)]
    problem = rf.ROAMFREE(fixed_lag_length=None, t0=12.5, x0=x0, solver=rf.SolverMethod.GAUSS_NEWTON)
    times, poses = problem.get_trajectory()
    np.testing.assert_array_equal(times, [12.5])
    np.testing.assert_allclose(poses, [x0], atol=1e-15)
    assert problem.get_newest_pose()[0] == 12.5
    assert problem.stats is None
    assert problem.sensors == {}


def test_solver_methods_and_sensor_types_are_the_paper_names():
    # the paper's three solvers, the incremental one for online updates, and Powell's dogleg
    assert {m.name for m in rf.SolverMethod} == {"GAUSS_NEWTON", "LEVENBERG_MARQUARDT", "DOGLEG", "PCG", "INCREMENTAL"}
    assert {"DIFF_DRIVE_KINEMATIC", "GENERIC_ODOMETER", "ABSOLUTE_POSITION", "FIXED_FEATURE_POSITION"} <= {
        t.name for t in rf.SensorType
    }
    assert {"EUCLIDEAN_1D", "EUCLIDEAN_3D", "QUATERNION"} <= {p.name for p in rf.ParameterType}


# ---------------------------------------------------------------------------
# Sensor geometry (listings 2-4)
# ---------------------------------------------------------------------------


def test_new_sensor_has_zero_displacement_and_identity_misalignment_both_fixed():
    problem = rf.FusionProblem()
    problem.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    assert problem.sensors == {"Odo": rf.SensorType.DIFF_DRIVE_KINEMATIC}
    np.testing.assert_array_equal(problem.get_parameter("Odo_displacement"), [0, 0, 0])
    np.testing.assert_array_equal(problem.get_parameter("Odo_misalignment"), [1, 0, 0, 0])
    assert problem.is_parameter_fixed("Odo_displacement")
    assert problem.is_parameter_fixed("Odo_misalignment")


def test_set_sensor_displacement_sets_value_and_fixed_flag():
    problem = rf.FusionProblem()
    problem.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    problem.set_sensor_displacement("GPS", [0.3, 0.0, 0.5], fixed=True)
    np.testing.assert_array_equal(problem.get_parameter("GPS_displacement"), [0.3, 0.0, 0.5])
    assert problem.is_parameter_fixed("GPS_displacement")
    problem.set_sensor_displacement("GPS", [0.25, -0.1, 0.4], fixed=False)
    np.testing.assert_array_equal(problem.get_parameter("GPS_displacement"), [0.25, -0.1, 0.4])
    assert not problem.is_parameter_fixed("GPS_displacement")


@pytest.mark.parametrize(
    "roll, pitch, yaw, expected",
    [
        (0, 0, 90, (math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4))),
        (90, 0, 0, (math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0)),
        (0, 90, 0, (math.cos(math.pi / 4), 0, math.sin(math.pi / 4), 0)),
        (0, 0, 180, (0, 0, 0, 1)),
        (0, 0, -45, (math.cos(math.pi / 8), 0, 0, -math.sin(math.pi / 8))),
        # R = Rz(yaw) Ry(pitch) Rx(roll): the roll is applied first, in the sensor frame
        (30, -20, 120, None),
        (-170, 60, 45, None),
    ],
)
def test_misalignment_in_degrees_is_roll_pitch_yaw(roll, pitch, yaw, expected):
    if expected is None:
        expected = hamilton(
            hamilton(axis_angle([0, 0, 1], yaw), axis_angle([0, 1, 0], pitch)), axis_angle([1, 0, 0], roll)
        )
    problem = rf.FusionProblem()
    problem.add_sensor("Hokuyo_left", type=rf.SensorType.GENERIC_ODOMETER)
    problem.set_sensor_misalignment("Hokuyo_left", [roll, pitch, yaw], fixed=False)
    assert_same_rotation(problem.get_parameter("Hokuyo_left_misalignment"), expected)
    assert not problem.is_parameter_fixed("Hokuyo_left_misalignment")
    assert_same_rotation(rf.rpy_degrees_to_quaternion(roll, pitch, yaw), expected)


def test_yaw_90_misalignment_turns_sensor_x_axis_onto_robot_y_axis():
    """The laser of listing 3 'looks to the left': v_O = R_OS v_S maps x_S to y_O."""
    problem = rf.FusionProblem()
    problem.add_sensor("Hokuyo_left", type=rf.SensorType.GENERIC_ODOMETER)
    problem.set_sensor_misalignment("Hokuyo_left", [0.0, 0.0, 90.0])
    q = problem.get_parameter("Hokuyo_left_misalignment")
    np.testing.assert_allclose(rotate(q, [1, 0, 0]), [0, 1, 0], atol=1e-12)


def test_misalignment_as_quaternion_is_w_x_y_z():
    problem = rf.FusionProblem()
    problem.add_sensor("Cam", type=rf.SensorType.FIXED_FEATURE_POSITION)
    problem.set_sensor_misalignment("Cam", [1, 0, 0, 0], fixed=False)
    np.testing.assert_array_equal(problem.get_parameter("Cam_misalignment"), [1, 0, 0, 0])
    assert not problem.is_parameter_fixed("Cam_misalignment")
    q = axis_angle([1, 2, 3], 40)
    problem.set_sensor_misalignment("Cam", q, fixed=True)
    np.testing.assert_allclose(problem.get_parameter("Cam_misalignment"), q, atol=1e-15)
    assert problem.is_parameter_fixed("Cam_misalignment")


def test_typed_in_quaternion_close_to_unit_is_normalized():
    problem = rf.FusionProblem()
    problem.add_sensor("Cam", type=rf.SensorType.FIXED_FEATURE_POSITION)
    problem.set_sensor_misalignment("Cam", [0.7071, 0, 0, 0.7071])
    q = problem.get_parameter("Cam_misalignment")
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
    assert_same_rotation(q, axis_angle([0, 0, 1], 90))


# ---------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------


def test_add_and_get_parameter_returns_numpy_arrays():
    problem = rf.FusionProblem()
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.15], fixed=False)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "FM_5_Fposition", [1.0, -2.0, 0.5], fixed=True)
    problem.add_parameter(rf.ParameterType.QUATERNION, "Cam_extra", [0, 1, 0, 0], fixed=True)
    r = problem.get_parameter("Odo_r")
    assert isinstance(r, np.ndarray) and r.dtype == np.float64 and r.shape == (1,)
    np.testing.assert_array_equal(r, [0.15])
    np.testing.assert_array_equal(problem.get_parameter("FM_5_Fposition"), [1.0, -2.0, 0.5])
    np.testing.assert_array_equal(problem.get_parameter("Cam_extra"), [0, 1, 0, 0])
    assert not problem.is_parameter_fixed("Odo_r")
    assert problem.is_parameter_fixed("FM_5_Fposition")
    problem.set_parameter("Odo_r", [0.155])
    np.testing.assert_array_equal(problem.get_parameter("Odo_r"), [0.155])
    assert set(problem.parameters) == {"Odo_r", "FM_5_Fposition", "Cam_extra"}


def test_returned_parameter_is_a_copy():
    problem = rf.FusionProblem()
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.15])
    problem.get_parameter("Odo_r")[0] = 99.0
    np.testing.assert_array_equal(problem.get_parameter("Odo_r"), [0.15])


def test_fixed_parameter_does_not_move_and_freed_one_does(short_scenario):
    problem = new_encoder_gps_problem()
    problem.set_parameter_fixed("Odo_r", True)
    assert problem.is_parameter_fixed("Odo_r") and not problem.is_parameter_fixed("Odo_L")
    feed(problem, encoder_gps_events(short_scenario))
    problem.estimate(iterations=50)
    np.testing.assert_array_equal(problem.get_parameter("Odo_r"), [0.150])
    assert abs(problem.get_parameter("Odo_L")[0] - 0.500) > 1e-3, "the free baseline should have moved"

    problem.set_parameter_fixed("Odo_r", False)
    assert not problem.is_parameter_fixed("Odo_r")
    problem.estimate(iterations=50)
    # same accuracy as the calibration suite asks of the full demo (1 mm)
    assert abs(problem.get_parameter("Odo_r")[0] - TRUE_R) < 1e-3


# ---------------------------------------------------------------------------
# Sharing geometric parameters (listing 4)
# ---------------------------------------------------------------------------


def test_shared_sensors_read_and_write_the_same_displacement_and_misalignment():
    problem = rf.FusionProblem()
    problem.add_sensor("Camera", type=rf.SensorType.FIXED_FEATURE_POSITION)
    problem.set_sensor_displacement("Camera", [0.2, 0.0, 0.4], fixed=True)
    problem.set_sensor_misalignment("Camera", [0, 0, 30], fixed=False)
    problem.add_sensor("FM_5", type=rf.SensorType.FIXED_FEATURE_POSITION)
    problem.share_geometric_parameters("FM_5", "Camera")
    np.testing.assert_array_equal(problem.get_parameter("FM_5_displacement"), [0.2, 0.0, 0.4])
    np.testing.assert_array_equal(
        problem.get_parameter("FM_5_misalignment"), problem.get_parameter("Camera_misalignment")
    )
    assert problem.is_parameter_fixed("FM_5_displacement")
    assert not problem.is_parameter_fixed("FM_5_misalignment")

    # writing through either name changes the one shared variable
    problem.set_sensor_displacement("FM_5", [0.1, 0.1, 0.1], fixed=False)
    np.testing.assert_array_equal(problem.get_parameter("Camera_displacement"), [0.1, 0.1, 0.1])
    assert not problem.is_parameter_fixed("Camera_displacement")
    problem.set_sensor_misalignment("Camera", [1, 0, 0, 0])
    np.testing.assert_array_equal(problem.get_parameter("FM_5_misalignment"), [1, 0, 0, 0])


def _lever_arm_problem(scenario, share_before_readings=True):
    """Encoders (true r, L) and a 5 Hz GPS whose lever arm is the shared, free displacement
    of a sensor 'Antenna' that never has readings of its own."""
    problem = rf.FusionProblem(t0=0.0, solver=LM)
    problem.add_sensor(MASTER, type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [TRUE_R], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [TRUE_L], fixed=True)
    problem.add_sensor("Antenna", type=rf.SensorType.ABSOLUTE_POSITION)
    problem.set_sensor_displacement("Antenna", [0.0, 0.0, 0.0], fixed=False)
    problem.add_sensor(GPS, type=rf.SensorType.ABSOLUTE_POSITION)
    events = time_ordered([(MASTER, scenario.encoders()), (GPS, scenario.gps(rate=5.0, displacement=GPS_LEVER_ARM))])
    if share_before_readings:
        problem.share_geometric_parameters(GPS, "Antenna")
        feed(problem, events)
    else:
        feed(problem, events)
        problem.share_geometric_parameters(GPS, "Antenna")
    return problem


def test_estimating_a_shared_displacement_through_one_sensor_moves_the_other(demo_scenario):
    """300 fixes at 2 cm while the robot turns determine a 0.3 m lever arm to a few mm in x, y;
    its z is only separated from the robot's height through the 0.01 m/s vertical-speed
    constraint, so we allow 2 cm (against a start 0.3 m away)."""
    problem = _lever_arm_problem(demo_scenario)
    problem.estimate(iterations=50)
    antenna = problem.get_parameter("Antenna_displacement")
    np.testing.assert_array_equal(problem.get_parameter("GPS_displacement"), antenna)
    np.testing.assert_allclose(antenna, GPS_LEVER_ARM, atol=0.02)


def test_sharing_after_readings_is_refused_or_applies_to_them(short_scenario):
    """Readings attached before ``share_geometric_parameters`` must not keep a private,
    now-unnamed copy of the lever arm: either the call is refused (the problem unchanged), or
    the result is the same as sharing first."""
    shared_first = _lever_arm_problem(short_scenario, share_before_readings=True)
    try:
        shared_late = _lever_arm_problem(short_scenario, share_before_readings=False)
    except ValueError as refusal:
        assert GPS in str(refusal)
        return
    shared_first.estimate(iterations=50)
    shared_late.estimate(iterations=50)
    np.testing.assert_allclose(
        shared_late.get_parameter("Antenna_displacement"), shared_first.get_parameter("Antenna_displacement"), atol=1e-6
    )
    np.testing.assert_allclose(shared_late.get_trajectory()[1], shared_first.get_trajectory()[1], atol=1e-6)


# ---------------------------------------------------------------------------
# Graph management: attachment rules (point 7)
# ---------------------------------------------------------------------------

MASTER_TIMES = (0.25, 0.5, 0.75)  # binary-exact, so ties are exact ties
WHEELS = [1.0, 1.0]  # rad/s: straight ahead at r = 0.1 m → 0.1 m/s
WHEEL_VAR = [1e-2, 1e-2]


def _small_problem():
    """A master with poses at t0 = 0 and MASTER_TIMES, an order-0 'GPS', an order-1 'VO'."""
    problem = rf.FusionProblem(t0=0.0, solver=LM)
    problem.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.1], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.5], fixed=True)
    problem.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    problem.add_sensor("VO", type=rf.SensorType.GENERIC_ODOMETER)
    previous = 0.0
    for t in MASTER_TIMES:
        result = problem.add_measurement("Odo", t, WHEELS, WHEEL_VAR)
        assert result == rf.MeasurementStatus.ATTACHED
        assert result.pose_times == (previous, t)
        previous = t
    return problem


def _gps_z(t):
    return [0.1 * t, 0.0, 0.0]


VO_Z = [0.1, 0, 0, 0, 0, 0]
VO_VAR = [1e-4] * 6


def test_master_readings_create_poses_at_their_timestamps():
    problem = _small_problem()
    times, poses = problem.get_trajectory()
    np.testing.assert_array_equal(times, (0.0,) + MASTER_TIMES)
    # the initial guess integrates the wheel speeds: 0.1 m/s straight ahead
    np.testing.assert_allclose(poses[:, 0], 0.1 * times, atol=1e-12)
    np.testing.assert_allclose(poses[:, 1:3], 0.0, atol=1e-12)
    assert problem.get_counts("Odo") == {"attached": 3, "waiting": 0, "rejected": 0, "rejected_reasons": {}}


@pytest.mark.parametrize(
    "t, expected_pose",
    [
        (0.0, 0.0),
        (0.1, 0.0),
        (0.125, 0.0),  # tie between 0 and 0.25 → the earlier
        (0.25, 0.25),
        (0.3, 0.25),
        (0.375, 0.25),  # tie → earlier
        (0.4, 0.5),
        (0.5, 0.5),
        (0.7, 0.75),
        (0.75, 0.75),
    ],
)
def test_order_0_reading_attaches_to_nearest_pose_earlier_on_tie(t, expected_pose):
    problem = _small_problem()
    result = problem.add_measurement("GPS", t, _gps_z(t), [1e-4] * 3)
    assert result == rf.MeasurementStatus.ATTACHED
    assert result.status is rf.MeasurementStatus.ATTACHED and result.reason is None
    assert result.pose_times == (expected_pose,)


@pytest.mark.parametrize(
    "t, expected_interval",
    [
        (0.0, (0.0, 0.25)),  # at the first pose: the first interval
        (0.1, (0.0, 0.25)),
        (0.25, (0.0, 0.25)),  # intervals are (t_{k-1}, t_k]
        (0.26, (0.25, 0.5)),
        (0.5, (0.25, 0.5)),
        (0.6, (0.5, 0.75)),
        (0.75, (0.5, 0.75)),
    ],
)
def test_order_1_reading_attaches_to_bracketing_interval(t, expected_interval):
    problem = _small_problem()
    result = problem.add_measurement("VO", t, VO_Z, VO_VAR)
    assert result == rf.MeasurementStatus.ATTACHED
    assert result.pose_times == expected_interval


@pytest.mark.parametrize("sensor, z, var", [("GPS", _gps_z(1.6), [1e-4] * 3), ("VO", VO_Z, VO_VAR)])
def test_reading_newer_than_newest_pose_waits_then_attaches(sensor, z, var):
    problem = _small_problem()
    result = problem.add_measurement(sensor, 1.6, z, var)
    assert result == rf.MeasurementStatus.WAITING
    assert result.pose_times == () and result.reason is None
    assert problem.get_counts(sensor) == {"attached": 0, "waiting": 1, "rejected": 0, "rejected_reasons": {}}

    for t in (1.25, 1.5):  # poses before 1.6: still not newer than the reading
        problem.add_measurement("Odo", t, WHEELS, WHEEL_VAR)
        assert problem.get_counts(sensor)["waiting"] == 1

    problem.add_measurement("Odo", 1.75, WHEELS, WHEEL_VAR)
    # the pose it needs exists now; the estimate cycle attaches it, not the master's reading
    assert problem.get_counts(sensor)["waiting"] == 1
    problem.estimate(iterations=10)
    assert problem.get_counts(sensor) == {"attached": 1, "waiting": 0, "rejected": 0, "rejected_reasons": {}}
    assert problem.stats.edges == 3 + 3 + 1


@pytest.mark.parametrize(
    "sensor, z, var, direct_poses",
    [
        ("GPS", [0.17, 0.01, 0.0], [1e-4] * 3, (1.5,)),
        ("VO", [0.12, 0, 0, 0, 0, 0.05], VO_VAR, (1.5, 1.75)),
    ],
)
def test_deferred_reading_is_attached_as_if_it_had_come_late(sensor, z, var, direct_poses):
    """A reading that waited ends up attached to the same poses as the same reading added after
    those poses exist (whose pose_times we see): both problems give the same estimate."""
    deferred, direct = _small_problem(), _small_problem()
    assert deferred.add_measurement(sensor, 1.6, z, var) == rf.MeasurementStatus.WAITING
    for problem in (deferred, direct):
        for t in (1.0, 1.25, 1.5, 1.75):
            problem.add_measurement("Odo", t, WHEELS, WHEEL_VAR)
    result = direct.add_measurement(sensor, 1.6, z, var)
    assert result.pose_times == direct_poses
    deferred.estimate(iterations=20)
    direct.estimate(iterations=20)
    assert deferred.counts == direct.counts
    np.testing.assert_allclose(deferred.get_trajectory()[1], direct.get_trajectory()[1], atol=1e-12)


@pytest.mark.parametrize("t", [0.75, 0.5, 0.0])
def test_master_reading_not_newer_than_newest_pose_is_rejected_with_reason(t):
    problem = _small_problem()
    before = problem.get_trajectory()
    result = problem.add_measurement("Odo", t, WHEELS, WHEEL_VAR)
    assert result == rf.MeasurementStatus.REJECTED
    assert result != rf.MeasurementStatus.ATTACHED
    assert isinstance(result.reason, str) and result.reason
    assert result.pose_times == ()
    again = problem.add_measurement("Odo", t, WHEELS, WHEEL_VAR)
    assert again.reason == result.reason
    counts = problem.get_counts("Odo")
    assert counts["attached"] == 3 and counts["waiting"] == 0 and counts["rejected"] == 2
    assert counts["rejected_reasons"] == {result.reason: 2}
    np.testing.assert_array_equal(problem.get_trajectory()[0], before[0])
    np.testing.assert_array_equal(problem.get_trajectory()[1], before[1])


def test_measurement_result_compares_and_hashes_like_its_status():
    problem = _small_problem()
    result = problem.add_measurement("GPS", 0.3, _gps_z(0.3), [1e-4] * 3)
    assert result == rf.MeasurementStatus.ATTACHED and rf.MeasurementStatus.ATTACHED == result
    assert result == "ATTACHED"
    assert result != rf.MeasurementStatus.WAITING
    # equal objects must hash equal, or set/dict look-ups silently miss
    assert result in {rf.MeasurementStatus.ATTACHED}
    assert {rf.MeasurementStatus.ATTACHED: "kept"}.get(result) == "kept"


# ---------------------------------------------------------------------------
# Estimation results: newest pose, trajectory, statistics
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def solved_short_problem(short_scenario):
    """The standard problem on 20 s of readings, solved by LM from the paper's guesses."""
    problem = new_encoder_gps_problem()
    results = feed(problem, encoder_gps_events(short_scenario))
    pose = problem.estimate(iterations=50)
    return problem, results, pose


def test_estimate_returns_newest_pose_with_unit_quaternion(solved_short_problem, short_scenario):
    problem, _, pose = solved_short_problem
    assert isinstance(pose, np.ndarray) and pose.shape == (7,)
    assert np.linalg.norm(pose[3:]) == pytest.approx(1.0, abs=1e-12)
    t_newest, newest = problem.get_newest_pose()
    assert t_newest == short_scenario.t_end
    np.testing.assert_array_equal(newest, pose)
    np.testing.assert_array_equal(problem.get_trajectory()[1][-1], pose)
    # and it is the robot's pose: within a few cm of the truth (the calibration suite bounds it)
    truth = short_scenario.pose_at(t_newest)
    assert np.linalg.norm(pose[:3] - truth[:3]) < 0.05


def test_trajectory_is_one_pose_per_master_reading_sorted_by_time(solved_short_problem, short_scenario):
    problem, _, _ = solved_short_problem
    times, poses = problem.get_trajectory()
    encoder_times = short_scenario.encoders().t
    assert times.shape == (len(encoder_times) + 1,)
    assert poses.shape == (len(encoder_times) + 1, 7)
    np.testing.assert_array_equal(times, np.concatenate([[0.0], encoder_times]))
    assert np.all(np.diff(times) > 0)
    np.testing.assert_allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-12)


def test_every_reading_is_attached_and_counted(solved_short_problem, short_scenario):
    problem, results, _ = solved_short_problem
    assert all(r == rf.MeasurementStatus.ATTACHED for r in results)
    n_gps = len(short_scenario.gps())
    assert problem.get_counts(GPS) == {"attached": n_gps, "waiting": 0, "rejected": 0, "rejected_reasons": {}}
    assert problem.get_counts(MASTER)["attached"] == len(short_scenario.encoders())


def test_stats_describe_the_last_solve(solved_short_problem):
    problem, results, _ = solved_short_problem
    stats = problem.stats
    assert isinstance(stats, rf.SolveStats)
    assert stats.method == "LEVENBERG_MARQUARDT"
    assert 1 <= stats.iterations <= 50
    assert stats.termination in {"cost_converged", "step_converged"}
    assert stats.final_cost <= stats.initial_cost
    assert stats.seconds > 0
    assert stats.edges == sum(c["attached"] for c in problem.counts.values()) == len(results)
    n_poses = len(problem.get_trajectory()[0])
    # free: every pose but the fixed x0, and r and L; tangent: 6 per pose, 1 per scalar
    assert stats.free_variables == (n_poses - 1) + 2
    assert stats.tangent_dim == 6 * (n_poses - 1) + 2


def test_iteration_budget_is_respected(short_scenario):
    problem = new_encoder_gps_problem()
    feed(problem, encoder_gps_events(short_scenario))
    problem.estimate(iterations=2)
    assert problem.stats.iterations <= 2
    assert problem.stats.final_cost <= problem.stats.initial_cost


def test_edges_count_attached_readings_not_waiting_ones():
    problem = _small_problem()
    problem.add_measurement("GPS", 0.3, _gps_z(0.3), [1e-4] * 3)
    problem.add_measurement("GPS", 5.0, _gps_z(5.0), [1e-4] * 3)  # waits
    problem.estimate(iterations=5)
    assert problem.stats.edges == 3 + 1


def test_covariance_as_variances_equals_covariance_as_diagonal_matrix(short_scenario):
    as_variances, as_matrix = new_encoder_gps_problem(), new_encoder_gps_problem()
    for e in encoder_gps_events(short_scenario):
        variances = np.diag(e.cov)
        as_variances.add_measurement(e.sensor, e.t, e.z, list(variances))
        as_matrix.add_measurement(e.sensor, e.t, e.z, np.diag(variances))
    pose_v, pose_m = as_variances.estimate(iterations=30), as_matrix.estimate(iterations=30)
    np.testing.assert_allclose(pose_v, pose_m, atol=1e-12)
    np.testing.assert_allclose(as_variances.get_trajectory()[1], as_matrix.get_trajectory()[1], atol=1e-12)
    for name in ("Odo_r", "Odo_L"):
        np.testing.assert_allclose(as_variances.get_parameter(name), as_matrix.get_parameter(name), atol=1e-14)


# ---------------------------------------------------------------------------
# GENERIC_ODOMETER as the master
# ---------------------------------------------------------------------------


def _odometer_master_problem(readings, displacement, misalignment, x0):
    problem = rf.FusionProblem(fixed_lag_length=None, t0=0.0, x0=x0, solver=GN)
    problem.add_sensor("VO", type=rf.SensorType.GENERIC_ODOMETER, master=True)
    problem.set_sensor_displacement("VO", displacement, fixed=True)
    problem.set_sensor_misalignment("VO", misalignment, fixed=True)
    # a nominal covariance: with noise-free readings any positive one gives the same answer
    cov = np.diag([0.02**2] * 3 + [0.01**2] * 3)
    for t, z in zip(readings.t, readings.z):
        assert problem.add_measurement("VO", t, z, cov) == rf.MeasurementStatus.ATTACHED
    return problem


def _truth_seen_from(x0, truth):
    """Ground-truth poses re-expressed for a world whose origin pose is x0 (x0 ∘ truth)."""
    q0 = np.asarray(x0[3:], float)
    out = np.empty_like(truth)
    for i, pose in enumerate(truth):
        out[i, :3] = np.asarray(x0[:3]) + rotate(q0, pose[:3])
        out[i, 3:] = hamilton(q0, pose[3:])
    return out


@pytest.mark.parametrize(
    "displacement, misalignment, x0",
    [
        ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0, 0, 0, 1, 0, 0, 0)),
        ((0.4, 0.2, 0.1), tuple(axis_angle([0, 0, 1], 30)), (0, 0, 0, 1, 0, 0, 0)),
        ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (1.0, -2.0, 0.0) + tuple(axis_angle([0, 0, 1], 90))),
    ],
    ids=["centred", "lever-arm-and-yaw", "rotated-x0"],
)
def test_noise_free_odometer_master_reproduces_true_trajectory(demo_scenario, displacement, misalignment, x0):
    """At the encoder rate each odometer reading is the exact constant twist of its interval.
    The predictor integrates it with the midpoint rule, whose chord on an arc of turn w·dt is
    v·dt instead of v·dt·sinc(w·dt/2); the heading is exact. So every position error is at most
    the running sum of v_k dt (1 - sinc(w_k dt/2)) (triangle inequality), and the heading error
    is rounding only."""
    readings = demo_scenario.odometer(
        rate=demo_scenario.encoder_rate, displacement=displacement, misalignment=misalignment, std_v=0.0, std_w=0.0
    )
    problem = _odometer_master_problem(readings, displacement, misalignment, list(x0))
    problem.estimate(iterations=10)
    times, poses = problem.get_trajectory()
    np.testing.assert_array_equal(times, np.concatenate([[0.0], readings.t]))

    truth = _truth_seen_from(x0, demo_scenario.pose_at(times))
    v, w = demo_scenario.twist_at(readings.t)
    dt = demo_scenario.dt
    chord_error = np.abs(v) * dt * (1 - np.sinc(w * dt / 2 / np.pi))
    bound = np.concatenate([[0.0], np.cumsum(chord_error)])
    errors = np.linalg.norm(poses[:, :3] - truth[:, :3], axis=1)
    assert np.all(errors <= bound * 1.01 + 1e-9), f"worst excess {np.max(errors - bound):.3g} m"
    heading_errors = [wrap(yaw_of(p) - yaw_of(q)) for p, q in zip(poses, truth)]
    assert np.max(np.abs(heading_errors)) < 1e-9
    np.testing.assert_allclose(poses[:, 2], x0[2], atol=1e-9)


def test_noisy_odometer_master_stays_on_the_eight(demo_scenario):
    """Dead reckoning from 50 Hz odometry with the sim's default noise (0.02 m/s, 0.01 rad/s).
    The heading random walk after T = 60 s has σ_θ = 0.01·√(dt·T) ≈ 0.011 rad; the robot stays
    within ~3.5 m of its start, so a heading error displaces positions by ≲ 3σ_θ·7 m ≈ 0.23 m;
    the speed noise adds 3·0.02·√(dt·T) ≈ 0.07 m. We allow 0.3 m on a 5 m × 2 m eight."""
    readings = demo_scenario.odometer(rate=demo_scenario.encoder_rate)
    problem = _odometer_master_problem(readings, (0, 0, 0), (1, 0, 0, 0), [0, 0, 0, 1, 0, 0, 0])
    problem.estimate(iterations=10)
    assert position_errors(problem, demo_scenario).max() < 0.3


# ---------------------------------------------------------------------------
# FIXED_FEATURE_POSITION: landmarks located from a wrong guess
# ---------------------------------------------------------------------------

CAMERA_DISPLACEMENT = (0.2, 0.0, 0.3)
FEATURE_GUESS_OFFSET = np.array([0.5, -0.4, 0.3])  # 0.71 m off


def test_feature_positions_converge_to_true_landmarks():
    """Encoders (true r, L) and a camera seeing the sim's eight markers, one logical sensor per
    marker ('FM_<id>', sharing the camera's geometry, listing 4). Each marker is seen 179 to 300
    times at 1 cm noise, so what is left is the trajectory's own error (a few mm); we allow
    2 cm against a start 0.71 m away."""
    scenario = sim.DiffDriveScenario(duration=30.0, r=TRUE_R, L=TRUE_L, seed=3)
    features = scenario.features(displacement=CAMERA_DISPLACEMENT)
    true_positions = scenario.default_feature_positions()
    seen = sorted(set(features.ids.tolist()))
    assert len(seen) == len(true_positions)

    problem = rf.FusionProblem(t0=0.0, solver=LM)
    problem.add_sensor(MASTER, type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [TRUE_R], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [TRUE_L], fixed=True)
    problem.add_sensor("Camera", type=rf.SensorType.FIXED_FEATURE_POSITION)
    problem.set_sensor_displacement("Camera", CAMERA_DISPLACEMENT, fixed=True)
    for i in seen:
        problem.add_sensor(f"FM_{i}", type=rf.SensorType.FIXED_FEATURE_POSITION)
        guess = true_positions[i] + FEATURE_GUESS_OFFSET
        problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, f"FM_{i}_Fposition", guess, fixed=False)
        problem.share_geometric_parameters(f"FM_{i}", "Camera")

    events = time_ordered([(MASTER, scenario.encoders())])
    events += [Event(t, f"FM_{i}", z, features.cov) for t, i, z in zip(features.t, features.ids, features.z)]
    events.sort(key=lambda e: (e.t, e.sensor != MASTER))  # stable: the master first at a tick
    for result in feed(problem, events):
        assert result == rf.MeasurementStatus.ATTACHED

    problem.estimate(iterations=50)
    for i in seen:
        estimate = problem.get_parameter(f"FM_{i}_Fposition")
        assert np.linalg.norm(estimate - true_positions[i]) < 0.02, f"marker {i}: {estimate} vs {true_positions[i]}"


# ---------------------------------------------------------------------------
# A misaligned GENERIC_ODOMETER (listing 3): the laser's yaw is calibrated
# ---------------------------------------------------------------------------

LASER_DISPLACEMENT = (0.75, 0.25, 0.0)
LASER_TRUE_MISALIGNMENT = axis_angle([0, 0, 1], 90)


def test_laser_odometer_misalignment_recovers_90_degrees_from_80(demo_scenario):
    """Listing 3: the left Hokuyo at [0.75, 0.25, 0] looks to the left (yaw 90°); we start it
    at 80° and estimate it with the encoders (true r, L) as master.

    Tolerance from the noise: a small rotation δ of the sensor frame changes the predicted
    v_S by δ × v_S and ω_S by δ × ω_S, so with σ_v = 0.02 m/s, σ_ω = 0.01 rad/s the Fisher
    information of each component of δ is Σ|v_S,⊥|²/σ_v² + Σ|ω_S,⊥|²/σ_ω² over the readings
    (⊥: perpendicular to that axis). Computed from the noise-free readings this gives σ of
    about 0.06° (roll, pitch) and 0.09° (yaw); we allow 5σ per axis.
    """
    laser = demo_scenario.odometer(rate=10.0, displacement=LASER_DISPLACEMENT, misalignment=LASER_TRUE_MISALIGNMENT)
    clean = demo_scenario.odometer(
        rate=10.0, displacement=LASER_DISPLACEMENT, misalignment=LASER_TRUE_MISALIGNMENT, std_v=0.0, std_w=0.0
    )
    v, w = clean.z[:, :3], clean.z[:, 3:]
    information = np.array(
        [
            np.sum(np.delete(v, axis, 1) ** 2) / 0.02**2 + np.sum(np.delete(w, axis, 1) ** 2) / 0.01**2
            for axis in range(3)
        ]
    )
    sigma = 1 / np.sqrt(information)

    problem = rf.FusionProblem(fixed_lag_length=None, t0=0.0, solver=LM)
    problem.add_sensor(MASTER, type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [TRUE_R], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [TRUE_L], fixed=True)
    problem.add_sensor("Hokuyo_left", master=False, type=rf.SensorType.GENERIC_ODOMETER)
    problem.set_sensor_displacement("Hokuyo_left", list(LASER_DISPLACEMENT), fixed=True)
    problem.set_sensor_misalignment("Hokuyo_left", [0.0, 0.0, 80.0], fixed=False)
    for e in time_ordered([(MASTER, demo_scenario.encoders()), ("Hokuyo_left", laser)]):
        assert problem.add_measurement(e.sensor, e.t, e.z, e.cov) == rf.MeasurementStatus.ATTACHED
    problem.estimate(iterations=50)

    estimate = problem.get_parameter("Hokuyo_left_misalignment")
    error = rotation_vector_between(LASER_TRUE_MISALIGNMENT, estimate)
    assert np.all(np.abs(error) < 5 * sigma), f"error {np.degrees(error)}°, 5σ = {np.degrees(5 * sigma)}°"
    yaw = math.degrees(2 * math.atan2(estimate[3], estimate[0]))
    assert abs(yaw - 90.0) < 0.5
