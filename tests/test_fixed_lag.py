"""The online fixed-lag smoother: marginalized, not dropped, poses;
readings in any order; readings older than the window rejected with that reason; concurrent
readers while estimating; memory bounded by the window.

References: the simulator's ground truth, and the batch estimate of the same readings (the
smoother must stay close to it: it differs only through the fixed linearization points of the
marginal priors).
"""

import math
import threading
import time

import numpy as np
import pytest
import roamfree as rf
from roamfree import sim

TRUE_R, TRUE_L = 0.159, 0.545
GPS_ARM = (0.3, 0.0, 0.0)


def _problem(lag, keep_history=True, solver=rf.SolverMethod.GAUSS_NEWTON):
    RF = rf.FusionProblem(fixed_lag_length=lag, t0=0.0, solver=solver, keep_history=keep_history)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [TRUE_R], fixed=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [TRUE_L], fixed=True)
    RF.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    RF.set_sensor_displacement("GPS", GPS_ARM)
    return RF


def _stream(scenario):
    """All readings, time-ordered: (sensor, t, z, cov)."""
    enc, gps = scenario.encoders(), scenario.gps(displacement=GPS_ARM, std=0.02)
    items = [("Odo", t, z, enc.cov) for t, z in zip(enc.t, enc.z)]
    items += [("GPS", t, z, gps.cov) for t, z in zip(gps.t, gps.z)]
    return sorted(items, key=lambda i: (i[1], i[0] != "Odo"))


@pytest.fixture(scope="module")
def scenario():
    return sim.DiffDriveScenario(duration=60.0, r=TRUE_R, L=TRUE_L, seed=4)


