"""Tests of the simulated readings of the sensor library (roamfree.sim.motion_sensors,
feature_sensors and the TumblingScenario) against references computed independently here, in
the style of test_sim.py: rotations by the quaternion sandwich product written below,
velocities and accelerations by finite differences of the exact poses, features reconstructed
back into the world.
"""

import math

import numpy as np
import pytest
from roamfree import sim
from roamfree.sim import TumblingScenario

# ---------------------------------------------------------------------------
# Independent references
# ---------------------------------------------------------------------------


def ref_qmul(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.concatenate([[a[0] * b[0] - a[1:] @ b[1:]], a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])])


def ref_conj(q):
    return np.asarray(q, float) * np.array([1, -1, -1, -1])


def ref_rotate(q, v):
    q = np.asarray(q, float) / np.linalg.norm(q)
    return ref_qmul(ref_qmul(q, np.concatenate([[0.0], v])), ref_conj(q))[1:]


def ref_rotate_inv(q, v):
    return ref_rotate(ref_conj(q), v)


def ref_log(q):
    """Rotation vector of a unit quaternion (shorter way round)."""
    q = np.asarray(q, float)
    if q[0] < 0:
        q = -q
    n = np.linalg.norm(q[1:])
    return np.zeros(3) if n < 1e-15 else 2 * math.atan2(n, q[0]) * q[1:] / n


def same_rotation(a, b, tol=1e-9):
    return np.linalg.norm(ref_log(ref_qmul(ref_conj(a), b))) < tol


def normalized(q):
    q = np.asarray(q, float)
    return q / np.linalg.norm(q)


S = np.array([0.3, -0.2, 0.25])
Q_OS = normalized([0.9, 0.2, -0.3, 0.25])


@pytest.fixture(scope="module")
def scen():
    return sim.DiffDriveScenario(duration=12.0, seed=5)


def sensor_point(scen, t, displacement=S):
    pose = scen.pose_at(t)
    return pose[:3] + ref_rotate(pose[3:], displacement)


def left_velocity(scen, t, displacement=S, h=1e-5):
    """World velocity of the sensor point at t from the left (inside the interval ending at t),
    by the second-order one-sided difference (3 p(t) - 4 p(t - h) + p(t - 2h)) / 2h."""
    p = [sensor_point(scen, t - k * h, displacement) for k in range(3)]
    return (3 * p[0] - 4 * p[1] + p[2]) / (2 * h)


def right_velocity(scen, t, displacement=S, h=1e-5):
    """... and from the right (the interval starting at t)."""
    p = [sensor_point(scen, t + k * h, displacement) for k in range(3)]
    return -(3 * p[0] - 4 * p[1] + p[2]) / (2 * h)


def yaw_rate(scen, t, h=1e-6):
    a, b = scen.pose_at(t - 2 * h), scen.pose_at(t - h)
    return math.remainder(2 * math.atan2(b[6], b[3]) - 2 * math.atan2(a[6], a[3]), 2 * math.pi) / h


def sample(readings, every=17):
    return list(zip(readings.t, readings.z))[::every]


# ---------------------------------------------------------------------------
# Absolute pose, orientation, velocity
# ---------------------------------------------------------------------------


def test_absolute_pose_noise_free_is_the_sensor_pose(scen):
    r = scen.absolute_pose(rate=10, displacement=S, misalignment=Q_OS, std_position=0, std_orientation=0)
    assert r.z.shape == (len(r.t), 7) and r.cov.shape == (6, 6)
    np.testing.assert_array_equal(r.t, scen.ground_truth().t[5::5])
    for t, z in sample(r):
        pose = scen.pose_at(t)
        np.testing.assert_allclose(z[:3], sensor_point(scen, t), atol=1e-12)
        assert same_rotation(z[3:], ref_qmul(pose[3:], Q_OS)) and z[3] >= 0


