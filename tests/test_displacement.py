"""DISPLACEMENT (relative-pose odometry): readings made here from the
simulator's ground truth (the sensor frame's pose at consecutive reading times, composed by
hand) calibrate the wheel radius and baseline without any absolute sensor; the first reading is
the reference, a non-unit quaternion is refused naming the sensor and time."""

import numpy as np
import pytest
import roamfree as rf
from roamfree import sim

TRUE_R, TRUE_L = 0.159, 0.545
CAM_DISPLACEMENT = np.array([0.2, -0.1, 0.4])


def _rot(q):
    return sim.quat_to_rot(np.asarray(q))


def _vo_readings(scenario, rate=10.0, std_p=0.002, std_theta=0.002, seed=5):
    """Relative poses of a camera at CAM_DISPLACEMENT between consecutive frames."""
    rng = np.random.default_rng(seed)
    times = scenario.reading_times(rate)
    poses = [scenario.pose_at(t) for t in times]
    readings = []
    for a, b in zip(poses[:-1], poses[1:]):
        ra, rb = _rot(a[3:]), _rot(b[3:])
        pa, pb = a[:3] + ra @ CAM_DISPLACEMENT, b[:3] + rb @ CAM_DISPLACEMENT
        dp = ra.T @ (pb - pa) + rng.standard_normal(3) * std_p
        dq = sim.quat_mul(sim.quat_conj(np.asarray(a[3:])), np.asarray(b[3:]))
        noise = rng.standard_normal(3) * std_theta
        angle = np.linalg.norm(noise)
        dq = sim.quat_mul(dq, np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * noise / max(angle, 1e-300)]))
        readings.append(np.concatenate([dp, dq]))
    # the first frame is the reference: its "reading" is the identity
    readings.insert(0, np.array([0, 0, 0, 1.0, 0, 0, 0]))
    cov = np.diag([std_p**2] * 3 + [std_theta**2] * 3)
    return times, np.array(readings), cov


def test_relative_pose_odometry_calibrates_wheel_radius_and_baseline_without_absolute_sensors():
    scenario = sim.DiffDriveScenario(duration=60.0, r=TRUE_R, L=TRUE_L, seed=2)
    RF = rf.FusionProblem(t0=scenario.t0, solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.150], fixed=False)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.500], fixed=False)
    RF.add_sensor("VO", type=rf.SensorType.DISPLACEMENT)
    RF.set_sensor_displacement("VO", CAM_DISPLACEMENT)
    enc = scenario.encoders()
    for t, z in zip(enc.t, enc.z):
        RF.add_measurement("Odo", t, z, enc.cov)
    times, z, cov = _vo_readings(scenario)
    results = [RF.add_measurement("VO", t, zi, cov) for t, zi in zip(times, z)]
    assert results[0] == rf.MeasurementStatus.REJECTED and results[0].reason is rf.RejectReason.RELATIVE_REFERENCE
    assert all(r == rf.MeasurementStatus.ATTACHED for r in results[1:])
    # each edge spans the poses nearest to the previous and the current frame
    assert results[1].pose_times == pytest.approx((times[0], times[1]))
    RF.estimate(iterations=30)
    # 600 frames with 2 mm / 2 mrad noise over ~20 m of travel: r to ~0.1 mm, L to ~0.5 mm
    assert abs(RF.get_parameter("Odo_r")[0] - TRUE_R) < 0.5e-3
    assert abs(RF.get_parameter("Odo_L")[0] - TRUE_L) < 2e-3
    counts = RF.get_counts("VO")
    assert counts["attached"] == len(times) - 1 and counts["rejected"] == 1


def test_a_non_unit_quaternion_in_a_displacement_reading_is_refused_naming_sensor_and_time():
    RF = rf.FusionProblem(t0=0.0)
    RF.add_sensor("Odo", type=rf.SensorType.GENERIC_ODOMETER, master=True)
    RF.add_sensor("VO", type=rf.SensorType.DISPLACEMENT)
    for bad in ([0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 2.0, 0, 0, 0]):
        with pytest.raises(ValueError, match=r"VO.*t=1\.5.*quaternion"):
            RF.add_measurement("VO", 1.5, bad, np.eye(6) * 1e-4)
    assert RF.get_counts("VO") == {"attached": 0, "waiting": 0, "rejected": 0, "rejected_reasons": {}}
