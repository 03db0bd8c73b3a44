"""LURCH benchmark: the paper's section 6 on the simulated wheelchair (roamfree.sim.lurch).

1. Calibration solve: the first 60 s of the log as one batch (~5300 edges, ~18 000 unknowns),
   Levenberg-Marquardt from Table 2's guesses, all at once ("joint") and in the paper's sequence
   (three solves); edges, unknowns, iterations, wall and CPU time of the ``estimate`` calls,
   median of ``--repeats`` runs. The paper: ~5000 edges in < 2 s per problem; the project's
   goal: < 50 ms.
2. Online run: 10 s window, Gauss-Newton, ``estimate(iterations=5)`` after every 0.1 s of log,
   the calibrated parameters fixed, the markers tracked online; latency median and 99th
   percentile over the estimates made once the window is full, and ``add_measurement`` per call.
3. ``add_measurement`` per call in batch mode, split into the Python of ``api.py`` and the
   binding call it makes (``_core.add_measurement_as_is``: the arrays read in place, the core's
   checks, the edge), per reading type: two problems fed the same readings, one through the API
   and one through the binding, in alternate chunks of 200 calls (25 for one marker's
   readings), the best chunk of each (the least disturbed by the shared machine's load); the
   API's own pieces alone (best of 5 x 20000 calls); and a PyO3 round trip that does nothing
   (``_core.window_info()``). ``--only add_measurement`` runs this section alone.

Peer (same run, same process, GTSAM from its PyPI wheel): the same readings as factors with the
calibration held at roamfree's estimate (GTSAM has no factors with these calibration
parameters; ``bench/batch_solve.py`` compares the same way). One Pose3 per encoder tick, a
tight prior on the first; per encoder interval a BetweenFactorPose3 (the arc of the wheel
speeds, sigmas from the quantization variance and the 0.01 kinematic-constraint std, times dt);
per scan-matching reading a BetweenFactorPose3 over the interval ending at it (the body twist
with lever arm and mount undone, times dt; variance 1 on the unmeasured components, as
roamfree's reading has); per marker sighting a BearingRangeFactor3D to a Point3 (the reading
moved to the body frame through the camera's geometry, the landmark initialised from its first
sighting; sigma 0.005 d^2 as range and as bearing times range). Batch:
LevenbergMarquardtOptimizer with the tolerances at 0 and at most as many iterations as
roamfree's joint run took (it starts from dead reckoning with the calibrated values, so it stops
sooner, when no step decreases the error). Online: BatchFixedLagSmoother (LM, at most 5
iterations per update, 10 s lag) updated in lockstep with roamfree, one ``update`` per 0.1 s.

Prints markdown tables; copy them into bench/RESULTS.md with the machine and the date.
"""

from __future__ import annotations

import os

# numpy's OpenBLAS threads spin for a while after each call; on a 2-core machine they take a core
# from whichever solver runs next (measured: sphere2500 in 0.38 s instead of 0.23 s). Before numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import math
import platform
import statistics
import sys
import time
import timeit
from pathlib import Path

import numpy as np
import roamfree as rf
from roamfree import sim
from roamfree.experiments import lurch_setup as setup
from roamfree.sim import lurch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from online_latency import arc_pose3, machine, twist_pose3  # noqa: E402

WINDOW, LAG, PERIOD = 60.0, 10.0, 0.1
CONSTRAINT_STD = 0.01


# --- 1. calibration -----------------------------------------------------------------------------


def calibrate_timed(scenario, mode):
    """One calibration run; per stage (edges, unknowns, iterations, wall s, CPU s), parameters.
    ``mode``: "joint", "sequence" (Levenberg-Marquardt) or "joint, dogleg"."""
    solver = rf.SolverMethod.DOGLEG if mode.endswith("dogleg") else rf.SolverMethod.LEVENBERG_MARQUARDT
    RF = setup.make_problem(scenario, setup.LurchParameters.initial_guess(), free=setup.GROUPS, solver=solver)
    feed = setup.ReadingFeed.from_scenario(scenario)
    feed.feed_until(RF, scenario.t0 + WINDOW)
    plan = [("camera",), ("camera", "kinematics"), tuple(setup.GROUPS)] if mode == "sequence" else [tuple(setup.GROUPS)]
    stages = []
    for free in plan:
        setup.set_free(RF, free)
        wall, cpu = time.perf_counter(), time.process_time()
        RF.estimate(iterations=100)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        s = RF.stats
        stages.append((s.edges, s.tangent_dim, s.iterations, wall, cpu, s.rejected_steps, s.timings["factorize"]))
    return stages, setup.parameters_of(RF), feed


