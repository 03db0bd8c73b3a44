"""Time-varying parameters through the Python API (the paper's section 4.2): a slowly turning
sensor misalignment tracked by a limited-bandwidth QUATERNION parameter where a constant one
cannot follow it; sample bookkeeping, values at a time, priors, process models, sharing, and the
bad inputs of the new arguments.

Ground truth is the simulator's (`roamfree.sim`): the readings of the turning sensor are made
here from the true body twist, through a misalignment whose yaw is a known function of time.
"""

import math

import numpy as np
import pytest
import roamfree as rf
from conftest import encoder_gps_events, feed, new_encoder_gps_problem
from roamfree import sim

TRUE_R, TRUE_L = 0.159, 0.545
LASER_DISPLACEMENT = np.array([0.75, 0.25, 0.0])
DURATION = 120.0


def yaw_deg(t):
    """The laser's true yaw: 90° turning by ±8° with a 100 s period (0.01 Hz)."""
    return 90.0 + 8.0 * math.sin(2 * math.pi * 0.01 * t)


def _laser_readings(scenario, rate=10.0, std_v=0.02, std_w=0.01):
    """GENERIC_ODOMETER readings of a laser whose misalignment turns with yaw_deg(t)."""
    rng = np.random.default_rng(42)
    times = scenario.reading_times(rate)
    z = []
    for t in times:
        v, w = scenario.twist_at(t)
        v_o = np.array([v, 0.0, 0.0])
        w_o = np.array([0.0, 0.0, w])
        psi = math.radians(yaw_deg(t))
        r_os = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
        v_s = r_os.T @ (v_o + np.cross(w_o, LASER_DISPLACEMENT))
        w_s = r_os.T @ w_o
        noise = rng.standard_normal(6) * np.array([std_v] * 3 + [std_w] * 3)
        z.append(np.concatenate([v_s, w_s]) + noise)
    cov = np.diag([std_v**2] * 3 + [std_w**2] * 3)
    return times, np.array(z), cov


def _problem(scenario, misalignment_time):
    RF = new_encoder_gps_problem(r=TRUE_R, L=TRUE_L, fixed=True)
    RF.add_sensor("Laser", type=rf.SensorType.GENERIC_ODOMETER)
    RF.set_sensor_displacement("Laser", LASER_DISPLACEMENT, fixed=True)
    guess = rf.rpy_degrees_to_quaternion(0, 0, 85.0)
    if misalignment_time == rf.TimeDependency.CONSTANT:
        RF.set_sensor_misalignment("Laser", guess, fixed=False)
    else:
        RF.add_parameter(
            rf.ParameterType.QUATERNION,
            "Laser_misalignment",
            guess,
            fixed=False,
            time=misalignment_time,
            bandwidth=0.05,
            a=3,
        )
    feed(RF, encoder_gps_events(scenario))
    times, z, cov = _laser_readings(scenario)
    for t, zi in zip(times, z):
        RF.add_measurement("Laser", t, zi, cov)
    RF.estimate(iterations=30)
    return RF


def _yaw_of(q):
    w, x, y, z = q
    return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


@pytest.fixture(scope="module")
def scenario():
    return sim.DiffDriveScenario(duration=DURATION, r=TRUE_R, L=TRUE_L, seed=3)


def test_limited_bandwidth_quaternion_tracks_a_turning_misalignment_and_a_constant_cannot(scenario):
    lb = _problem(scenario, rf.TimeDependency.LIMITED_BANDWIDTH)
    const = _problem(scenario, rf.TimeDependency.CONSTANT)
    # away from the ends, where the kernel has samples on both sides
    ts = np.arange(20.0, DURATION - 20.0, 1.0)
    truth = np.array([yaw_deg(t) for t in ts])
    lb_err = np.array([_yaw_of(lb.get_parameter("Laser_misalignment", t)) for t in ts]) - truth
    const_err = np.array([_yaw_of(const.get_parameter("Laser_misalignment"))] * len(ts)) - truth
    lb_rms, const_rms = np.sqrt(np.mean(lb_err**2)), np.sqrt(np.mean(const_err**2))
    # the constant misses the ±8° swing: RMS ≥ 8/√2 · (fraction of the swing in the range)
    assert const_rms > 4.0, const_rms
    # the limited-bandwidth parameter follows it: the noise of ~1200 laser readings per 10 s
    # sample gives a yaw spread well below a degree; allow 1°
    assert lb_rms < 1.0, (lb_rms, lb_err)
    times, values = lb.get_parameter_samples("Laser_misalignment")
    assert np.all(np.diff(times) == pytest.approx(10.0))  # bandwidth 0.05 Hz → a sample every 10 s
    assert values.shape == (len(times), 4)
    assert np.allclose(np.linalg.norm(values, axis=1), 1.0)