def test_orientation_noise_is_a_right_perturbation_of_the_stated_size(scen):
    std = 0.02
    clean = scen.absolute_orientation(rate=50, misalignment=Q_OS, std=0.0, name="ahrs")
    noisy = scen.absolute_orientation(rate=50, misalignment=Q_OS, std=std, name="ahrs")
    eta = np.array([ref_log(ref_qmul(ref_conj(c), n)) for c, n in zip(clean.z, noisy.z)])
    assert abs(eta.mean()) < 4 * std / math.sqrt(eta.size)
    assert eta.std() == pytest.approx(std, rel=0.05)
    np.testing.assert_allclose(noisy.cov, std**2 * np.eye(3))
    # and the pose's orientation part is perturbed the same way, with its own stream
    pose = scen.absolute_pose(rate=50, std_position=0.01, std_orientation=std, name="mocap")
    clean_pose = scen.absolute_pose(rate=50, std_position=0, std_orientation=0, name="mocap")
    eta = np.array([ref_log(ref_qmul(ref_conj(c[3:]), n[3:])) for c, n in zip(clean_pose.z, pose.z)])
    assert eta.std() == pytest.approx(std, rel=0.05)
    assert (pose.z[:, :3] - clean_pose.z[:, :3]).std() == pytest.approx(0.01, rel=0.05)
    np.testing.assert_allclose(np.diag(pose.cov), [0.01**2] * 3 + [std**2] * 3)


def test_absolute_velocity_is_the_antenna_velocity_at_the_end_of_the_interval(scen):
    r = scen.absolute_velocity(rate=5, displacement=S, std=0)
    for t, z in sample(r, 3):
        np.testing.assert_allclose(z, left_velocity(scen, t), atol=1e-5)


# ---------------------------------------------------------------------------
# Sensor-frame rates
# ---------------------------------------------------------------------------

GAIN = np.array([1.1, 0.9, 1.05])
BIAS = np.array([0.03, -0.02, 0.01])


def test_linear_velocity_applies_gain_and_bias_to_the_sensor_frame_velocity(scen):
    r = scen.linear_velocity(rate=7.0, displacement=S, misalignment=Q_OS, gain=GAIN, bias=BIAS, std=0)
    for t, z in sample(r, 5):
        q_ws = ref_qmul(scen.pose_at(t)[3:], Q_OS)
        v_s = ref_rotate_inv(q_ws, left_velocity(scen, t))
        np.testing.assert_allclose(z, GAIN * v_s + BIAS, atol=1e-5)


def test_gyroscope_reads_the_turn_rate_in_its_axes(scen):
    r = scen.gyroscope(rate=50, misalignment=Q_OS, gain=GAIN, bias=BIAS, std=0)
    for t, z in sample(r, 37):
        w_s = ref_rotate_inv(Q_OS, [0.0, 0.0, yaw_rate(scen, t)])
        np.testing.assert_allclose(z, GAIN * w_s + BIAS, atol=1e-5)


def mean_specific_force(scen, t, displacement, q_os, gravity, pieces=40):
    """(1/dt) * integral over (t - dt/2, t + dt/2] of R_WS(s)^T (a(s) - g_W) ds, numerically:
    on each piece, R_WS(mid)^T times the change of the world velocity, plus the velocity
    step at the tick itself."""
    dt = scen.dt
    edges = t + dt * (np.arange(pieces + 1) / pieces - 0.5)

    def rot(s):
        return ref_qmul(scen.pose_at(s)[3:], q_os)

    total = np.zeros(3)
    for a, b in zip(edges[:-1], edges[1:]):
        dv = left_velocity(scen, b, displacement) - right_velocity(scen, a, displacement)
        total += ref_rotate_inv(rot(0.5 * (a + b)), dv)
    total += ref_rotate_inv(rot(t), right_velocity(scen, t, displacement) - left_velocity(scen, t, displacement))
    return total / dt - ref_rotate_inv(rot(t), [0.0, 0.0, -gravity])


def test_accelerometer_reads_the_specific_force_averaged_over_its_sample_period(scen):
    gravity = 9.81
    r = scen.accelerometer(rate=25, displacement=S, misalignment=Q_OS, gain=GAIN, bias=BIAS, gravity=gravity, std=0)
    ticks = scen.ground_truth().t
    np.testing.assert_array_equal(r.t, ticks[2:-1:2])  # on ticks, never the last one
    for t, z in sample(r, 11):
        want = GAIN * mean_specific_force(scen, t, S, Q_OS, gravity) + BIAS
        np.testing.assert_allclose(z, want, atol=1e-5)


def test_level_accelerometer_reads_gravity_up_and_the_centripetal_acceleration(scen):
    r = scen.accelerometer(rate=50, std=0)
    assert np.all(np.abs(r.z[:, 2] - sim.STANDARD_GRAVITY) < 1e-12)
    # lateral: v * w, the centripetal acceleration of the arc (the speed steps are tiny)
    v, w = scen.twist_at(r.t)
    np.testing.assert_allclose(r.z[:, 1], v * w, atol=2e-3)


# ---------------------------------------------------------------------------
# Vector field
# ---------------------------------------------------------------------------