def calibration_table(scenario, repeats):
    rows, params = [], None
    for mode in ("joint", "sequence", "joint, dogleg"):
        runs = [calibrate_timed(scenario, mode) for _ in range(repeats)]
        stages = [r[0] for r in runs]
        params = runs[0][1] if mode == "joint" else params
        its = sum(st[2] for st in stages[0])
        wall = statistics.median(sum(st[3] for st in run) for run in stages)
        cpu = statistics.median(sum(st[4] for st in run) for run in stages)
        p = runs[0][1]
        refused = sum(st[5] for st in stages[0])
        factorize = statistics.median(sum(st[6] for st in run) for run in stages)
        rows.append((mode, stages[0][-1][0], stages[0][-1][1], len(stages[0]), its, refused, wall, cpu, factorize, p))
    return rows, params, runs[0][2]


# --- GTSAM, the peer ------------------------------------------------------------------------------


def gtsam_factors(scenario, parameters, feed, until):
    """Per reading up to ``until`` (time order): (t, factor, new values {key: value}, whether the
    new value is a landmark)."""
    import gtsam

    X, Lm = (lambda k: gtsam.symbol("x", k)), (lambda i: gtsam.symbol("l", i))
    dt, r, L = scenario.dt, parameters.r, parameters.L
    sigma_wheel = math.sqrt(feed.encoders.cov[0, 0])
    sv, sw, c = r / 2 * math.sqrt(2) * sigma_wheel, r / L * math.sqrt(2) * sigma_wheel, CONSTRAINT_STD
    enc_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([c, c, sw, sv, c, c]) * dt)
    laser_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([1.0, 1.0, 0.01, 0.01, 0.01, 1.0]) * dt)
    lasers = {
        f"Hokuyo_{side}": (np.array(lurch.LASER_DISPLACEMENTS[side]), sim.quat_to_rot(parameters.laser(side)))
        for side in ("left", "right")
    }
    S_c, R_c = np.array(lurch.CAMERA_DISPLACEMENT), sim.quat_to_rot(parameters.camera)
    start = gtsam.Pose3(gtsam.Rot3.Quaternion(*scenario.start_pose[3:]), scenario.start_pose[:3])
    guess, seen = {0: start}, set()
    out = [
        (
            scenario.t0,
            gtsam.PriorFactorPose3(X(0), start, gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)),
            {X(0): start},
            False,
        )
    ]
    for name, readings, i in feed.entries(0, feed.position_after(until)):
        t, z = float(readings.t[i]), readings.z[i]
        k = int(round((t - scenario.t0) / dt))
        if name == "Odo":
            delta = arc_pose3(gtsam, r / 2 * (z[0] + z[1]), r / L * (z[1] - z[0]), dt)
            guess[k] = guess[k - 1].compose(delta)
            out.append((t, gtsam.BetweenFactorPose3(X(k - 1), X(k), delta, enc_noise), {X(k): guess[k]}, False))
        elif name in lasers:
            S, R_os = lasers[name]
            w_o = R_os @ z[3:]
            v_o = R_os @ z[:3] - np.cross(w_o, S)
            factor = gtsam.BetweenFactorPose3(X(k - 1), X(k), twist_pose3(gtsam, v_o, w_o, dt), laser_noise)
            out.append((t, factor, {}, False))
        else:
            m = int(readings.ids[i])
            p_body = S_c + R_c @ z
            rng = float(np.linalg.norm(p_body))
            sigma = lurch.MARKER_STD_AT_1M * float(z @ z)
            noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma / rng, sigma / rng, sigma]))
            # from the reading (a bearing to a landmark at the pose itself is undefined)
            new = {} if m in seen else {Lm(m): guess[k].transformFrom(p_body)}
            seen.add(m)
            out.append((t, gtsam.BearingRangeFactor3D(X(k), Lm(m), gtsam.Unit3(p_body), rng, noise), new, True))
    return out


