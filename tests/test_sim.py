"""Tests of roamfree.sim against references computed independently here.

The references deliberately avoid the simulator's own machinery: rotations use
a quaternion sandwich product written below, integration is fine-step Euler,
velocities are finite differences of the exact pose.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from roamfree import sim

# ---------------------------------------------------------------------------
# Independent references
# ---------------------------------------------------------------------------


def ref_qmul(a, b):
    """Hamilton product written out via the scalar/vector form."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    w = a[0] * b[0] - a[1:] @ b[1:]
    v = a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])
    return np.concatenate([[w], v])


def ref_rotate(q, v):
    """Rotate v by unit quaternion q as q (0, v) q*."""
    q = np.asarray(q, float) / np.linalg.norm(q)
    conj = q * np.array([1, -1, -1, -1])
    return ref_qmul(ref_qmul(q, np.concatenate([[0.0], v])), conj)[1:]


def ref_rotate_inv(q, v):
    q = np.asarray(q, float)
    return ref_rotate(q * np.array([1, -1, -1, -1]), v)


def yaw_of(pose):
    """Heading of a planar pose, from its quaternion."""
    return 2.0 * math.atan2(pose[6], pose[3])


def unit_quats():
    """Hypothesis strategy for random unit quaternions."""
    comp = st.floats(-1.0, 1.0, allow_nan=False)
    return (
        st.tuples(comp, comp, comp, comp)
        .filter(lambda q: np.linalg.norm(q) > 0.1)
        .map(lambda q: np.array(q) / np.linalg.norm(q))
    )


vec3 = st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 3).map(np.array)


@pytest.fixture(scope="module")
def scen():
    return sim.DiffDriveScenario()


@pytest.fixture(scope="module")
def gt(scen):
    return scen.ground_truth()


# ---------------------------------------------------------------------------
# Quaternion helpers
# ---------------------------------------------------------------------------


@given(unit_quats(), unit_quats())
def test_quat_mul_matches_reference(a, b):
    np.testing.assert_allclose(sim.quat_mul(a, b), ref_qmul(a, b), atol=1e-12)


@given(unit_quats(), vec3)
def test_quat_to_rot_matches_sandwich(q, v):
    np.testing.assert_allclose(sim.quat_to_rot(q) @ v, ref_rotate(q, v), atol=1e-12)


@given(unit_quats())
def test_rot_to_quat_roundtrip(q):
    back = sim.rot_to_quat(sim.quat_to_rot(q))
    # q and -q are the same rotation; the helper returns w >= 0.
    assert back[0] >= 0
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-9


def test_yaw_to_quat_rotates_about_z():
    for yaw in [0.0, 0.3, -2.0, 3.0, 7.0]:
        q = sim.yaw_to_quat(yaw)
        expected = [math.cos(yaw), math.sin(yaw), 0.0]
        np.testing.assert_allclose(ref_rotate(q, [1.0, 0, 0]), expected, atol=1e-12)
        assert q[0] >= 0


def test_quat_conventions_compose_like_rotations():
    # Rotation by 90 deg about z then (in the rotated frame) 90 deg about x:
    qz = np.array([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])
    qx = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0])
    R = sim.quat_to_rot(sim.quat_mul(qz, qx))
    # qz (x) qx maps local y to: qx sends y -> z, qz leaves z -> z.
    np.testing.assert_allclose(R @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    # and local x -> (qx keeps x) -> qz sends x to y.
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)


# ---------------------------------------------------------------------------
# Ground truth
# ---------------------------------------------------------------------------


def test_ground_truth_shapes_and_start(scen, gt):
    t, poses = gt
    K = int(round(scen.duration * scen.encoder_rate))
    assert t.shape == (K + 1,) and poses.shape == (K + 1, 7)
    np.testing.assert_array_equal(poses[0], [0, 0, 0, 1, 0, 0, 0])
    np.testing.assert_allclose(np.diff(t), 1 / scen.encoder_rate, rtol=1e-9)
    assert t[0] == scen.t0 and t[-1] == pytest.approx(scen.t0 + scen.duration)
    np.testing.assert_allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-12)
    # planar: z = 0, no roll/pitch
    assert np.all(poses[:, 2] == 0) and np.all(poses[:, 4:6] == 0)


