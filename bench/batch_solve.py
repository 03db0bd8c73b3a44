"""Batch-solve benchmark: roamfree's calibration problem vs GTSAM on the same run.

For simulated runs of growing length (50 Hz diff-drive encoders, 1 Hz GPS with a 0.3 m lever
arm, the demo's set-up) it builds roamfree's batch problem — one pose per encoder reading,
wheel radius and baseline free — and solves it with Gauss-Newton and Levenberg-Marquardt from
the paper's initial guesses (and with PCG, block-Jacobi preconditioned conjugate gradients, on
the shorter runs only: its CG iterations per step grow with the run length). On the same run, GTSAM (the peer) solves the closest graph it has
factors for: the same poses, one `BetweenFactorPose3` per encoder interval (the relative
motion the encoders imply with the initial r, L, with the same 6-D information as roamfree's
edge), one `GPSFactorArm` per GPS fix, the first pose held by a tight prior, from the same
initial values. GTSAM's graph has no calibration parameters, so it is slightly smaller (two
dense columns fewer); the comparison is of time per iteration of a sparse solve of the same
size and sparsity, and is reported as a ratio.

The per-iteration time is split as the solver's `SolveStats.timings` reports it: linearization
(every factor's residual and Jacobians — hand-written for the diff-drive and GPS edges,
see ``sensors/jacobian.rs`` — in parallel over chunks of factors), assembly
(the scatter into the cached sparse pattern) and the linear solve (numeric Cholesky and
triangular solves, or CG), plus the cost evaluations of the candidate steps; µs/edge is the
whole iteration's time over the number of edges.

Prints a markdown table; copy it into bench/RESULTS.md with the machine and the date.
"""

from __future__ import annotations

import os

# numpy's OpenBLAS threads spin for a while after each call; on a 2-core machine they take a core
# from whichever solver runs next (measured: sphere2500 in 0.38 s instead of 0.23 s). Before numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import platform
import statistics
import time

import numpy as np
import roamfree as rf
from roamfree import sim

GUESS_R, GUESS_L = 0.150, 0.500


def build_roamfree(scenario, encoders, gps, method):
    RF = rf.FusionProblem(t0=scenario.t0, x0=[0, 0, 0, 1, 0, 0, 0], solver=method)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [GUESS_R], fixed=False)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [GUESS_L], fixed=False)
    RF.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    RF.set_sensor_displacement("GPS", [0.3, 0.0, 0.0], fixed=True)
    for t, z in zip(encoders.t, encoders.z):
        RF.add_measurement("Odo", t, z, encoders.cov)
    for t, z in zip(gps.t, gps.z):
        RF.add_measurement("GPS", t, z, gps.cov)
    return RF


def run_roamfree(scenario, encoders, gps, method, iterations):
    t_build = time.perf_counter()
    RF = build_roamfree(scenario, encoders, gps, method)
    t_build = time.perf_counter() - t_build
    RF.set_tolerances(0.0, 0.0, 0.0, 0.0)  # run the whole budget: time per iteration is what we measure
    RF.estimate(iterations=iterations)
    s = RF.stats
    return {
        "build": t_build,
        "seconds": s.seconds,
        "timings": s.timings,
        "iterations": s.iterations,
        "edges": s.edges,
        "cg_iterations": s.cg_iterations,
        "unknowns": s.tangent_dim,
        "final_cost": s.final_cost,
        "r": float(RF.get_parameter("Odo_r")[0]),
        "L": float(RF.get_parameter("Odo_L")[0]),
    }


