"""Shared set-up for the Python API suites (test_api, test_bad_input, test_calibration).

The suites estimate from readings of :mod:`roamfree.sim` and judge the result against the
simulator's ground truth, so they need the same few things again and again:

* the diff-drive robot (true r = 0.159 m, L = 0.545 m, the paper's Table 2) and the paper's
  initial guesses (r = 0.150 m, L = 0.500 m);
* a builder for the standard problem: a ``DIFF_DRIVE_KINEMATIC`` master ``'Odo'`` (parameters
  ``Odo_r``, ``Odo_L``) and an ``ABSOLUTE_POSITION`` sensor ``'GPS'`` on a 0.3 m lever arm;
* time-ordered feeding of several sensors' readings, as a live system would deliver them;
* position RMSE against ground truth;
* a snapshot of everything a problem lets the caller observe (sensors, counts, parameters and
  their fixed flags, trajectory, last statistics), to show that a refused call changed nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pytest
import roamfree as rf
from roamfree import sim

#: The diff-drive robot of the calibration tests (the paper's Table 2).
TRUE_R = 0.159
TRUE_L = 0.545
#: The paper's initial guesses, from direct inspection of the robot.
GUESS_R = 0.150
GUESS_L = 0.500
#: GPS antenna: 0.3 m ahead of the odometric centre, 2 cm noise per axis, 1 Hz.
GPS_LEVER_ARM = (0.3, 0.0, 0.0)
GPS_STD = 0.02
GPS_RATE = 1.0

MASTER = "Odo"
GPS = "GPS"


class Event(NamedTuple):
    """One reading as it reaches ``add_measurement``."""

    t: float
    sensor: str
    z: np.ndarray
    cov: np.ndarray


def time_ordered(streams: Sequence[tuple[str, sim.Readings]]) -> list[Event]:
    """Merge readings of several sensors by timestamp.

    Readings with the same timestamp keep the order of ``streams`` (list the master first, so
    that a reading taken at a master tick finds its pose already there).
    """
    keyed = []
    for rank, (sensor, readings) in enumerate(streams):
        for i in range(len(readings)):
            keyed.append((float(readings.t[i]), rank, i, sensor, readings))
    keyed.sort(key=lambda k: (k[0], k[1], k[2]))
    return [Event(t, sensor, readings.z[i], readings.cov) for t, _, i, sensor, readings in keyed]


def feed(problem: rf.FusionProblem, events: Sequence[Event]) -> list[rf.MeasurementResult]:
    return [problem.add_measurement(e.sensor, e.t, e.z, e.cov) for e in events]


def encoder_gps_events(scenario: sim.DiffDriveScenario, gps_rate: float = GPS_RATE) -> list[Event]:
    """The demo's readings: 50 Hz encoders (sim default noise) and the lever-armed GPS."""
    encoders = scenario.encoders()
    gps = scenario.gps(rate=gps_rate, displacement=GPS_LEVER_ARM, std=GPS_STD)
    return time_ordered([(MASTER, encoders), (GPS, gps)])


def new_encoder_gps_problem(
    r: float = GUESS_R,
    L: float = GUESS_L,
    fixed: bool = False,
    solver: rf.SolverMethod = rf.SolverMethod.LEVENBERG_MARQUARDT,
    add_r: bool = True,
) -> rf.FusionProblem:
    """The standard problem, configured as in the paper's listings, without readings."""
    problem = rf.FusionProblem(fixed_lag_length=None, t0=0.0, x0=[0, 0, 0, 1, 0, 0, 0], solver=solver)
    problem.add_sensor(MASTER, type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    if add_r:
        problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, f"{MASTER}_r", [r], fixed=fixed)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, f"{MASTER}_L", [L], fixed=fixed)
    problem.add_sensor(GPS, type=rf.SensorType.ABSOLUTE_POSITION)
    problem.set_sensor_displacement(GPS, GPS_LEVER_ARM, fixed=True)
    return problem


def position_errors(problem: rf.FusionProblem, scenario: sim.DiffDriveScenario) -> np.ndarray:
    """Distance (m) of every estimated pose from the true pose at its timestamp."""
    t, poses = problem.get_trajectory()
    truth = scenario.pose_at(t)
    return np.linalg.norm(poses[:, :3] - truth[:, :3], axis=1)


def position_rmse(problem: rf.FusionProblem, scenario: sim.DiffDriveScenario) -> float:
    return float(np.sqrt(np.mean(position_errors(problem, scenario) ** 2)))


def snapshot(problem: rf.FusionProblem) -> dict[str, object]:
    """Everything the API lets a caller observe, copied."""
    times, poses = problem.get_trajectory()
    return {
        "sensors": problem.sensors,
        "counts": problem.counts,
        "parameters": {
            name: (np.array(value, copy=True), problem.is_parameter_fixed(name))
            for name, value in problem.parameters.items()
        },
        "times": np.array(times, copy=True),
        "poses": np.array(poses, copy=True),
        "newest": problem.get_newest_pose()[0],
        "stats": problem.stats,
    }


def assert_same_state(before: dict[str, object], after: dict[str, object]) -> None:
    """Exact equality: a refused call must not touch anything."""
    assert after["sensors"] == before["sensors"]
    assert after["counts"] == before["counts"]
    assert after["parameters"].keys() == before["parameters"].keys()
    for name, (value, fixed) in before["parameters"].items():
        value_after, fixed_after = after["parameters"][name]
        np.testing.assert_array_equal(value_after, value, err_msg=f"parameter {name} changed")
        assert fixed_after == fixed, f"fixed flag of parameter {name} changed"
    np.testing.assert_array_equal(after["times"], before["times"])
    np.testing.assert_array_equal(after["poses"], before["poses"])
    assert after["newest"] == before["newest"]
    assert after["stats"] == before["stats"]


@pytest.fixture(scope="session")
def demo_scenario() -> sim.DiffDriveScenario:
    """The diff-drive calibration run: 60 s (two eights), 50 Hz encoders, seed 0."""
    return sim.DiffDriveScenario(duration=60.0, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=0)


@pytest.fixture(scope="session")
def short_scenario() -> sim.DiffDriveScenario:
    """20 s of the demo robot: enough to calibrate r and L, quick to rebuild many times."""
    return sim.DiffDriveScenario(duration=20.0, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=0)