def test_ground_truth_with_nonzero_t0():
    s = sim.DiffDriveScenario(duration=5.0, t0=1234.5)
    t, poses = s.ground_truth()
    assert t[0] == 1234.5
    np.testing.assert_array_equal(poses[0], [0, 0, 0, 1, 0, 0, 0])
    ref = sim.DiffDriveScenario(duration=5.0).ground_truth().poses
    np.testing.assert_allclose(poses, ref, atol=1e-9)


def euler_integrate(wheel_speeds, r, L, dt, substeps):
    """Fine-step explicit Euler of the unicycle model, from the identity pose."""
    wl, wr = np.repeat(wheel_speeds, substeps, axis=0).T
    v = r / 2 * (wr + wl)
    w = r / L * (wr - wl)
    h = dt / substeps
    theta = np.concatenate([[0.0], np.cumsum(w * h)])
    x = np.concatenate([[0.0], np.cumsum(v * np.cos(theta[:-1]) * h)])
    y = np.concatenate([[0.0], np.cumsum(v * np.sin(theta[:-1]) * h)])
    return x[::substeps], y[::substeps], theta[::substeps]


def test_ground_truth_integrates_noise_free_encoders(scen, gt):
    enc = scen.encoders(std=0.0)
    x, y, theta = euler_integrate(enc.z, scen.r, scen.L, 1 / scen.encoder_rate, 200)
    _, poses = gt
    assert np.abs(x - poses[:, 0]).max() < 1e-3
    assert np.abs(y - poses[:, 1]).max() < 1e-3
    yaw = 2 * np.arctan2(poses[:, 6], poses[:, 3])
    dyaw = np.angle(np.exp(1j * (theta - yaw)))
    assert np.abs(dyaw).max() < 1e-6


def test_euler_reference_would_detect_wrong_kinematics(scen, gt):
    # Sanity check of the check above: a 1% error in r must be visible.
    enc = scen.encoders(std=0.0)
    x, y, _ = euler_integrate(enc.z, scen.r * 1.01, scen.L, 1 / scen.encoder_rate, 200)
    assert np.hypot(x - gt.poses[:, 0], y - gt.poses[:, 1]).max() > 1e-2


def test_wheel_speeds_reproduce_commanded_twist_at_midpoints(scen):
    enc = scen.encoders(std=0.0)
    wl, wr = enc.z.T
    v = scen.r / 2 * (wl + wr)
    w = scen.r / scen.L * (wr - wl)
    mid = enc.t - 0.5 / scen.encoder_rate
    # Commanded twist recomputed here from the Gerono curve by finite differences.
    a, b, T = scen.lobe_length, scen.lobe_width, scen.period

    def curve(t):
        phi = 2 * np.pi * (t - scen.t0) / T
        return np.stack([a * np.sin(phi), b * np.sin(phi) * np.cos(phi)], -1)

    h = 1e-4
    d1 = (curve(mid + h) - curve(mid - h)) / (2 * h)
    d2 = (curve(mid + h) - 2 * curve(mid) + curve(mid - h)) / h**2
    v_ref = np.linalg.norm(d1, axis=1)
    w_ref = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / v_ref**2
    np.testing.assert_allclose(v, v_ref, atol=1e-6)
    np.testing.assert_allclose(w, w_ref, atol=1e-4)


def test_pose_at_ticks_equals_ground_truth(scen, gt):
    t, poses = gt
    np.testing.assert_allclose(scen.pose_at(t), poses, atol=1e-12)
    for k in [0, 1, 17, len(t) - 1]:
        np.testing.assert_allclose(scen.pose_at(t[k]), poses[k], atol=1e-12)