def test_fixed_lag_stays_close_to_batch_and_to_the_truth_with_a_bounded_window(scenario):
    stream = _stream(scenario)
    batch = _problem(None, solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    for item in stream:
        batch.add_measurement(*item)
    batch.estimate(iterations=20)

    online = _problem(10.0)
    window_sizes = []
    next_estimate = 1.0
    for item in stream:
        online.add_measurement(*item)
        if item[1] >= next_estimate:  # estimate once per second of data, 5 GN iterations
            online.estimate(iterations=5)
            window_sizes.append(len(online.get_window()[0]))
            next_estimate += 1.0
    online.estimate(iterations=5)
    assert online.marginalizations > 0 and online.window_start == pytest.approx(50.0, abs=0.03)
    # the window holds 10 s of 50 Hz poses, never more
    assert max(window_sizes) <= 10.0 * 50 + 2
    t_window, x_window = online.get_window()
    t_batch, x_batch = batch.get_trajectory()
    in_window = np.isin(np.round(t_batch, 6), np.round(t_window, 6))
    gap = np.linalg.norm(x_window[:, :3] - x_batch[in_window, :3], axis=1)
    # same readings, same model: the smoother's window is within a few mm of batch
    assert gap.max() < 0.01, gap.max()
    # and the whole online trajectory (history + window) tracks the ground truth
    t_all, x_all = online.get_trajectory()
    truth = scenario.ground_truth()
    assert np.allclose(t_all, truth.t)
    error = np.linalg.norm(x_all[:, :3] - truth.poses[:, :3], axis=1)
    assert np.sqrt(np.mean(error**2)) < 0.03 and error.max() < 0.08


def test_readings_older_than_the_window_are_rejected_with_that_reason(scenario):
    RF = _problem(2.0)
    for item in _stream(scenario)[:400]:
        RF.add_measurement(*item)
    assert RF.window_start == -np.inf, "readings only insert: the estimate cycle slides the window"
    RF.estimate(iterations=1)
    start = RF.window_start
    assert start > 0
    late = RF.add_measurement("GPS", start - 0.5, [0.0, 0.0, 0.0], [4e-4] * 3)
    assert late == rf.MeasurementStatus.REJECTED and late.reason is rf.RejectReason.OLDER_THAN_WINDOW
    assert RF.get_counts("GPS")["rejected_reasons"] == {late.reason: 1}
    # inside the window an old GPS fix still attaches to its past pose
    ok = RF.add_measurement("GPS", start + 0.5, [0.0, 0.0, 0.0], [4e-4] * 3)
    assert ok == rf.MeasurementStatus.ATTACHED


def test_shuffled_readings_give_the_same_estimate_as_sorted(scenario):
    stream = _stream(scenario)[:1500]
    rng = np.random.default_rng(0)
    sorted_problem, shuffled_problem = _problem(None), _problem(None)
    for item in stream:
        sorted_problem.add_measurement(*item)
    # the master's readings keep their order (they create the poses); the GPS fixes arrive
    # shuffled, many before the pose they need exists
    odo = [i for i in stream if i[0] == "Odo"]
    gps = [i for i in stream if i[0] == "GPS"]
    order = rng.permutation(len(odo) + len(gps))
    merged = odo + gps
    odo_iter = iter(odo)
    for k in order:
        item = merged[k]
        if item[0] == "GPS":
            shuffled_problem.add_measurement(*item)
        else:
            shuffled_problem.add_measurement(*next(odo_iter))
    for p in (sorted_problem, shuffled_problem):
        p.estimate(iterations=5)
    assert shuffled_problem.get_counts("GPS")["attached"] == len(gps)
    a, b = sorted_problem.get_trajectory()[1], shuffled_problem.get_trajectory()[1]
    assert np.abs(a - b).max() < 1e-8


def test_four_threads_add_readings_while_a_loop_estimates_and_every_reading_is_accounted_for(scenario):
    RF = _problem(5.0, keep_history=False)
    stream = _stream(scenario)[:2000]
    odo = [i for i in stream if i[0] == "Odo"]
    gps = [i for i in stream if i[0] == "GPS"]
    # the master's readings come in order from one thread; three more threads send GPS fixes
    # (one of them each third fix), all racing the estimator
    chunks = [odo, gps[0::3], gps[1::3], gps[2::3]]
    errors = []

    def feed(items):
        try:
            for item in items:
                RF.add_measurement(*item)
                time.sleep(0)
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=feed, args=(c,)) for c in chunks]
    for th in threads:
        th.start()
    estimates = 0
    while any(th.is_alive() for th in threads):
        RF.estimate(iterations=2)
        estimates += 1
        time.sleep(0.01)
    for th in threads:
        th.join()
    RF.estimate(iterations=2)
    assert not errors, errors
    assert estimates > 1
    counts = RF.counts
    odo_total = sum(counts["Odo"][k] for k in ("attached", "waiting", "rejected"))
    gps_total = sum(counts["GPS"][k] for k in ("attached", "waiting", "rejected"))
    assert odo_total == len(odo) and counts["Odo"]["attached"] == len(odo)
    assert gps_total == len(gps)
    # a GPS fix is only lost to the window if its thread fell more than 5 s behind
    assert set(counts["GPS"]["rejected_reasons"]) <= {rf.RejectReason.OLDER_THAN_WINDOW}


def test_a_disabled_sensor_leaves_the_cost_and_comes_back_when_re_enabled(scenario):
    stream = _stream(scenario)[:1000]
    RF = _problem(None)
    for item in stream:
        RF.add_measurement(*item)
    # a GPS fix 3 m off: with the GPS disabled it has no effect at all
    RF.add_measurement("GPS", 10.0, [3.0, 3.0, 0.0], [1e-4] * 3)
    RF.set_sensor_enabled("GPS", False)
    RF.estimate(iterations=5)
    without_gps = RF.get_trajectory()[1].copy()
    edges_without = RF.stats.edges
    RF.set_sensor_enabled("GPS", True)
    RF.estimate(iterations=5)
    assert RF.stats.edges == edges_without + RF.get_counts("GPS")["attached"]
    with_gps = RF.get_trajectory()[1]
    # dead reckoning with the true r, L stays near the truth; the bad fix drags it when enabled
    truth = scenario.ground_truth().poses[: len(without_gps)]
    err_without = np.linalg.norm(without_gps[:, :3] - truth[:, :3], axis=1).max()
    err_with = np.linalg.norm(with_gps[:, :3] - truth[:, :3], axis=1).max()
    assert err_without < 0.2 < err_with, (err_without, err_with)
    with pytest.raises(KeyError, match="nope"):
        RF.set_sensor_enabled("nope", False)