def _linear_problem(**kwargs):
    """A master odometer and a GPS; parameter 'P' 1-D, time-varying, read by nothing."""
    RF = rf.FusionProblem(t0=0.0)
    RF.add_sensor("Odo", type=rf.SensorType.GENERIC_ODOMETER, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "P", [1.0], **kwargs)
    return RF


def test_priors_pull_a_time_varying_parameter_and_samples_appear_where_needed():
    RF = _linear_problem(time=rf.TimeDependency.LINEAR_INTERPOLATION, spacing=1.0)
    for k in range(1, 21):
        RF.add_measurement("Odo", 0.1 * k, [0.5, 0, 0, 0, 0, 0], [1e-4] * 6)
    RF.add_prior("P", [3.0], [0.01], t=0.0)
    RF.add_prior("P", [5.0], [0.01], t=1.0)
    RF.estimate(iterations=5)
    times, values = RF.get_parameter_samples("P")
    assert list(times) == [0.0, 1.0]
    assert RF.get_parameter("P", 0.0) == pytest.approx([3.0])
    assert RF.get_parameter("P", 0.5) == pytest.approx([4.0])  # linear between the samples
    with pytest.raises(ValueError, match="'P'.*time"):
        RF.get_parameter("P")  # a time-varying parameter needs t
    with pytest.raises(ValueError, match="'P'.*time"):
        RF.add_prior("P", [1.0], [1.0])


def test_random_walk_ties_samples_and_gauss_markov_pulls_towards_the_mean():
    for process, kwargs, check in [
        # a very stiff walk: both samples end between the priors' values, nearly equal
        (rf.ProcessModel.RANDOM_WALK, {"process_cov": [1e-8]}, lambda a, b: abs(a - b) < 1e-3 and 3.0 < a < 5.0),
        # a Gauss-Markov process around the initial value 1 with a tiny stationary spread (its
        # first sample starts in the stationary distribution): the samples stay near 1 against
        # weak priors at 3 and 5
        (
            rf.ProcessModel.GAUSS_MARKOV,
            {"process_cov": [1e-6], "tau": 5.0},
            lambda a, b: abs(a - 1) < 0.01 and abs(b - 1) < 0.01,
        ),
    ]:
        RF = _linear_problem(time=rf.TimeDependency.LINEAR_INTERPOLATION, spacing=1.0, process=process, **kwargs)
        for k in range(1, 21):
            RF.add_measurement("Odo", 0.1 * k, [0.5, 0, 0, 0, 0, 0], [1e-4] * 6)
        variance = 1.0 if process == rf.ProcessModel.GAUSS_MARKOV else 0.01
        RF.add_prior("P", [3.0], [variance], t=0.0)
        RF.add_prior("P", [5.0], [variance], t=1.0)
        RF.estimate(iterations=5)
        a, b = RF.get_parameter("P", 0.0)[0], RF.get_parameter("P", 1.0)[0]
        assert check(a, b), (process, a, b)


def test_share_parameter_makes_two_names_one_parameter():
    RF = rf.FusionProblem(t0=0.0)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.15], fixed=False)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.5])
    RF.share_parameter("Odo_r", "wheel_radius")
    RF.set_parameter("wheel_radius", [0.2])
    assert RF.get_parameter("Odo_r") == pytest.approx([0.2])
    RF.add_measurement("Odo", 0.1, [1.0, 1.0], [1e-4, 1e-4])
    with pytest.raises(ValueError, match="Odo_r"):
        RF.share_parameter("Odo_L", "Odo_r")  # already read by an edge


@pytest.mark.parametrize(
    "kwargs, culprit",
    [
        ({"time": "SOMETIMES"}, "SOMETIMES"),
        ({"time": rf.TimeDependency.LIMITED_BANDWIDTH}, "bandwidth"),
        ({"time": rf.TimeDependency.LIMITED_BANDWIDTH, "bandwidth": -1.0}, "bandwidth"),
        ({"time": rf.TimeDependency.LIMITED_BANDWIDTH, "bandwidth": 0.1, "a": 0}, "kernel size"),
        ({"time": rf.TimeDependency.LINEAR_INTERPOLATION}, "spacing"),
        ({"time": rf.TimeDependency.LINEAR_INTERPOLATION, "spacing": float("nan")}, "spacing"),
        (
            {"time": rf.TimeDependency.LINEAR_INTERPOLATION, "spacing": 1.0, "process": rf.ProcessModel.RANDOM_WALK},
            "process_cov",
        ),
        (
            {
                "time": rf.TimeDependency.LINEAR_INTERPOLATION,
                "spacing": 1.0,
                "process": rf.ProcessModel.RANDOM_WALK,
                "process_cov": [[-1.0]],
            },
            "covariance",
        ),
        (
            {
                "time": rf.TimeDependency.LINEAR_INTERPOLATION,
                "spacing": 1.0,
                "process": rf.ProcessModel.GAUSS_MARKOV,
                "process_cov": [1.0],
            },
            "tau",
        ),
        ({"process": rf.ProcessModel.RANDOM_WALK, "process_cov": [1.0]}, "time-varying"),
    ],
)
def test_bad_time_dependency_arguments_raise_naming_the_parameter_and_change_nothing(kwargs, culprit):
    RF = rf.FusionProblem(t0=0.0)
    RF.add_sensor("Odo", type=rf.SensorType.GENERIC_ODOMETER, master=True)
    before = sorted(RF.parameters)
    with pytest.raises(ValueError, match=culprit) as info:
        RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Bias", [0.0], **kwargs)
    assert "Bias" in str(info.value)
    assert sorted(RF.parameters) == before


