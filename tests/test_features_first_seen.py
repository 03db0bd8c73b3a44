"""A world-fixed feature whose position was never added is initialized from its first reading
and the current pose estimate (the paper's listing 4 does it by hand), then estimated like any
other parameter: a SLAM-style log needs no user code for it.

Checked against closed forms (noise-free readings of a known feature from a known pose, the
sensor displaced and turned), on simulations against the simulator's landmarks, and, with
Gauss-Newton (the online default; a planar reading cannot see a landmark's height, which a
prior then holds), on the sparse-sightings SLAM log of test_online_sparse.py with no placement
code at all: the online estimate within the same 1.5 × batch bound."""

import numpy as np
import pytest
import roamfree as rf
from roamfree import sim
from roamfree.quaternions import quat_mul, quat_to_rot
from test_online_sparse import LAG, RATIO, landmark_grid, readings, run

LANDMARKS = np.array([[4.0, 2.0, 0.0], [-1.0, 5.0, 0.0], [6.0, -3.0, 0.0]])
RANGE_STD, BEARING_STD = 0.02, 0.01


def _problem():
    problem = rf.FusionProblem(solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    problem.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.159], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.545], fixed=True)
    problem.add_sensor("Laser", type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
    problem.set_sensor_displacement("Laser", [0.2, 0.0, 0.0], fixed=True)
    for i in range(len(LANDMARKS)):
        problem.add_sensor(f"L{i}", type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
        problem.share_geometric_parameters(f"L{i}", "Laser")
    return problem


def _range_bearing(scenario, t, landmark):
    """Planar range and bearing of a landmark from a laser 0.2 m ahead of the robot at t."""
    x, y, _, qw, qx, qy, qz = scenario.pose_at(t)
    heading = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    sx, sy = x + 0.2 * np.cos(heading), y + 0.2 * np.sin(heading)
    dx, dy = landmark[0] - sx, landmark[1] - sy
    return np.hypot(dx, dy), np.arctan2(dy, dx) - heading


def test_range_bearing_landmarks_are_placed_at_first_sight_and_then_estimated():
    scenario = sim.DiffDriveScenario(duration=20.0, seed=4)
    problem = _problem()
    rng = np.random.default_rng(7)
    enc = scenario.encoders()
    sightings = [(t, i) for t in np.arange(0.5, 20.0, 0.5) for i in range(len(LANDMARKS))]
    events = sorted([(t, 0, k) for k, t in enumerate(enc.t)] + [(t, 1, i) for t, i in sightings])
    for t, kind, k in events:
        if kind == 0:
            problem.add_measurement("Odo", t, enc.z[k], enc.cov)
        else:
            rho, beta = _range_bearing(scenario, t, LANDMARKS[k])
            z = [rho + RANGE_STD * rng.standard_normal(), beta + BEARING_STD * rng.standard_normal()]
            problem.add_measurement(f"L{k}", t, z, [RANGE_STD**2, BEARING_STD**2])
    # nobody added them: the first sighting of each did
    assert all(f"L{i}_Fposition" in problem.parameters for i in range(len(LANDMARKS)))
    problem.estimate(iterations=50)
    for i, landmark in enumerate(LANDMARKS):
        name = f"L{i}_Fposition"
        assert not problem.is_parameter_fixed(name), "initialized free, to be estimated"
        assert problem.get_counts(f"L{i}")["attached"] == len(np.arange(0.5, 20.0, 0.5))
        error = np.linalg.norm(problem.get_parameter(name)[:2] - landmark[:2])
        # 39 sightings of 2 cm / 10 mrad at ~5 m: a few cm at most, against metres of guess error
        assert error < 0.05, (name, error)


YAW = 0.7  # the robot's heading at the reading (rad)
POSE = np.array([1.0, -2.0, 0.3, np.cos(YAW / 2), 0.0, 0.0, np.sin(YAW / 2)])
DISPLACEMENT = np.array([0.4, 0.1, 0.2])
MISALIGNMENT = rf.rpy_degrees_to_quaternion(0.0, 10.0, -30.0)
FEATURE = np.array([3.0, 1.5, 0.8])


def sensor_frame():
    """(p_S, R_WS) of the sensor at POSE, from the definitions (p_S = p + R S, R_WS = R R_OS)."""
    r_wo = quat_to_rot(POSE[3:7])
    return POSE[:3] + r_wo @ DISPLACEMENT, r_wo @ quat_to_rot(MISALIGNMENT)


@pytest.fixture
def posed():
    """A problem whose first pose is POSE (t = 0), held there by a standing-still odometer
    reading at t = 1, with a feature sensor mounted at DISPLACEMENT / MISALIGNMENT."""

    def make(feature_type):
        p = rf.FusionProblem(t0=0.0, x0=POSE)
        p.add_sensor("Odo", rf.SensorType.GENERIC_ODOMETER, master=True)
        p.add_measurement("Odo", 1.0, np.zeros(6), np.full(6, 1e-6))
        p.add_sensor("M", feature_type)
        p.set_sensor_displacement("M", DISPLACEMENT)
        p.set_sensor_misalignment("M", MISALIGNMENT)
        return p

    return make


def test_a_position_reading_places_the_feature_where_it_says(posed):
    p = posed(rf.SensorType.FIXED_FEATURE_POSITION)
    p_s, r_ws = sensor_frame()
    z = r_ws.T @ (FEATURE - p_s)  # the model's noise-free reading
    assert p.add_measurement("M", 1.0, z, [1e-4] * 3).status == rf.MeasurementStatus.ATTACHED
    np.testing.assert_allclose(p.get_parameter("M_Fposition"), FEATURE, atol=1e-9)
    assert not p.is_parameter_fixed("M_Fposition")


def test_a_pose_reading_places_position_and_orientation(posed):
    p = posed(rf.SensorType.FIXED_FEATURE_POSE)
    p_s, r_ws = sensor_frame()
    q_wf = rf.rpy_degrees_to_quaternion(5.0, -20.0, 100.0)
    q_ws = quat_mul(POSE[3:7], MISALIGNMENT)
    q_sf = quat_mul(np.array([q_ws[0], *-q_ws[1:]]), q_wf)
    z = np.r_[r_ws.T @ (FEATURE - p_s), q_sf]
    p.add_measurement("M", 1.0, z, [1e-4] * 6)
    np.testing.assert_allclose(p.get_parameter("M_Fposition"), FEATURE, atol=1e-9)
    q = p.get_parameter("M_Forientation")
    assert abs(abs(float(np.dot(q, q_wf))) - 1.0) < 1e-12


def test_a_planar_range_bearing_reading_pins_only_the_height(posed):
    p = posed(rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
    p.set_sensor_misalignment("M", [1.0, 0.0, 0.0, 0.0])
    p_s, r_ws = sensor_frame()[0], quat_to_rot(POSE[3:7])
    rho, beta = 2.5, 0.4
    assert p.add_measurement("M", 1.0, [rho, beta], [1e-4, 1e-4]).status == rf.MeasurementStatus.ATTACHED
    expected = p_s + r_ws @ (rho * np.array([np.cos(beta), np.sin(beta), 0.0]))
    np.testing.assert_allclose(p.get_parameter("M_Fposition"), expected, atol=1e-9)
    # the height no planar reading sees is held by a prior: Gauss-Newton solves, F_z stays put
    p.add_measurement("M", 1.0, [rho, beta], [1e-4, 1e-4])
    p.estimate(iterations=3)
    assert p.get_parameter("M_Fposition")[2] == pytest.approx(expected[2], abs=1e-9)


def test_a_user_placed_feature_is_left_as_placed(posed):
    p = posed(rf.SensorType.FIXED_FEATURE_POSITION)
    p.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "M_Fposition", [9.0, 9.0, 9.0], fixed=True)
    p.add_measurement("M", 1.0, [0.0, 0.0, 1.0], [1e-4] * 3)
    np.testing.assert_array_equal(p.get_parameter("M_Fposition"), [9.0, 9.0, 9.0])


def test_a_reading_before_its_poses_waits_and_places_the_feature_when_they_come():
    p = rf.FusionProblem(t0=0.0)
    p.add_sensor("Odo", rf.SensorType.GENERIC_ODOMETER, master=True)
    p.add_sensor("M", rf.SensorType.FIXED_FEATURE_POSITION)
    assert p.add_measurement("M", 0.5, [1.0, 0.0, 0.0], [1e-4] * 3).status == rf.MeasurementStatus.WAITING
    assert "M_Fposition" not in p.parameters
    p.add_measurement("Odo", 1.0, np.zeros(6), np.full(6, 1e-6))
    p.estimate(iterations=1)  # attaches what waited
    np.testing.assert_allclose(p.get_parameter("M_Fposition"), [1.0, 0.0, 0.0], atol=1e-9)


def test_a_slam_log_needs_no_placement_code():
    """Seed 3 of the sparse-sightings log: the batch solution's landmarks within 5 cm of the
    simulator's (range σ 1 cm, bearing σ 0.15 rad, several sightings each), and the online
    newest pose within the issue's 1.5 × of the batch error, as with hand-placed landmarks."""
    solved: list = []
    batch = run(3, None, 50, online=False, place=False, keep=solved)
    online = run(3, LAG, 5, online=True, place=False)
    _, _, (_, _, ids, _) = readings(3)
    grid = landmark_grid()
    errors = [np.linalg.norm(solved[0].get_parameter(f"L{i}_Fposition") - grid[i]) for i in set(ids.tolist())]
    assert np.median(errors) < 0.05, errors
    assert online <= RATIO * batch, (online, batch)
