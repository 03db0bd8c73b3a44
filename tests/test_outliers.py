"""Outlier rejection (the paper's section 2.1): Mahalanobis gating of new readings, and the consensus
check that takes a disagreeing sensor's edges out — the paper's wheel-slip case: the encoders
read 30 % fast for 2 s while laser odometry and a gyroscope are right. With consensus the
position error stays within a few centimetres of the ground truth; without it, it does not;
the report names the disabled edges."""

import numpy as np
import pytest
import roamfree as rf
from roamfree import sim

TRUE_R, TRUE_L = 0.159, 0.545
SLIP = (20.0, 22.0)


def _slipping_run(consensus, duration=40.0):
    scenario = sim.DiffDriveScenario(duration=duration, r=TRUE_R, L=TRUE_L, seed=8)
    enc = scenario.encoders()
    laser = scenario.odometer(rate=50.0, displacement=(0.3, 0.0, 0.2), std_v=0.02, std_w=0.01, name="laser")
    gyro = scenario.gyroscope(rate=50.0, std=0.005)
    RF = rf.FusionProblem(fixed_lag_length=5.0, t0=scenario.t0, solver=rf.SolverMethod.GAUSS_NEWTON)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [TRUE_R], fixed=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [TRUE_L], fixed=True)
    RF.add_sensor("Laser", type=rf.SensorType.GENERIC_ODOMETER)
    RF.set_sensor_displacement("Laser", [0.3, 0.0, 0.2])
    RF.add_sensor("Gyro", type=rf.SensorType.ANGULAR_VELOCITY)
    if consensus:
        RF.set_consensus("Odo", 25.0)
    items = [("Odo", t, z * (1.3 if SLIP[0] <= t < SLIP[1] else 1.0), enc.cov) for t, z in zip(enc.t, enc.z)]
    items += [("Laser", t, z, laser.cov) for t, z in zip(laser.t, laser.z)]
    items += [("Gyro", t, z, gyro.cov) for t, z in zip(gyro.t, gyro.z)]
    items.sort(key=lambda i: (i[1], i[0] != "Odo"))
    next_estimate = 0.5
    for item in items:
        # estimate at 2 Hz, once every sensor's readings up to that time are in (an edge newer
        # than what the other sensors have said cannot be checked against them)
        if item[1] > next_estimate:
            RF.estimate(iterations=3)
            next_estimate += 0.5
        RF.add_measurement(*item)
    RF.estimate(iterations=3)
    t, X = RF.get_trajectory()
    truth = scenario.ground_truth()
    error = np.linalg.norm(X[:, :3] - truth.poses[: len(X), :3], axis=1)
    return RF, t, error


def test_consensus_rejects_slipping_encoders_and_reports_what_it_disabled():
    with_check, t, err_with = _slipping_run(consensus=True)
    _, _, err_without = _slipping_run(consensus=False)
    after = t >= SLIP[1]
    # 2 s at ~0.5 m/s read 30 % fast: the encoders (the most precise speed sensor here) drag
    # the estimate by a large part of 0.3 m unless their slipping edges are taken out
    assert err_without[after].max() > 0.15, err_without[after].max()
    assert err_with.max() < 0.05, err_with.max()
    report = with_check.get_consensus_report()
    disabled = {round(e["t"], 3) for e in report if e["disabled"] and e["sensor"] == "Odo"}
    slipping = {round(x, 3) for x in t if SLIP[0] <= x < SLIP[1]}
    # nearly every slipping reading was named and taken out, and few others (the first
    # slipping interval may still agree within noise at low speed)
    assert len(disabled & slipping) > 0.9 * len(slipping), (len(disabled & slipping), len(slipping))
    assert len(disabled - slipping) < 0.05 * len(slipping), sorted(disabled - slipping)[:10]


def test_the_mahalanobis_gate_rejects_a_wild_gps_fix_and_keeps_good_ones():
    scenario = sim.DiffDriveScenario(duration=10.0, r=TRUE_R, L=TRUE_L, seed=1)
    enc, gps = scenario.encoders(), scenario.gps(displacement=(0.3, 0, 0), std=0.02)
    RF = rf.FusionProblem(t0=0.0)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [TRUE_R], fixed=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [TRUE_L], fixed=True)
    RF.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    RF.set_sensor_displacement("GPS", [0.3, 0, 0])
    # 0.2 m of GPS noise budget at 3 dims, 99.9 %: chi2 = 16.27; the dead reckoning with the
    # true r, L over 10 s stays well inside it
    RF.set_gate("GPS", 16.27)
    for t, z in zip(enc.t, enc.z):
        RF.add_measurement("Odo", t, z, enc.cov)
    results = [RF.add_measurement("GPS", t, z, [0.05**2] * 3) for t, z in zip(gps.t, gps.z)]
    assert all(r == rf.MeasurementStatus.ATTACHED for r in results)
    wild = RF.add_measurement("GPS", 5.0, gps.z[4] + [3.0, 0.0, 0.0], [0.05**2] * 3)
    assert wild == rf.MeasurementStatus.REJECTED and wild.reason is rf.RejectReason.GATED
    assert RF.get_counts("GPS")["rejected_reasons"] == {wild.reason: 1}
    with pytest.raises(ValueError, match="GPS"):
        RF.set_gate("GPS", -1.0)
    with pytest.raises(ValueError, match="Odo"):
        RF.set_consensus("Odo", float("nan"))
