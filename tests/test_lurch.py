"""The LURCH reproduction (the ROAMFREE paper's section 6, roamfree.sim.lurch and
roamfree.experiments): the simulated wheelchair's readings against its ground truth, then the
calibration run and a shortened online run against the truth.

References are independent of the simulator's machinery: rotations by the quaternion sandwich
product written here, velocities by finite differences of the exact poses, encoder counts
re-derived from the integrated wheel angle, the paper's numbers typed in from its tables.

Tolerances (calibration: the paper's 60 s window, seed 0). The simulated noise (documented in
roamfree.sim.lurch: 2000-count encoders at 50 Hz, scan matching 0.01 m/s and 0.01 rad/s,
markers 0.005 m (d / 1 m)^2) gives, through the estimator's marginal covariance at the
solution (asserted below, so the bounds stay tied to the noise), these standard deviations:

    r 0.17 mm, L 0.91 mm, laser yaws 0.074 / 0.068 deg, camera 0.066-0.108 deg per axis,
    markers sqrt(trace) 0.9-1.6 cm (largest axis 1.14 cm).

So the bounds are: r within 1 mm (5.9 sigma); the laser yaws within 0.2 deg (2.7 sigma); the
camera within 0.3 deg (2.8 sigma of its largest axis); every marker within 3 cm (1.8 times
the largest sqrt(trace), 2.6 sigma of the largest axis). L within 1 mm is only 1.1 sigma: the
10 Hz scan-matching readings each attach to the one 20 ms encoder interval they fall in (an
order-1 reading spans the interval that contains it), whose quantized wheel speeds carry
0.064 rad/s of error each, so the per-interval comparison that determines r/L is limited by
the encoders, not by the scanners (halving the scanners' noise leaves sigma_L unchanged);
the bound asserted is 3 sigma = 2.75 mm, and docs/lurch.md gives the spread over seeds (the
estimator's white-noise model of the quantization is conservative: the counts never lose a
tick, so the true errors are smaller than its sigma).

The online run is shortened to 30 s (three window lengths, every old pose marginalized many
times over) so the suite takes seconds; its newest-pose error stays under the 5 cm bound
(about 10 sigma of the 0.4-0.6 cm position sigma). The demo's full 240 s run is in
docs/lurch.md.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import roamfree as rf
from roamfree import sim
from roamfree.experiments import LurchParameters, calibrate, track
from roamfree.experiments.lurch_setup import GROUPS, ReadingFeed, make_problem, marker_sensor
from roamfree.sim import lurch

# --- references ---------------------------------------------------------------------------


def ref_qmul(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.concatenate([[a[0] * b[0] - a[1:] @ b[1:]], a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:])])


def ref_conj(q):
    return np.asarray(q, float) * np.array([1, -1, -1, -1])


def ref_rotate(q, v):
    q = np.asarray(q, float) / np.linalg.norm(q)
    return ref_qmul(ref_qmul(q, np.concatenate([[0.0], v])), ref_conj(q))[1:]


def rotation_angle(a, b):
    """Angle (rad) of the rotation between unit quaternions a and b."""
    d = ref_qmul(ref_conj(a), b)
    return 2.0 * math.atan2(np.linalg.norm(d[1:]), abs(d[0]))


def yaw(q):
    return 2.0 * math.atan2(q[3], q[0])


#: The paper's Table 1 (ground truth, m) and Table 2 (estimates = the simulation's truth).
TABLE1 = [
    (3.400, -0.238),
    (2.553, -1.089),
    (1.707, -1.931),
    (0.741, -1.860),
    (0.110, -1.225),
    (-0.946, -1.012),
    (-1.582, -0.370),
    (-1.728, 1.066),
    (-1.266, 2.015),
    (-0.265, 2.263),
    (0.801, 2.531),
    (1.724, 2.365),
    (2.610, 1.560),
    (3.473, 0.725),
]
CAMERA_Q = (0.3641, -0.5837, -0.5940, 0.4108)


@pytest.fixture(scope="module")
def chair():
    return sim.LurchScenario(duration=60.0, seed=0)


# --- the scenario ---------------------------------------------------------------------------


def test_the_truth_is_the_papers_tables(chair):
    assert (chair.r, chair.L) == (0.159, 0.545)
    np.testing.assert_array_equal(chair.default_feature_positions(), [(x, y, 0.0) for x, y in TABLE1])
    for side, qz, degrees in (("left", 0.5966, 73.25), ("right", -0.6659, -83.50)):
        q = np.array(lurch.LASER_MISALIGNMENTS[side])
        assert q[3] == qz and np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15) and q[1] == q[2] == 0
        assert math.degrees(yaw(q)) == pytest.approx(degrees, abs=0.01)
    camera = np.array(lurch.CAMERA_MISALIGNMENT)
    np.testing.assert_allclose(camera, np.array(CAMERA_Q) / np.linalg.norm(CAMERA_Q), atol=1e-15)
    # a camera looking backward and down (optical axis = its z axis)
    axis = ref_rotate(camera, [0.0, 0.0, 1.0])
    assert axis[0] < -0.9 and axis[2] < -0.3
    assert lurch.LASER_DISPLACEMENTS == {"left": (0.75, 0.25, 0.0), "right": (0.75, -0.25, 0.0)}


def test_quantized_encoders_count_whole_ticks_of_the_true_wheel_turns(chair):
    enc = chair.quantized_encoders()
    true = chair.true_wheel_speeds()
    np.testing.assert_array_equal(enc.t, true.t)
    counts_per_rev, dt = 2000, 1.0 / 50.0
    delta = 2 * math.pi / counts_per_rev
    counts = enc.z * dt / delta
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)  # whole counts
    # the counts follow the integrated wheel angle to within one count, and never drift
    angle = np.cumsum(true.z * dt, axis=0)
    lag = angle / delta - np.cumsum(np.round(counts), axis=0)
    assert np.ptp(lag, axis=0).max() < 1.0 + 1e-9
    # each reading is off by less than a count per period; the spread is delta^2 / (6 dt^2)
    error = enc.z - true.z
    assert np.abs(error).max() < delta / dt
    np.testing.assert_allclose(error.std(axis=0), delta / dt / math.sqrt(6), rtol=0.05)
    np.testing.assert_allclose(enc.cov, (delta / dt) ** 2 / 6 * np.eye(2))
    assert chair.quantized_encoders(name="other").z.tolist() != enc.z.tolist()  # its own phase


def test_laser_odometry_is_the_scanner_twist_with_the_unmeasured_components_zeroed(chair):
    h = 1e-6
    for side in ("left", "right"):
        clean = chair.laser_odometry(side, std_v=0.0, std_w=0.0)
        assert clean.name == f"Hokuyo_{side}" and np.allclose(np.diff(clean.t), 0.1)
        S, q_os = np.array(lurch.LASER_DISPLACEMENTS[side]), lurch.LASER_MISALIGNMENTS[side]
        for t, z in list(zip(clean.t, clean.z))[::37]:
            a, b = chair.pose_at(t - 2 * h), chair.pose_at(t - h)  # inside the interval ending at t
            point = [p[:3] + ref_rotate(p[3:], S) for p in (a, b)]
            v_s = ref_rotate(ref_conj(ref_qmul(b[3:], q_os)), (point[1] - point[0]) / h)
            np.testing.assert_allclose(z[:2], v_s[:2], atol=1e-5)
            assert z[5] == pytest.approx(math.remainder(yaw(b[3:]) - yaw(a[3:]), 2 * math.pi) / h, abs=1e-5)
            assert np.all(z[2:5] == 0)
        noisy = chair.laser_odometry(side)
        noise = (noisy.z - clean.z)[:, [0, 1, 5]]
        np.testing.assert_allclose(noise.std(axis=0), [0.01, 0.01, 0.01], rtol=0.1)
        np.testing.assert_array_equal(noisy.z[:, 2:5], 0.0)
        np.testing.assert_allclose(np.diag(noisy.cov), [1e-4, 1e-4, 1.0, 1.0, 1.0, 1e-4])


def test_the_camera_sees_markers_in_view_with_noise_growing_as_the_squared_distance(chair):
    clean = chair.marker_sightings(std_at_1m=0.0)
    noisy = chair.marker_sightings()
    np.testing.assert_array_equal(noisy.ids, clean.ids)
    S, q_os = np.array(lurch.CAMERA_DISPLACEMENT), lurch.CAMERA_MISALIGNMENT
    for t, i, z in list(zip(clean.t, clean.ids, clean.z))[::29]:
        pose = chair.pose_at(t)
        world = pose[:3] + ref_rotate(pose[3:], S) + ref_rotate(ref_qmul(pose[3:], q_os), z)
        np.testing.assert_allclose(world, [*TABLE1[i], 0.0], atol=1e-9)
    d = np.linalg.norm(clean.z, axis=1)
    assert d.max() <= 3.5 and np.all(clean.z[:, 2] > 0)
    assert np.abs(np.degrees(np.arctan2(clean.z[:, 0], clean.z[:, 2]))).max() <= 30.0
    assert np.abs(np.degrees(np.arctan2(clean.z[:, 1], clean.z[:, 2]))).max() <= 22.5
    unit = (noisy.z - clean.z) / (0.005 * d**2)[:, None]
    assert unit.std() == pytest.approx(1.0, rel=0.05) and abs(unit.mean()) < 0.05
    measured = np.linalg.norm(noisy.z, axis=1)
    np.testing.assert_allclose(noisy.cov, (0.005 * measured**2)[:, None, None] ** 2 * np.eye(3))


def test_the_eights_cover_the_marker_area_and_every_minute_sees_every_marker():
    chair = sim.LurchScenario(seed=0)  # the full 240 s
    t, poses = chair.ground_truth()
    v, w = chair.twist_at(t[1:])
    assert 0.1 < v.min() and v.max() < 0.5 and np.abs(w).max() < 1.0  # a wheelchair's pace
    assert np.abs(chair.reference_path(t) - poses[:, :2]).max() < 1e-3
    ring = np.array(TABLE1)
    centre = ring.mean(axis=0)
    assert np.linalg.norm(poses[:, :2] - centre, axis=1).max() < np.linalg.norm(ring - centre, axis=1).min()
    sightings = chair.marker_sightings()
    for start in (0.0, 60.0, 120.0, 180.0):
        window = (sightings.t > start) & (sightings.t <= start + 60.0)
        assert np.bincount(sightings.ids[window], minlength=14).min() >= 20


def _noise_free_problem(chair, parameters):
    """Noise-free readings (true wheel speeds, exact scanner twists and marker positions) fed to
    a calibration problem at ``parameters``, the markers set to their true positions."""
    encoders = chair.true_wheel_speeds()
    encoders = sim.Readings(encoders.t, encoders.z, chair.quantized_encoders().cov, None, "encoders")
    lasers = []
    for side in ("left", "right"):
        clean = chair.laser_odometry(side, std_v=0.0, std_w=0.0)
        lasers.append(sim.Readings(clean.t, clean.z, chair.laser_odometry(side).cov, None, clean.name))
    camera = chair.marker_sightings(std_at_1m=0.0)
    camera = sim.Readings(camera.t, camera.z, 1e-4 * np.eye(3), camera.ids, camera.name)
    feed = ReadingFeed(encoders, lasers, camera)
    RF = make_problem(chair, parameters, free=GROUPS)
    feed.feed_until(RF, chair.t_end)
    for m in feed.markers_seen:
        RF.set_parameter(f"{marker_sensor(m)}_Fposition", lurch.MARKER_POSITIONS[m])
    return RF, feed


def test_noise_free_readings_leave_the_true_solution_where_it_is():
    chair = sim.LurchScenario(duration=10.0, seed=0)
    truth = LurchParameters.truth()
    RF, feed = _noise_free_problem(chair, truth)
    assert len(feed.markers_seen) >= 4 and feed.calls == len(feed)
    RF.estimate(iterations=5)
    assert RF.stats.initial_cost < 1e-12, "roamfree's residuals are zero at the truth"
    t, poses = RF.get_trajectory()
    np.testing.assert_allclose(poses, chair.pose_at(t), atol=1e-9)
    assert RF.get_parameter("Odo_r")[0] == pytest.approx(truth.r, abs=1e-12)
    assert RF.get_parameter("Odo_L")[0] == pytest.approx(truth.L, abs=1e-12)
    for name, q in (("Camera", truth.camera), ("Hokuyo_left", truth.laser_left), ("Hokuyo_right", truth.laser_right)):
        assert rotation_angle(RF.get_parameter(f"{name}_misalignment"), q) < 1e-9
    for m in feed.markers_seen:
        np.testing.assert_allclose(
            RF.get_parameter(f"{marker_sensor(m)}_Fposition"), lurch.MARKER_POSITIONS[m], atol=1e-9
        )


def test_the_residuals_see_a_wheel_radius_off_by_a_millimetre():
    chair = sim.LurchScenario(duration=10.0, seed=0)
    wrong = LurchParameters.truth()
    wrong = LurchParameters(wrong.r + 1e-3, wrong.L, wrong.laser_left, wrong.laser_right, wrong.camera)
    RF, _ = _noise_free_problem(chair, wrong)
    RF.estimate(iterations=1)
    assert RF.stats.initial_cost > 100.0


# --- the calibration run (the paper's 60 s window) -----------------------------------------------


@pytest.fixture(scope="module")
def joint(chair):
    return calibrate(chair, "joint", covariances=True)


@pytest.fixture(scope="module")
def sequence(chair):
    return calibrate(chair, "sequence")


def test_the_tolerances_rest_on_the_estimated_uncertainty(joint):
    """The standard deviations the module docstring derives the bounds from."""
    c = joint.covariances
    assert math.sqrt(c["Odo_r"][0, 0]) == pytest.approx(0.17e-3, rel=0.1)
    assert math.sqrt(c["Odo_L"][0, 0]) == pytest.approx(0.91e-3, rel=0.1)
    for side, sigma in (("left", 0.074), ("right", 0.068)):
        assert math.degrees(math.sqrt(c[f"Hokuyo_{side}_misalignment"][2, 2])) == pytest.approx(sigma, rel=0.1)
    assert math.degrees(math.sqrt(np.linalg.eigvalsh(c["Camera_misalignment"]).max())) == pytest.approx(0.108, rel=0.1)
    markers = [np.linalg.eigvalsh(c[f"{marker_sensor(m)}_Fposition"]).max() for m in joint.markers]
    assert math.sqrt(max(markers)) == pytest.approx(0.0114, rel=0.1)


def test_the_calibration_problem_is_the_papers_size(joint):
    assert 4500 <= joint.edges <= 6000  # the paper: "approximately 5000 constraint edges"
    assert joint.stages[0].stats.termination == "cost_converged"


def test_calibration_recovers_r_and_L(joint):
    assert abs(joint.parameters.r - 0.159) < 1e-3  # 5.9 sigma
    assert abs(joint.parameters.L - 0.545) < 2.75e-3  # 3 sigma; 1 mm is 1.1 sigma (module docstring)


def test_calibration_recovers_the_laser_yaws(joint):
    for side in ("left", "right"):
        error = yaw(joint.parameters.laser(side)) - yaw(lurch.LASER_MISALIGNMENTS[side])
        assert abs(math.degrees(error)) < 0.2, side
        # and only the yaw: the prior holds the scanner level
        q = joint.parameters.laser(side)
        assert math.hypot(q[1], q[2]) < 1e-6


def test_calibration_recovers_the_camera_misalignment(joint):
    assert math.degrees(rotation_angle(joint.parameters.camera, lurch.CAMERA_MISALIGNMENT)) < 0.3


def test_calibration_recovers_every_marker(joint):
    assert sorted(joint.markers) == list(range(14))
    errors = [np.linalg.norm(p - lurch.MARKER_POSITIONS[m]) for m, p in joint.markers.items()]
    assert max(errors) < 0.03


def test_the_papers_sequence_reaches_the_joint_runs_minimum(sequence, joint):
    assert [s.free for s in sequence.stages] == [
        ("camera",),
        ("camera", "kinematics"),
        ("camera", "kinematics", "lasers"),
    ]
    assert sequence.stages[-1].stats.final_cost == pytest.approx(joint.stages[-1].stats.final_cost, rel=1e-6)
    assert sequence.parameters.r == pytest.approx(joint.parameters.r, abs=1e-7)
    assert sequence.parameters.L == pytest.approx(joint.parameters.L, abs=1e-7)
    assert rotation_angle(sequence.parameters.camera, joint.parameters.camera) < 1e-6
    # the first stage, with r, L and the laser yaws still at their guesses, is centimetres off
    first = sequence.stages[0].parameters
    assert first.r == 0.150 and first.L == 0.500


# --- the online run ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def online(joint):
    return track(sim.LurchScenario(duration=30.0, seed=0), joint.parameters)


def test_online_run_keeps_the_position_error_under_5_cm(online):
    assert len(online.latencies) == 300 and np.all(online.iterations <= 5)
    np.testing.assert_allclose(online.estimate_times, np.arange(1, 301) / 10.0, atol=1e-9)
    assert online.newest_error_norms().max() < 0.05
    assert np.linalg.norm(online.errors, axis=1).max() < 0.05


def test_online_run_marginalizes_old_poses_and_tracks_the_markers(online):
    assert online.solver == rf.SolverMethod.GAUSS_NEWTON.value
    assert online.marginalizations > 0
    assert online.times[0] == 0.0 and online.times[-1] == pytest.approx(30.0)
    assert online.last_stats.free_variables < 600  # a 10 s window of 50 Hz poses, plus markers
    assert len(online.markers) >= 10
    assert max(np.linalg.norm(p - lurch.MARKER_POSITIONS[m]) for m, p in online.markers.items()) < 0.05


# --- the report and the command line --------------------------------------------------------------


def test_the_tables_put_the_papers_numbers_beside_the_reproductions(joint):
    from roamfree.experiments import lurch_report

    table1 = lurch_report.table1(joint)
    assert "M14" in table1 and "15.06 cm" in table1 and "3.599" in table1  # the paper's M11, M14
    assert f"{np.linalg.norm(joint.markers[0] - lurch.MARKER_POSITIONS[0]) * 100:.2f} cm" in table1
    table2 = lurch_report.table2(joint)
    assert "+0.3641 -0.5837 -0.5940 +0.4108" in table2 and "+0.5966" in table2 and "-0.6659" in table2
    assert f"{joint.parameters.r:.5f}" in table2 and f"{joint.parameters.L:.5f}" in table2


def test_the_figures_are_pngs(joint, online, tmp_path):
    pytest.importorskip("matplotlib")
    from roamfree.experiments import lurch_report

    for path in (
        lurch_report.figure10(joint, tmp_path / "f10.png"),
        lurch_report.figure11(online, tmp_path / "f11.png"),
    ):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_roamfree_demo_help_lists_its_options(capsys):
    from roamfree.cli import main

    with pytest.raises(SystemExit) as done:
        main(["demo", "--help"])
    assert done.value.code == 0
    usage = capsys.readouterr().out
    for option in ("--seed", "--duration", "--out", "--window", "--scenario", "lurch", "diff-drive"):
        assert option in usage
