"""Exact timing: an order-0 reading evaluated at its own timestamp by
interpolation between the bracketing poses, and a sensor latency estimated like any calibration
parameter. GPS fixes are made here from the simulator's exact ground truth at off-tick times,
stamped 50 ms late."""

import numpy as np
import pytest
import roamfree as rf
from roamfree import sim

TRUE_R, TRUE_L = 0.159, 0.545
ARM = np.array([0.3, 0.0, 0.0])
LATENCY = 0.05


def _late_gps(scenario, rate=10.0, std=0.01, seed=3):
    rng = np.random.default_rng(seed)
    # true measurement times between encoder ticks (7 ms after one), stamped LATENCY late
    t_true = np.arange(1.0, scenario.t_end - 1.0, 1.0 / rate) + 0.007
    poses = scenario.pose_at(t_true)
    z = [p[:3] + sim.quat_to_rot(p[3:]) @ ARM + rng.standard_normal(3) * std for p in poses]
    return t_true + LATENCY, np.array(z), std


def _problem(scenario, stamps, z, std, mode):
    RF = rf.FusionProblem(t0=scenario.t0, solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [TRUE_R], fixed=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [TRUE_L], fixed=True)
    RF.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    RF.set_sensor_displacement("GPS", ARM)
    if mode == "interpolate":
        RF.set_sensor_timing("GPS", "INTERPOLATE")
    elif mode == "delay":
        RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "GPS_delay", [0.0], fixed=False)
    enc = scenario.encoders()
    for t, zi in zip(enc.t, enc.z):
        RF.add_measurement("Odo", t, zi, enc.cov)
    for t, zi in zip(stamps, z):
        assert RF.add_measurement("GPS", t, zi, [std**2] * 3) == rf.MeasurementStatus.ATTACHED
    RF.estimate(iterations=20)
    return RF


def test_a_gps_latency_is_estimated_and_the_trajectory_improves():
    scenario = sim.DiffDriveScenario(duration=60.0, r=TRUE_R, L=TRUE_L, seed=6)
    stamps, z, std = _late_gps(scenario)
    truth = scenario.ground_truth()
    errors = {}
    for mode in ("nearest", "interpolate", "delay"):
        RF = _problem(scenario, stamps, z, std, mode)
        _, X = RF.get_trajectory()
        errors[mode] = np.sqrt(np.mean(np.sum((X[:, :3] - truth.poses[:, :3]) ** 2, axis=1)))
        if mode == "delay":
            delay = RF.get_parameter("GPS_delay")[0]
    # ~600 fixes of 1 cm while moving at ~0.5 m/s: the latency to about a millisecond
    assert delay == pytest.approx(LATENCY, abs=3e-3), delay
    # 50 ms at ~0.5 m/s is 2.5 cm of lag that only the estimated latency removes
    assert errors["delay"] < 0.5 * errors["interpolate"], errors
    assert errors["delay"] < 0.5 * errors["nearest"], errors


def test_interpolation_removes_the_snapping_error_of_off_tick_readings():
    scenario = sim.DiffDriveScenario(duration=30.0, r=TRUE_R, L=TRUE_L, seed=7)
    stamps, z, std = _late_gps(scenario, std=0.002)
    stamps = stamps - LATENCY  # no latency: just off-tick (7 ms after a tick, 13 ms before the next)
    truth = scenario.ground_truth()
    rmse = {}
    for mode in ("nearest", "interpolate"):
        _, X = _problem(scenario, stamps, z, std, mode).get_trajectory()
        rmse[mode] = np.sqrt(np.mean(np.sum((X[:, :3] - truth.poses[:, :3]) ** 2, axis=1)))
    # snapping moves each fix by up to 7 ms of motion (~3.5 mm): well above the 2 mm noise
    assert rmse["interpolate"] < 0.6 * rmse["nearest"], rmse
    with pytest.raises(ValueError, match="GPS"):
        _problem(scenario, stamps[:1], z[:1], std, "nearest").set_sensor_timing("GPS", "SOMETIMES")
