"""What a sensor defined in Python costs against the same sensor built in.

The diff-drive scenario (60 s, 50 Hz encoders as the master, r and L fixed) with a position
sensor 0.3 m ahead of the robot centre at 50 Hz, written twice: the built-in
``ABSOLUTE_POSITION`` (hand-written Jacobian) and a ``CustomSensorType`` with the same error
``e = p_S − z`` in NumPy (Jacobian by central differences: ``1 + 2 k`` calls of the function,
k = 6 for the pose). A third run without the position sensor is the baseline of the
linearization time. Each run does Gauss-Newton iterations with the stop rules off, so that
every run does the same number. Reported from the solver's own timings, median of
``--repeats``: the linearization of one position edge ((linearize time − the baseline's) /
edges), and what the Python sensor adds to a whole iteration per edge against the built-in one
(the baseline's iterations are not comparable: without positions its steps are damped).

    python bench/custom_sensor.py [--duration 60] [--iterations 5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import platform
import statistics

import numpy as np
import roamfree as rf
from roamfree import sim

LEVER_ARM = (0.3, 0.0, 0.0)


def position_error(state, parameters, z):
    return state.position - z


PY_POSITION = rf.CustomSensorType("PY_POSITION", position_error, reading_dims=[3], order="POSE")


def _problem(scenario, position_type):
    problem = rf.FusionProblem(t0=0.0, x0=list(scenario.pose_at(0.0)), solver=rf.SolverMethod.GAUSS_NEWTON)
    problem.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [scenario.r], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [scenario.L], fixed=True)
    enc = scenario.encoders()
    for t, z in zip(enc.t, enc.z):
        problem.add_measurement("Odo", t, z, enc.cov)
    edges = 0
    if position_type is not None:
        problem.add_sensor("Pos", type=position_type)
        problem.set_sensor_displacement("Pos", list(LEVER_ARM), fixed=True)
        gps = scenario.gps(rate=50.0, displacement=LEVER_ARM, std=0.02)
        for t, z in zip(gps.t, gps.z):
            problem.add_measurement("Pos", t, z, gps.cov)
        edges = len(gps.t)
    problem.set_tolerances(0.0, 0.0, 0.0, 0.0)
    return problem, edges


def _per_iteration(scenario, position_type, iterations):
    problem, edges = _problem(scenario, position_type)
    problem.estimate(iterations=iterations)
    stats = problem.stats
    n = max(stats.iterations, 1)
    return edges, stats.seconds / n, stats.timings.get("linearize", 0.0) / n


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    opts = parser.parse_args()
    scenario = sim.DiffDriveScenario(duration=opts.duration, seed=0)
    runs = {"baseline (encoders only)": None, "ABSOLUTE_POSITION (built in)": rf.SensorType.ABSOLUTE_POSITION}
    runs["PY_POSITION (Python, central differences)"] = PY_POSITION
    results = {}
    for name, kind in runs.items():
        samples = [_per_iteration(scenario, kind, opts.iterations) for _ in range(opts.repeats)]
        edges = samples[0][0]
        results[name] = (edges, statistics.median(s[1] for s in samples), statistics.median(s[2] for s in samples))
    base = results["baseline (encoders only)"]
    print(f"# custom sensor cost ({platform.node()}, {platform.processor() or platform.machine()})")
    print(f"# {opts.duration:g} s, {opts.iterations} GN iterations per run, median of {opts.repeats}")
    print("| run | position edges | ms per iteration | linearize ms per iteration | linearize µs per position edge |")
    print("|---|---|---|---|---|")
    for name, (edges, seconds, linearize) in results.items():
        per_edge = f"{(linearize - base[2]) / edges * 1e6:.2f}" if edges else "—"
        print(f"| {name} | {edges} | {seconds * 1e3:.1f} | {linearize * 1e3:.1f} | {per_edge} |")
    built = results["ABSOLUTE_POSITION (built in)"]
    custom = results["PY_POSITION (Python, central differences)"]
    extra = (custom[1] - built[1]) / custom[0] * 1e6
    print(f"\nthe Python sensor adds {extra:.0f} µs per edge to an iteration against the built-in one")
    np.testing.assert_equal(
        results["ABSOLUTE_POSITION (built in)"][0], results["PY_POSITION (Python, central differences)"][0]
    )


if __name__ == "__main__":
    main()