def test_pose_at_is_continuous_across_ticks(scen, gt):
    t, poses = gt
    eps = 1e-7
    for k in [1, 100, 2999]:
        before = scen.pose_at(t[k] - eps)
        after = scen.pose_at(t[k] + eps)
        assert np.abs(before - poses[k]).max() < 1e-6
        assert np.abs(after - poses[k]).max() < 1e-6


def test_pose_at_between_ticks_lies_on_the_arc(scen, gt):
    # Within one interval the motion is a circular arc: the tick poses and the
    # mid pose are equidistant from the arc's centre, which we get from the
    # start pose and the curvature radius v/w.
    t, poses = gt
    enc = scen.encoders(std=0.0)
    for k in [5, 400, 1234]:
        wl, wr = enc.z[k - 1]
        v, w = scen.r / 2 * (wl + wr), scen.r / scen.L * (wr - wl)
        p0, th0 = poses[k - 1, :2], yaw_of(poses[k - 1])
        centre = p0 + v / w * np.array([-math.sin(th0), math.cos(th0)])
        for frac in [0.25, 0.5, 0.9]:
            p = scen.pose_at(t[k - 1] + frac * (t[k] - t[k - 1]))
            assert np.linalg.norm(p[:2] - centre) == pytest.approx(abs(v / w), rel=1e-9)
            assert yaw_of(p) == pytest.approx(math.remainder(th0 + w * frac / scen.encoder_rate, 2 * math.pi), abs=1e-9)


def test_pose_at_rejects_times_outside_the_range(scen):
    with pytest.raises(ValueError, match="t must"):
        scen.pose_at(scen.t0 - 0.1)
    with pytest.raises(ValueError, match="t must"):
        scen.pose_at(scen.t_end + 0.1)


def test_path_is_an_eight(scen, gt):
    t, poses = gt
    dt = 1 / scen.encoder_rate
    T = scen.period
    half = int(round(T / 2 / dt))
    full = int(round(T / dt))
    # Back through the origin after half an eight and after a full one ...
    assert np.linalg.norm(poses[half, :2]) < 0.02
    assert np.linalg.norm(poses[full, :2]) < 0.02
    # ... crossing the start with a different heading at T/2, the same at T.
    yaw = np.unwrap(2 * np.arctan2(poses[:, 6], poses[:, 3]))
    assert abs(math.remainder(yaw[half] - yaw[0], 2 * math.pi)) > 0.5
    assert abs(yaw[full] - yaw[0]) < 1e-3  # turning number of an eight is 0
    # One lobe clockwise, the other counter-clockwise, each turning by
    # pi + 2 atan2(b, a) (tangent goes from psi0 to pi - psi0 the long way).
    psi0 = math.atan2(scen.lobe_width, scen.lobe_length)
    assert yaw[half] - yaw[0] == pytest.approx(-(math.pi + 2 * psi0), abs=1e-3)
    assert yaw[full] - yaw[half] == pytest.approx(math.pi + 2 * psi0, abs=1e-3)
    # Extents in the eight's own frame (path rotated back by psi0):
    c, s = math.cos(psi0), math.sin(psi0)
    u = c * poses[:, 0] - s * poses[:, 1]
    w = s * poses[:, 0] + c * poses[:, 1]
    a, b = scen.lobe_length, scen.lobe_width
    assert u.max() == pytest.approx(a, abs=0.01) and u.min() == pytest.approx(-a, abs=0.01)
    assert w.max() == pytest.approx(b / 2, abs=0.01) and w.min() == pytest.approx(-b / 2, abs=0.01)
    # Default size: each lobe is 2-3 m across.
    assert 2.0 <= a <= 3.0 and 1.5 <= b <= 3.0


def test_truth_stays_close_to_reference_path(scen, gt):
    t, poses = gt
    assert np.abs(scen.reference_path(t) - poses[:, :2]).max() < 1e-3


# ---------------------------------------------------------------------------
# Determinism and noise streams
# ---------------------------------------------------------------------------


def all_readings(s):
    return [s.encoders(), s.gps(), s.odometer(), s.features()]