def _tangent_error(estimate, truth):
    """[p̂ − p (world), log(q⁻¹ q̂) (body)]: the error in the tangent the covariance is given in."""
    dp = estimate[:3] - truth[:3]
    q = sim.quat_mul(sim.quat_conj(truth[3:]), estimate[3:])
    q = q if q[0] >= 0 else -q
    n = np.linalg.norm(q[1:])
    dtheta = np.zeros(3) if n < 1e-15 else 2 * np.arctan2(n, q[0]) * q[1:] / n
    return np.concatenate([dp, dtheta])


def test_fixed_lag_covariance_is_consistent_over_monte_carlo_runs():
    """Average NEES of the newest pose over independent runs of the nonlinear robot through a
    5 s window (marginal priors included) — on the planar degrees of freedom x, y, yaw, where
    the simulator's noise is what the model says: near 3. (The simulated robot is exactly
    planar, while the model grants z, roll and pitch the no-slip constraints' σ = 0.01: there
    the reported covariance is conservative by construction, and the 6-D NEES comes out near
    3.4 rather than 6.) With 24 runs the mean of chi-square(3) samples has a standard deviation
    of 3·√(2/(3·24)) = 0.5."""
    planar = [0, 1, 5]
    nees = []
    for seed in range(24):
        scenario = sim.DiffDriveScenario(duration=12.0, r=TRUE_R, L=TRUE_L, seed=100 + seed)
        RF = _problem(5.0)
        next_estimate = 1.0
        for item in _stream(scenario):
            if item[1] > next_estimate:
                RF.estimate(iterations=3)
                next_estimate += 1.0
            RF.add_measurement(*item)
        RF.estimate(iterations=5)
        t_newest, x = RF.get_newest_pose()
        P = RF.get_pose_covariance(t_newest)[np.ix_(planar, planar)]
        e = _tangent_error(x, scenario.pose_at(t_newest))[planar]
        nees.append(e @ np.linalg.solve(P, e))
    mean = float(np.mean(nees))
    assert 3 - 1.5 < mean < 3 + 1.5, (mean, nees)


def test_samples_of_a_time_varying_parameter_leave_the_window_with_the_poses():
    scenario = sim.DiffDriveScenario(duration=60.0, r=TRUE_R, L=TRUE_L, seed=2)
    RF = _problem(5.0, keep_history=False)
    RF.add_sensor("Gyro", type=rf.SensorType.ANGULAR_VELOCITY)
    RF.add_parameter(
        rf.ParameterType.EUCLIDEAN_3D,
        "Gyro_bias",
        [0, 0, 0],
        fixed=False,
        time=rf.TimeDependency.LIMITED_BANDWIDTH,
        bandwidth=0.5,
        a=2,
        process=rf.ProcessModel.RANDOM_WALK,
        process_cov=[1e-6] * 3,
    )
    gyro = scenario.gyroscope(rate=10.0, std=0.005, bias=(0.0, 0.0, 0.02))
    items = _stream(scenario) + [("Gyro", t, z, gyro.cov) for t, z in zip(gyro.t, gyro.z)]
    items.sort(key=lambda i: (i[1], i[0] != "Odo"))
    sample_counts = []
    next_estimate = 1.0
    for item in items:
        if item[1] > next_estimate:
            RF.estimate(iterations=3)
            times = RF.get_parameter_samples("Gyro_bias")[0]
            sample_counts.append(len(times))
            start = RF.window_start
            if start > 3.0:
                # samples are 1 s apart (t_k = k) and the support of sample k is t_k ± a Δ (a = 2,
                # Δ = 1 s): the oldest a reading at or after the window start can still weigh is
                # the first k with t_k + 2 ≥ start; older ones were marginalized, none newer
                assert times.min() == math.ceil(start - 2.0), (start, times.min())
            next_estimate += 1.0
        RF.add_measurement(*item)
    # one sample a second (bandwidth 0.5 Hz): a 5 s window reaches ~5 + 2a of them, never 60
    assert max(sample_counts) <= 5 + 2 * 2 + 2, sample_counts
    times, _ = RF.get_parameter_samples("Gyro_bias")
    assert times.min() >= RF.window_start - 3.0
    # the marginalized samples' information is kept: the constant true bias is known well
    assert RF.get_parameter("Gyro_bias", 55.0)[2] == pytest.approx(0.02, abs=0.003)