def _drift(t):
    """The gyroscope's true z bias: a 0.02 Hz sine of 0.02 rad/s around 0.01 rad/s."""
    return 0.01 + 0.02 * np.sin(2 * np.pi * 0.02 * t)


def _gyro_problem(scenario, time_dependency):
    RF = new_encoder_gps_problem(r=TRUE_R, L=TRUE_L, fixed=True)
    RF.add_sensor("Gyro", type=rf.SensorType.ANGULAR_VELOCITY)
    if time_dependency == rf.TimeDependency.CONSTANT:
        RF.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Gyro_bias", [0, 0, 0], fixed=False)
    else:
        RF.add_parameter(
            rf.ParameterType.EUCLIDEAN_3D,
            "Gyro_bias",
            [0, 0, 0],
            fixed=False,
            time=time_dependency,
            bandwidth=0.05,
            a=3,
        )
    feed(RF, encoder_gps_events(scenario))
    gyro = scenario.gyroscope(rate=10.0, std=0.005)
    for t, z in zip(gyro.t, gyro.z):
        RF.add_measurement("Gyro", t, z + np.array([0.0, 0.0, _drift(t)]), gyro.cov)
    RF.estimate(iterations=20)
    return RF


def test_limited_bandwidth_gyroscope_bias_tracks_a_slow_drift_and_a_constant_cannot(scenario):
    """A gyroscope bias drifting as a 0.02 Hz sine is tracked by a limited-bandwidth
    parameter to well within the gyroscope noise (σ = 0.005 rad/s); a constant bias cannot."""
    lb = _gyro_problem(scenario, rf.TimeDependency.LIMITED_BANDWIDTH)
    const = _gyro_problem(scenario, rf.TimeDependency.CONSTANT)
    ts = np.arange(15.0, DURATION - 15.0, 0.5)
    truth = _drift(ts)
    lb_err = np.array([lb.get_parameter("Gyro_bias", t)[2] for t in ts]) - truth
    const_err = const.get_parameter("Gyro_bias")[2] - truth
    lb_rms, const_rms = np.sqrt(np.mean(lb_err**2)), np.sqrt(np.mean(const_err**2))
    noise = 0.005
    # the constant can only sit at the mean: its error is the sine itself (RMS ≈ 0.02/√2)
    assert const_rms > 2 * noise, const_rms
    # the bias is observed against the encoders' yaw rate, whose noise (0.05 rad/s per wheel at
    # 50 Hz: ~0.02 rad/s of ω_z per reading) dominates: ~0.02/√500 per 10 s sample, plus the
    # gyroscope's 0.005/√100, plus the Lanczos smoothing of the sine; seen: 0.0019 rad/s
    assert lb_rms < noise / 2, lb_rms


def test_a_pose_prior_anchors_a_free_first_pose_and_a_parameter_prior_pulls_a_constant():
    RF = rf.FusionProblem(t0=0.0, x0=[0, 0, 0, 1, 0, 0, 0], x0_fixed=False)
    RF.add_sensor("Odo", type=rf.SensorType.GENERIC_ODOMETER, master=True)
    for k in range(1, 11):
        RF.add_measurement("Odo", 0.1 * k, [1.0, 0, 0, 0, 0, 0], [1e-4] * 6)
    q = rf.rpy_degrees_to_quaternion(0, 0, 90)
    assert RF.add_pose_prior(0.02, [2.0, 3.0, 0.0, *q], [1e-6] * 6) == 0.0  # the nearest node
    RF.estimate(iterations=5)
    t, X = RF.get_trajectory()
    assert X[0, :3] == pytest.approx([2.0, 3.0, 0.0], abs=1e-4)
    # heading +y: after 1 s at 1 m/s forward the robot is 1 m further along y
    assert X[-1, :3] == pytest.approx([2.0, 4.0, 0.0], abs=1e-3)
    # a prior on a parameter pulls it to its value where no reading says otherwise
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "spare", [0.0], fixed=False)
    RF.add_prior("spare", [0.7], [1e-4])
    RF.estimate(iterations=3)
    assert RF.get_parameter("spare") == pytest.approx([0.7], abs=1e-9)
    with pytest.raises(ValueError, match="pose prior"):
        RF.add_pose_prior(0.0, [0, 0, 0, 0, 0, 0, 0], [1e-6] * 6)