def test_same_seed_same_data():
    a = all_readings(sim.DiffDriveScenario(duration=10.0, seed=7))
    b = all_readings(sim.DiffDriveScenario(duration=10.0, seed=7))
    for ra, rb in zip(a, b):
        np.testing.assert_array_equal(ra.t, rb.t)
        np.testing.assert_array_equal(ra.z, rb.z)


def test_calling_twice_is_identical(scen):
    for method in [scen.encoders, scen.gps, scen.odometer, scen.features]:
        r1, r2 = method(), method()
        np.testing.assert_array_equal(r1.z, r2.z)


def test_different_seed_changes_noise_not_truth():
    a = sim.DiffDriveScenario(duration=10.0, seed=1)
    b = sim.DiffDriveScenario(duration=10.0, seed=2)
    np.testing.assert_array_equal(a.ground_truth().poses, b.ground_truth().poses)
    for ra, rb in zip(all_readings(a), all_readings(b)):
        np.testing.assert_array_equal(ra.t, rb.t)
        assert not np.allclose(ra.z, rb.z)


def test_streams_are_independent(scen):
    enc_first = scen.encoders().z
    scen.gps(rate=50.0)
    scen.features()
    np.testing.assert_array_equal(scen.encoders().z, enc_first)
    # Two sensors of the same kind with different names get different noise.
    g1 = scen.gps(name="gps").z - scen.gps(std=0.0).z
    g2 = scen.gps(name="gps2").z - scen.gps(std=0.0).z
    assert not np.allclose(g1, g2)


def noise_check(noisy, clean, std):
    err = np.asarray(noisy) - np.asarray(clean)
    assert abs(err.std() - std) < 0.1 * std
    assert abs(err.mean()) < 0.1 * std


def test_noise_statistics():
    s = sim.DiffDriveScenario(duration=120.0, seed=3)
    enc = s.encoders(std=0.07)
    clean = s.encoders(std=0.0).z
    for col in range(2):
        noise_check(enc.z[:, col], clean[:, col], 0.07)
    err = enc.z - clean
    assert abs(np.corrcoef(err.T)[0, 1]) < 0.1
    np.testing.assert_allclose(enc.cov, 0.07**2 * np.eye(2))

    gps = s.gps(rate=50.0, std=0.03)
    noise_check(gps.z, s.gps(rate=50.0, std=0.0).z, 0.03)
    np.testing.assert_allclose(gps.cov, 0.03**2 * np.eye(3))

    odo = s.odometer(rate=50.0, std_v=0.04, std_w=0.02)
    odo0 = s.odometer(rate=50.0, std_v=0.0, std_w=0.0)
    noise_check(odo.z[:, :3], odo0.z[:, :3], 0.04)
    noise_check(odo.z[:, 3:], odo0.z[:, 3:], 0.02)
    np.testing.assert_allclose(odo.cov, np.diag([0.04**2] * 3 + [0.02**2] * 3))

    fea = s.features(std=0.05)
    fea0 = s.features(std=0.0)
    np.testing.assert_array_equal(fea.ids, fea0.ids)
    noise_check(fea.z, fea0.z, 0.05)
    np.testing.assert_allclose(fea.cov, 0.05**2 * np.eye(3))


# ---------------------------------------------------------------------------
# Sensors
# ---------------------------------------------------------------------------


def test_encoder_times(scen):
    enc = scen.encoders()
    t, _ = scen.ground_truth()
    np.testing.assert_array_equal(enc.t, t[1:])
    assert enc.z.shape == (len(t) - 1, 2)
    assert enc.name == "encoders" and enc.ids is None


def test_gps_times_on_encoder_ticks(scen, gt):
    g = scen.gps(rate=2.0)
    assert g.t[0] == pytest.approx(scen.t0 + 0.5)
    assert len(g) == int(scen.duration * 2)
    # Bitwise equal to encoder tick times.
    assert set(g.t.tolist()) <= set(gt.t.tolist())