def gtsam_batch(scenario, parameters, feed, iterations):
    """ms per LM iteration of GTSAM on the calibration window's graph."""
    import gtsam

    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for _, factor, new, _ in gtsam_factors(scenario, parameters, feed, scenario.t0 + WINDOW):
        graph.add(factor)
        for key, value in new.items():
            values.insert(key, value)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(iterations)
    params.setRelativeErrorTol(0.0)
    params.setAbsoluteErrorTol(0.0)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    wall, cpu = time.perf_counter(), time.process_time()
    optimizer.optimize()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return graph.size(), optimizer.iterations(), wall, cpu


# --- 2. online --------------------------------------------------------------------------------


def online(scenario, parameters, peer):
    """roamfree and (``peer``) GTSAM's BatchFixedLagSmoother in lockstep over the whole log."""
    RF = setup.make_problem(scenario, parameters, fixed_lag_length=LAG, solver=rf.SolverMethod.GAUSS_NEWTON)
    feed = setup.ReadingFeed.from_scenario(scenario)
    steps = int(round(scenario.duration / PERIOD))
    ours, theirs, its, errors, adds, cpu_estimate, cpu_adds = [], [], [], [], [], [], []
    if peer:
        import gtsam

        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(5)
        smoother = gtsam.BatchFixedLagSmoother(LAG, lm)
        factors = gtsam_factors(scenario, parameters, setup.ReadingFeed.from_scenario(scenario), scenario.t_end)
        landmarks, next_factor = [], 0
    for step in range(1, steps + 1):
        until = scenario.t0 + step * PERIOD
        before, calls, cpu = feed.seconds_in_add, feed.calls, time.process_time()
        n = feed.feed_until(RF, until, clock=time.perf_counter)
        cpu_add = time.process_time() - cpu
        started, cpu = time.perf_counter(), time.process_time()
        pose = RF.estimate(iterations=5)
        latency, cpu = time.perf_counter() - started, time.process_time() - cpu
        t_newest, _ = RF.get_newest_pose()
        if until > scenario.t0 + LAG + 1e-9:
            ours.append(latency)
            its.append(RF.stats.iterations)
            adds.append((feed.seconds_in_add - before) / max(feed.calls - calls, 1) if n else 0.0)
            cpu_adds.append(cpu_add / max(n, 1))
            cpu_estimate.append(cpu)
        errors.append(np.linalg.norm(pose[:2] - scenario.pose_at(t_newest)[:2]))
        if peer:
            graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
            while next_factor < len(factors) and factors[next_factor][0] <= until + 1e-9:
                t, factor, new, is_landmark = factors[next_factor]
                next_factor += 1
                graph.add(factor)
                for key, value in new.items():
                    values.insert(key, value)
                    if is_landmark:
                        landmarks.append(key)
                    else:
                        stamps[key] = t
            for key in landmarks:  # never marginalize the landmarks, as roamfree's markers
                stamps[key] = until
            started = time.perf_counter()
            smoother.update(graph, values, stamps)
            if until > scenario.t0 + LAG + 1e-9:
                theirs.append(time.perf_counter() - started)
    return ours, its, errors, adds, theirs, cpu_estimate, cpu_adds


# --- 3. add_measurement -------------------------------------------------------------------------


def _problem_with_poses(scenario, feed, until):
    """A batch problem with the encoder readings up to ``until`` (their poses exist) and a
    sensor for marker M1."""
    RF = setup.make_problem(scenario, setup.LurchParameters.truth())
    for name, readings, i in feed.entries(0, feed.position_after(until)):
        if name == "Odo":
            RF.add_measurement(name, readings.t[i], readings.z[i], readings.covariance(i))
    RF.add_sensor("FM_1", type=rf.SensorType.FIXED_FEATURE_POSITION)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "FM_1_Fposition", list(lurch.MARKER_POSITIONS[0]), fixed=False)
    RF.share_geometric_parameters("FM_1", "Camera")
    return RF