def test_magnetometer_is_equation_2(scen):
    A = np.array([[1.1, 0.05, 0.0], [0.02, 0.9, -0.03], [0.0, 0.04, 1.2]])
    b = np.array([3.0, -1.0, 2.0])
    h = np.array([1.5, 21.0, -42.0])
    r = scen.magnetometer(rate=10, misalignment=Q_OS, A=A.ravel(), b=b, h=h, std=0)
    for t, z in sample(r, 7):
        q_ws = ref_qmul(scen.pose_at(t)[3:], Q_OS)
        np.testing.assert_allclose(z, A @ ref_rotate_inv(q_ws, h) + b, atol=1e-10)
    np.testing.assert_allclose(scen.magnetometer(std=0).z, scen.magnetometer(A=np.eye(3), std=0).z)


# ---------------------------------------------------------------------------
# Features
# ---------------------------------------------------------------------------


def test_feature_pose_reconstructs_the_feature_in_the_world(scen):
    r = scen.feature_pose(rate=10, displacement=S, misalignment=Q_OS, std_position=0, std_orientation=0)
    F, Q = scen.default_feature_positions(), scen.default_feature_orientations()
    assert r.z.shape == (len(r.t), 7) and r.cov.shape == (6, 6) and len(set(r.ids)) > 3
    for t, z, i in list(zip(r.t, r.z, r.ids))[::13]:
        q_ws = ref_qmul(scen.pose_at(t)[3:], Q_OS)
        np.testing.assert_allclose(sensor_point(scen, t) + ref_rotate(q_ws, z[:3]), F[i], atol=1e-10)
        assert same_rotation(ref_qmul(q_ws, z[3:]), Q[i])
    assert all(np.linalg.norm(Q, axis=1) - 1 < 1e-12)
    # no two default features share an orientation
    angles = [2 * math.acos(min(1.0, abs(Q[i] @ Q[j]))) for i in range(len(Q)) for j in range(i)]
    assert min(angles) > 0.1


def test_spatial_range_bearing_reconstructs_the_feature(scen):
    r = scen.range_bearing(
        with_elevation=True, displacement=S, misalignment=Q_OS, std_range=0, std_bearing=0, std_elevation=0
    )
    F = scen.default_feature_positions()
    assert r.z.shape[1] == 3 and r.cov.shape == (3, 3)
    for t, (rho, beta, eps), i in list(zip(r.t, r.z, r.ids))[::11]:
        f_s = rho * np.array([math.cos(eps) * math.cos(beta), math.cos(eps) * math.sin(beta), math.sin(eps)])
        q_ws = ref_qmul(scen.pose_at(t)[3:], Q_OS)
        np.testing.assert_allclose(sensor_point(scen, t) + ref_rotate(q_ws, f_s), F[i], atol=1e-10)


def test_planar_range_bearing_sees_the_feature_as_a_vertical_pole_in_the_scan_plane(scen):
    tilted = normalized([0.98, 0.12, -0.1, 0.3])  # the scan plane is not level
    r = scen.range_bearing(displacement=S, misalignment=tilted, std_range=0, std_bearing=0)
    F = scen.default_feature_positions()
    assert r.z.shape[1] == 2 and r.cov.shape == (2, 2)
    for t, (rho, beta), i in list(zip(r.t, r.z, r.ids))[::11]:
        q_ws = ref_qmul(scen.pose_at(t)[3:], tilted)
        hit = sensor_point(scen, t) + ref_rotate(q_ws, rho * np.array([math.cos(beta), math.sin(beta), 0.0]))
        # on the landmark's vertical axis ...
        np.testing.assert_allclose(hit[:2], F[i, :2], atol=1e-10)
    # ... and for a level scanner, the feature at the sensor's height: range in the plane
    level = scen.range_bearing(std_range=0, std_bearing=0)
    for t, (rho, beta), i in list(zip(level.t, level.z, level.ids))[::11]:
        f_s = ref_rotate_inv(scen.pose_at(t)[3:], F[i] - scen.pose_at(t)[:3])
        assert rho == pytest.approx(math.hypot(f_s[0], f_s[1]), abs=1e-10)
        assert beta == pytest.approx(math.atan2(f_s[1], f_s[0]), abs=1e-10)