@settings(max_examples=30, deadline=None)
@given(vec3, st.integers(0, 2**31))
def test_gps_noise_free_is_antenna_position(S, seed):
    s = sim.DiffDriveScenario(duration=8.0, seed=seed)
    g = s.gps(displacement=S, std=0.0, rate=5.0)
    t, poses = s.ground_truth()
    for ti, z in zip(g.t, g.z):
        pose = poses[np.searchsorted(t, ti)]
        np.testing.assert_allclose(z, pose[:3] + ref_rotate(pose[3:], S), atol=1e-12)


ODO_CASES = [
    (10.0, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
    (10.0, [0.4, -0.3, 0.2], [1.0, 0.0, 0.0, 0.0]),
    (7.0, [-0.2, 0.5, 0.1], [0.5, -0.5, 0.5, -0.5]),  # off-grid rate, optical-like frame
    (25.0, [0.1, 0.1, 0.0], [math.cos(0.3), 0.2 * math.sin(0.3), 0.6 * math.sin(0.3), 0.77 * math.sin(0.3)]),
]


@pytest.mark.parametrize("rate,S,q_os", ODO_CASES)
def test_odometer_matches_finite_differences(scen, rate, S, q_os):
    q_os = np.array(q_os) / np.linalg.norm(q_os)
    odo = scen.odometer(rate=rate, displacement=S, misalignment=q_os, std_v=0.0, std_w=0.0)
    assert odo.z.shape == (len(odo.t), 6)
    assert odo.t[0] == pytest.approx(scen.t0 + 1 / rate)
    h = 2e-5
    for ti, z in list(zip(odo.t, odo.z))[::7]:
        # Differentiate just before ti so the window stays in (t_{k-1}, t_k].
        c = ti - 3 * h

        def sensor(t):
            pose = scen.pose_at(t)
            return pose[:3] + ref_rotate(pose[3:], S), pose

        (pa, pose_a), (pb, pose_b) = sensor(c - h), sensor(c + h)
        _, pose_c = sensor(c)
        vel_w = (pb - pa) / (2 * h)
        q_ws = ref_qmul(pose_c[3:], q_os)
        v_s = ref_rotate_inv(q_ws, vel_w)
        yaw_rate = math.remainder(yaw_of(pose_b) - yaw_of(pose_a), 2 * math.pi) / (2 * h)
        w_s = ref_rotate_inv(q_os, [0.0, 0.0, yaw_rate])
        np.testing.assert_allclose(z[:3], v_s, atol=1e-6)
        np.testing.assert_allclose(z[3:], w_s, atol=1e-6)


def test_odometer_at_tick_uses_preceding_interval(scen, gt):
    odo = scen.odometer(rate=scen.encoder_rate, std_v=0.0, std_w=0.0)
    enc = scen.encoders(std=0.0)
    wl, wr = enc.z.T
    np.testing.assert_array_equal(odo.t, enc.t)
    np.testing.assert_allclose(odo.z[:, 0], scen.r / 2 * (wl + wr), atol=1e-12)
    np.testing.assert_allclose(odo.z[:, 5], scen.r / scen.L * (wr - wl), atol=1e-12)
    np.testing.assert_allclose(odo.z[:, 1:5], 0.0, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(vec3, unit_quats())
def test_features_round_trip(S, q_os):
    s = sim.DiffDriveScenario(duration=6.0)
    F = s.default_feature_positions()
    fea = s.features(displacement=S, misalignment=q_os, std=0.0, rate=5.0)
    assert len(fea) > 0
    for ti, fid, z in zip(fea.t, fea.ids, fea.z):
        pose = s.pose_at(ti)
        p_s = pose[:3] + ref_rotate(pose[3:], S)
        q_ws = ref_qmul(pose[3:], q_os)
        np.testing.assert_allclose(p_s + ref_rotate(q_ws, z), F[fid], atol=1e-9)


def test_features_respect_max_range(scen):
    F = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.5], [-1.5, -1.0, 0.0], [30.0, 30.0, 0.0]])
    S = np.array([0.2, 0.0, 0.4])
    max_range = 1.5
    fea = scen.features(positions=F, displacement=S, rate=10.0, max_range=max_range, std=0.0)
    seen = set(zip(np.round(fea.t, 6).tolist(), fea.ids.tolist()))
    times = scen.t0 + np.arange(1, int(scen.duration * 10) + 1) / 10.0
    expected = set()
    for ti in times:
        pose = scen.pose_at(ti)
        p_s = pose[:3] + ref_rotate(pose[3:], S)
        for j, f in enumerate(F):
            if np.linalg.norm(f - p_s) <= max_range:
                expected.add((round(ti, 6), j))
    assert seen == expected
    assert 3 not in fea.ids  # the far feature is never seen
    assert 0 < len(seen) < len(times) * 3  # the range actually cuts something
    assert np.all(np.linalg.norm(fea.z, axis=1) <= max_range + 1e-9)
    # ordered by time, then id
    order = np.lexsort((fea.ids, fea.t))
    np.testing.assert_array_equal(order, np.arange(len(fea)))