def _per_call(adds, name, readings, first, chunk=200):
    """Microseconds per call of each ``add`` in ``adds`` (one problem each), on consecutive
    readings from ``first`` on, in chunks of ``chunk`` calls taken in turn (so the machine's
    load falls on all alike); the best chunk of each."""
    best = [math.inf] * len(adds)
    start = first
    while start + chunk <= len(readings):
        args = [
            (name, float(readings.t[i]), readings.z[i], readings.covariance(i)) for i in range(start, start + chunk)
        ]
        for k, add in enumerate(adds):
            began = time.perf_counter()
            for a in args:
                add(*a)
            best[k] = min(best[k], (time.perf_counter() - began) / chunk)
        start += chunk
    return [b * 1e6 for b in best]


def _python_pieces(name):
    """The pieces of api.py's add_measurement around the binding call, each best of 5 x 20000
    calls (microseconds): the sensor lookup and type checks, and the call of a Python method of
    the same four arguments that does nothing (the floor of any Python layer)."""

    def best(stmt):
        return min(timeit.repeat(stmt, number=20000, repeat=5)) / 20000 * 1e6

    class Empty:
        def add_measurement(self, sensor, t, z, cov):
            return None

    sensors, empty, args = {name: 0}, Empty().add_measurement, (name, 1.0, None, None)
    return {
        "lookup": best(lambda: sensors.get(name) if type(name) is str else None),
        "call": best(lambda: empty(*args)),
    }


def add_measurement_breakdown(scenario):
    """Per reading type: (kind, API us, binding us, Python pieces) in batch mode."""
    feed = setup.ReadingFeed.from_scenario(scenario)
    half = scenario.t0 + scenario.duration / 2
    cases = [
        ("encoder, master (2 values)", "Odo", feed.encoders, half),
        ("scan matching (6 values)", "Hokuyo_left", feed.lasers[0], scenario.t_end),
        ("marker (3 values)", "FM_1", feed.camera.select(feed.camera.ids == 0), scenario.t_end),
    ]
    rows = []
    for kind, name, readings, poses_until in cases:
        # the encoders create the poses of the second half; the others attach to existing ones
        first = int(np.searchsorted(readings.t, half + 1e-9)) if name == "Odo" else 0
        problems = [_problem_with_poses(scenario, feed, poses_until) for _ in range(2)]
        chunk = 200 if name != "FM_1" else 25
        us = _per_call(
            [problems[0].add_measurement, problems[1]._core.add_measurement_as_is], name, readings, first, chunk
        )
        rows.append((kind, us[0], us[1], _python_pieces(name)))
    RF = setup.make_problem(scenario, setup.LurchParameters.truth())
    round_trip = min(timeit.repeat(RF._core.window_info, number=20000, repeat=5)) / 20000 * 1e6
    return rows, round_trip


def pct(xs, q):
    return float(np.percentile(np.asarray(xs), q))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=240.0, help="online run, simulated seconds (default 240)")
    parser.add_argument("--repeats", type=int, default=3, help="calibration runs per mode (default 3)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-gtsam", action="store_true")
    parser.add_argument(
        "--only",
        choices=("calibration", "online", "add_measurement"),
        help="run one section (online alone: with the true calibration in place of the calibrated one)",
    )
    args = parser.parse_args()
    peer = not args.no_gtsam
    if peer:
        try:
            import gtsam  # noqa: F401
        except ImportError:
            print("gtsam is not installed (pip install gtsam): running without the peer")
            peer = False
    print(
        f"machine: {machine()}, {platform.system()} {platform.release()}, python {platform.python_version()}, "
        f"load average {' '.join(f'{x:.1f}' for x in __import__('os').getloadavg())}, {time.strftime('%Y-%m-%d %H:%M %Z')}"
    )
    scenario = sim.LurchScenario(duration=max(args.duration, WINDOW), seed=args.seed)
    if args.only in (None, "calibration"):
        params = calibration_section(scenario, args.repeats, peer)
    else:
        params = setup.LurchParameters.truth()
    if args.only in (None, "online"):
        online_section(scenario, params, peer)
    if args.only in (None, "add_measurement"):
        add_measurement_section(scenario)


