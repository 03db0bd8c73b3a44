"""A world-fixed feature whose position was never added is initialized from its first reading
and the current pose estimate (the paper's listing 4 does it by hand), then estimated like any
other parameter: a SLAM-style log needs no user code for it."""

import numpy as np
import roamfree as rf
from roamfree import sim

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