def run_gtsam(scenario, encoders, gps, iterations):
    import gtsam

    dt = 1.0 / 50.0
    X = lambda k: gtsam.symbol("x", k)  # noqa: E731
    graph = gtsam.NonlinearFactorGraph()
    initial = gtsam.Values()
    pose = gtsam.Pose3()
    initial.insert(X(0), pose)
    graph.add(gtsam.PriorFactorPose3(X(0), pose, gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    # the 6-D information of roamfree's diff-drive edge, in pose-delta units (rot, trans)
    odo_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.01 * dt, 0.01 * dt, 0.02, 0.01 * dt, 0.01 * dt, 0.01]))
    for k, z in enumerate(encoders.z, start=1):
        v = GUESS_R / 2 * (z[0] + z[1])
        w = GUESS_R / GUESS_L * (z[1] - z[0])
        delta = gtsam.Pose3(
            gtsam.Rot3.Rz(w * dt), np.array([v * dt * np.cos(w * dt / 2), v * dt * np.sin(w * dt / 2), 0.0])
        )
        graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), delta, odo_noise))
        pose = pose.compose(delta)
        initial.insert(X(k), pose)
    gps_noise = gtsam.noiseModel.Isotropic.Sigma(3, 0.02)
    for t, z in zip(gps.t, gps.z):
        k = int(round((t - scenario.t0) / dt))
        graph.add(gtsam.GPSFactorArm(X(k), gtsam.Point3(*z), gtsam.Point3(0.3, 0.0, 0.0), gps_noise))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(iterations)
    params.setRelativeErrorTol(0.0)
    params.setAbsoluteErrorTol(0.0)
    start = time.perf_counter()
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    optimizer.optimize()
    seconds = time.perf_counter() - start
    return {"seconds": seconds, "iterations": optimizer.iterations(), "edges": graph.size()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--durations", type=float, nargs="+", default=[60, 120, 300, 600])
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--methods",
        nargs="+",
        default=["GAUSS_NEWTON", "LEVENBERG_MARQUARDT", "PCG"],
        choices=[m.value for m in rf.SolverMethod],
    )
    parser.add_argument(
        "--pcg-max-duration",
        type=float,
        default=60.0,
        help="run PCG only on runs up to this long (s); it needs ~n CG iterations per step",
    )
    parser.add_argument("--no-gtsam", action="store_true", help="skip the GTSAM column")
    args = parser.parse_args()
    try:
        if args.no_gtsam:
            raise ImportError
        import gtsam  # noqa: F401

        have_gtsam = True
    except ImportError:
        have_gtsam = False
        print("gtsam is not installed (pip install gtsam) or --no-gtsam: the peer column is left empty")

    print(
        f"machine: {platform.processor() or platform.machine()}, {platform.system()} {platform.release()}, "
        f"python {platform.python_version()}, date {time.strftime('%Y-%m-%d')}"
    )
    print()
    print(
        "| run (s) | edges | unknowns | solver | iterations | CG iterations | ms/iteration (median) | µs/edge "
        "| linearize / assembly / solve / cost (ms/iteration) | r error (mm) "
        "| L error (mm) | GTSAM LM ms/iteration | roamfree/GTSAM |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for duration in args.durations:
        scenario = sim.DiffDriveScenario(duration=duration, seed=0)
        encoders, gps = scenario.encoders(), scenario.gps(rate=1.0, displacement=(0.3, 0.0, 0.0), std=0.02)
        peer = None
        if have_gtsam:
            runs = [run_gtsam(scenario, encoders, gps, args.iterations) for _ in range(args.repeats)]
            peer = statistics.median(r["seconds"] / max(r["iterations"], 1) for r in runs)
        for method in (rf.SolverMethod(m) for m in args.methods):
            if method == rf.SolverMethod.PCG and duration > args.pcg_max_duration:
                continue
            runs = [run_roamfree(scenario, encoders, gps, method, args.iterations) for _ in range(args.repeats)]
            per_it = statistics.median(r["seconds"] / r["iterations"] for r in runs)
            split = {
                k: statistics.median(r["timings"][k] / r["iterations"] for r in runs)
                for k in ("linearize", "assembly", "factorize", "cost")
            }
            r0 = runs[0]
            split_col = " / ".join(f"{split[k] * 1000:.2f}" for k in ("linearize", "assembly", "factorize", "cost"))
            peer_cols = ("", "")
            if peer is not None and method == rf.SolverMethod.LEVENBERG_MARQUARDT:
                peer_cols = (f"{peer * 1000:.1f}", f"{per_it / peer:.2f}")
            print(
                f"| {duration:.0f} | {r0['edges']} | {r0['unknowns']} | {method.value} | {r0['iterations']} "
                f"| {r0['cg_iterations'] or ''} | {per_it * 1000:.1f} | {per_it / r0['edges'] * 1e6:.2f} | {split_col} "
                f"| {(r0['r'] - 0.159) * 1000:+.3f} | {(r0['L'] - 0.545) * 1000:+.3f} "
                f"| {peer_cols[0]} | {peer_cols[1]} |"
            )


if __name__ == "__main__":
    main()