def calibration_section(scenario, repeats, peer):
    print("\n### Calibration solve (first 60 s, from Table 2's guesses; LM unless named)\n")
    rows, params, feed = calibration_table(scenario, repeats)
    print(
        "| run | edges | unknowns | solves | iterations | refused steps | wall s (median) | CPU s (median) | factorizations s (median) | ms/iteration (wall) | r error mm | L error mm |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for mode, edges, unknowns, solves, its, refused, wall, cpu, factorize, p in rows:
        print(
            f"| roamfree {mode} | {edges} | {unknowns} | {solves} | {its} | {refused} | {wall:.2f} | {cpu:.2f} | {factorize:.3f} | "
            f"{wall / its * 1e3:.1f} | {(p.r - 0.159) * 1e3:+.3f} | {(p.L - 0.545) * 1e3:+.3f} |"
        )
    if peer:
        joint = rows[0]
        factors, its, wall, cpu = gtsam_batch(scenario, params, feed, joint[4])
        print(
            f"| GTSAM LM (calibration fixed) | {factors} factors | | 1 | {its} | | {wall:.2f} | {cpu:.2f} | | {wall / its * 1e3:.1f} | | |"
        )
        print(f"\nroamfree joint / GTSAM, ms per iteration: {joint[6] / joint[4] / (wall / its):.2f}")
    return params


def online_section(scenario, params, peer):
    print(f"\n### Online run ({scenario.duration:g} s, 10 s window, GN, estimate(iterations=5) at 10 Hz)\n")
    ours, its, errors, adds, theirs, cpu_estimate, cpu_adds = online(scenario, params, peer)
    print(
        "| estimator | estimates | iterations (median) | latency ms median | latency ms p99 | CPU ms median | "
        "newest-pose error max cm | add_measurement us/call median (CPU) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print(
        f"| roamfree GAUSS_NEWTON | {len(ours)} | {int(np.median(its))} | {np.median(ours) * 1e3:.1f} | "
        f"{pct(ours, 99) * 1e3:.1f} | {np.median(cpu_estimate) * 1e3:.1f} | {max(errors) * 100:.2f} | "
        f"{np.median(adds) * 1e6:.0f} ({np.median(cpu_adds) * 1e6:.0f}) |"
    )
    if peer:
        print(
            f"| GTSAM BatchFixedLagSmoother (LM, 5 it.) | {len(theirs)} | | {np.median(theirs) * 1e3:.1f} | {pct(theirs, 99) * 1e3:.1f} | | | (in update) |"
        )
        print(
            f"\nroamfree / GTSAM latency: median {np.median(ours) / np.median(theirs):.2f}, p99 {pct(ours, 99) / pct(theirs, 99):.2f}"
        )
    quarter = max(len(adds) // 4, 1)
    print(
        "add_measurement us/call, median CPU time over each quarter of the run: "
        + ", ".join(f"{np.median(cpu_adds[q * quarter : (q + 1) * quarter]) * 1e6:.0f}" for q in range(4))
    )


def add_measurement_section(scenario):
    print("\n### add_measurement per call, batch mode (best chunk, microseconds)\n")
    rows, round_trip = add_measurement_breakdown(scenario)
    print(
        "| reading | API call | binding call | Python in api.py (API - binding) | sensor lookup | empty Python method call |"
    )
    print("|---|---|---|---|---|---|")
    for kind, api_us, core_us, v in rows:
        print(
            f"| {kind} | {api_us:.2f} | {core_us:.2f} | {api_us - core_us:.2f} | {v['lookup']:.2f} | {v['call']:.2f} |"
        )
    print(f"\nan empty PyO3 round trip (_core.window_info()): {round_trip:.2f} us")


if __name__ == "__main__":
    main()