def test_range_bearing_noise_and_wrapping(scen):
    stds = (0.05, 0.5, 0.3)  # large angular noise so that some bearings cross +-pi
    clean = scen.range_bearing(with_elevation=True, std_range=0, std_bearing=0, std_elevation=0)
    noisy = scen.range_bearing(with_elevation=True, std_range=stds[0], std_bearing=stds[1], std_elevation=stds[2])
    assert np.all(noisy.z[:, 1:] > -math.pi) and np.all(noisy.z[:, 1:] <= math.pi)
    diff = noisy.z - clean.z
    diff[:, 1:] = np.remainder(diff[:, 1:] + math.pi, 2 * math.pi) - math.pi
    np.testing.assert_allclose(diff.std(axis=0), stds, rtol=0.08)
    np.testing.assert_allclose(np.diag(noisy.cov), np.square(stds))
    assert np.any(np.abs(noisy.z[:, 1] - clean.z[:, 1]) > math.pi)  # some did wrap


# ---------------------------------------------------------------------------
# Streams and arguments
# ---------------------------------------------------------------------------


def test_every_generator_has_its_own_reproducible_noise_stream(scen):
    makers = [
        "absolute_pose",
        "absolute_orientation",
        "absolute_velocity",
        "linear_velocity",
        "gyroscope",
        "accelerometer",
        "magnetometer",
        "feature_pose",
        "range_bearing",
    ]
    for name in makers:
        first, again = getattr(scen, name)(), getattr(scen, name)()
        np.testing.assert_array_equal(first.z, again.z)
        assert first.name == name
        renamed = getattr(scen, name)(name="other")
        assert not np.array_equal(first.z, renamed.z), name


@pytest.mark.parametrize(
    "method, kwargs, argument",
    [
        ("absolute_pose", {"rate": 7.0}, "rate"),
        ("magnetometer", {"rate": 3.0}, "rate"),
        ("accelerometer", {"rate": 7.0}, "rate"),
        ("absolute_orientation", {"misalignment": (2.0, 0, 0, 0)}, "misalignment"),
        ("gyroscope", {"gain": (1.0, 1.0)}, "gain"),
        ("linear_velocity", {"bias": (0, float("nan"), 0)}, "bias"),
        ("magnetometer", {"A": np.eye(2)}, "A"),
        ("magnetometer", {"h": (1.0, 2.0)}, "h"),
        ("accelerometer", {"gravity": float("inf")}, "gravity"),
        ("feature_pose", {"orientations": [(1.0, 0, 0, 0)]}, "orientations"),
        ("range_bearing", {"max_range": -1.0}, "max_range"),
        ("absolute_velocity", {"std": -0.1}, "std"),
    ],
)
def test_bad_arguments_name_the_argument(scen, method, kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        getattr(scen, method)(**kwargs)


# ---------------------------------------------------------------------------
# The tumbling body
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tumbling():
    return TumblingScenario(duration=8.0, seed=2)


def test_tumbling_poses_follow_the_odometer_twist(tumbling):
    odo = tumbling.odometer(std_v=0, std_w=0)
    assert odo.z.shape == (len(tumbling.ground_truth()[0]) - 1, 6)
    h = 1e-6
    for t, z in sample(odo, 23):
        a, b = tumbling.pose_at(t - 2 * h)[0], tumbling.pose_at(t - h)[0]
        v_body = ref_rotate_inv(b[3:], (b[:3] - a[:3]) / h)
        w_body = ref_log(ref_qmul(ref_conj(a[3:]), b[3:])) / h
        np.testing.assert_allclose(z[:3], v_body, atol=1e-5)
        np.testing.assert_allclose(z[3:], w_body, atol=1e-5)


def test_tumbling_pose_is_continuous_and_turns_about_every_axis(tumbling):
    t, poses = tumbling.ground_truth()
    np.testing.assert_array_equal(poses[0], [0, 0, 0, 1, 0, 0, 0])
    for k in range(1, len(t) - 1, 37):
        before, after = tumbling.pose_at(t[k] - 1e-9)[0], tumbling.pose_at(t[k] + 1e-9)[0]
        assert np.abs(before - after).max() < 1e-7
    # the world's up axis seen from the body sweeps every direction: its scatter is not flat
    up = np.array([ref_rotate_inv(q, [0, 0, 1.0]) for q in poses[:, 3:]])
    assert np.linalg.eigvalsh(up.T @ up / len(up)).min() > 0.1


def test_tumbling_scenario_has_every_generator(tumbling):
    h = np.array(sim.DEFAULT_MAGNETIC_FIELD)
    mag = tumbling.magnetometer(rate=10, std=0)
    for t, z in sample(mag, 9):
        np.testing.assert_allclose(z, ref_rotate_inv(tumbling.pose_at(t)[0, 3:], h), atol=1e-10)
    assert len(tumbling.absolute_pose(rate=10)) == 80
    assert tumbling.feature_pose().z.shape[1] == 7