def test_default_features(scen):
    F = scen.default_feature_positions()
    assert F.shape == (8, 3) and np.all(F[:, 2] == 0)
    fea = scen.features()
    # With the defaults every marker is seen at some point.
    assert set(fea.ids.tolist()) == set(range(8))


# ---------------------------------------------------------------------------
# Argument validation
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs,name",
    [
        ({"duration": 0.0}, "duration"),
        ({"duration": -1.0}, "duration"),
        ({"duration": float("nan")}, "duration"),
        ({"duration": 0.001}, "duration"),  # less than one encoder period
        ({"r": 0.0}, "r"),
        ({"L": -0.5}, "L"),
        ({"encoder_rate": 0.0}, "encoder_rate"),
        ({"period": -3.0}, "period"),
        ({"lobe_length": 0.0}, "lobe_length"),
        ({"lobe_width": float("inf")}, "lobe_width"),
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"t0": float("nan")}, "t0"),
    ],
)
def test_bad_scenario_arguments(kwargs, name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        sim.DiffDriveScenario(**kwargs)


@pytest.mark.parametrize(
    "method,kwargs,name",
    [
        ("encoders", {"std": -0.1}, "std"),
        ("gps", {"rate": 0.0}, "rate"),
        ("gps", {"rate": 3.0}, "rate"),  # does not divide 50 Hz
        ("gps", {"displacement": [1.0, 2.0]}, "displacement"),
        ("gps", {"displacement": "abc"}, "displacement"),
        ("gps", {"std": float("nan")}, "std"),
        ("odometer", {"rate": -1.0}, "rate"),
        ("odometer", {"misalignment": [1.0, 0.0, 0.0]}, "misalignment"),
        ("odometer", {"misalignment": [2.0, 0.0, 0.0, 0.0]}, "misalignment"),
        ("odometer", {"std_v": -1.0}, "std_v"),
        ("odometer", {"std_w": -1.0}, "std_w"),
        ("odometer", {"displacement": [0.0, 0.0, float("inf")]}, "displacement"),
        ("features", {"positions": [1.0, 2.0, 3.0]}, "positions"),
        ("features", {"max_range": 0.0}, "max_range"),
        ("features", {"rate": 0.0}, "rate"),
        ("features", {"misalignment": [0.0, 0.0, 0.0, 0.0]}, "misalignment"),
        ("features", {"name": ""}, "name"),
    ],
)
def test_bad_sensor_arguments(scen, method, kwargs, name):
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        getattr(scen, method)(**kwargs)


def test_slightly_non_unit_quaternion_is_accepted(scen):
    q = np.array([1.0 + 1e-5, 0.0, 0.0, 0.0])
    a = scen.odometer(misalignment=q, std_v=0, std_w=0).z
    b = scen.odometer(std_v=0, std_w=0).z
    np.testing.assert_allclose(a, b, atol=1e-12)
