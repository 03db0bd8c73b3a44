"""Online latency benchmark: time of `estimate(iterations=5)` in a 10 s fixed-lag window, vs GTSAM.

The set-up: a diff-drive robot (the simulator's eight) with
50 Hz wheel encoders as master (r, L known), two 10 Hz GENERIC_ODOMETER velocity sensors (laser
odometers at the front corners, displacement [0.75, +-0.25, 0], yaw +-90 deg, misalignment
known) and a camera at [0.2, 0, 0.3] that sees the simulator's 8 ground markers within 4 m at
10 Hz (FIXED_FEATURE_POSITION, one sensor `FM_<id>` per marker sharing the camera's geometry,
the marker positions free, initialised at their first sighting from the current pose estimate).
Readings are fed in time order; after every 0.1 s of simulated readings the estimator runs
`estimate(iterations=5)` (10 Hz of simulated time) and the wall time of that call is recorded.
Only calls made once the window is full (t > lag) are in the statistics. All estimators (the
roamfree solvers and the peers) run in the same process in lockstep, one 0.1 s cycle each in
turn, so that the varying load of a shared machine falls on all of them alike; `--pause S`
sleeps S seconds after each one's cycle, as a tracker fed at 10 Hz idles between its updates
(an update after idling starts with colder caches), and `--peers` picks the GTSAM smoothers.
`--repeats N` runs the whole lockstep N times: the latency tables pool the N runs' estimates,
and a table gives each run's ratio to each peer and their median (one run's ratio moves by
±0.2 with a shared machine's load).
The time of the `add_measurement` calls of each 0.1 s is reported separately (marginalization
of the poses that leave the window happens there or in `estimate`, depending on the
implementation; the `cycle` columns cover both).

Peer (GTSAM, same process, same readings): the analogous pose graph in a GTSAM fixed-lag
smoother with a 10 s lag, updated at the same 10 Hz with the factors of the same 0.1 s:
  * one Pose3 per encoder tick, a tight PriorFactorPose3 on the first;
  * one BetweenFactorPose3 per encoder interval: the arc the wheel speeds imply (true r, L),
    sigmas propagated from the encoder noise (and roamfree's default 0.01 kinematic-constraint
    std for v_y, v_z, w_x, w_y), times dt;
  * one BetweenFactorPose3 per laser reading over the encoder interval that ends at the
    reading (roamfree attaches an order-1 reading to that interval): the body twist recovered
    from the sensor-frame twist (lever arm and mount rotation undone) times dt, sigmas std*dt;
  * one BearingRangeFactor3D per marker sighting from the pose at that tick to a Point3
    landmark (the reading moved to the body frame by the camera's lever arm; bearing sigma
    0.01 m / range, range sigma 0.01 m: the 1 cm Cartesian noise), landmarks initialised at
    their first sighting, and their timestamps refreshed at every update so that they are
    never marginalized (like roamfree's constant marker parameters).
GTSAM's `IncrementalFixedLagSmoother` (iSAM2 inside: one incremental Gauss-Newton step per
update, relinearization threshold 0.1 / skip 10, the defaults) and `BatchFixedLagSmoother`
(Levenberg-Marquardt on the whole window, at most 5 iterations per update, like
estimate(iterations=5)) are timed per `update` call; the graph insertion of the new factors
is inside that call, their construction in Python is not.

Prints a markdown table; copy it into bench/RESULTS.md with the machine and the date.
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
import subprocess
import time

import numpy as np
import roamfree as rf
from _lockstep import in_turn
from roamfree import sim

R_TRUE, L_TRUE = 0.159, 0.545
RATE = 50.0
DT = 1.0 / RATE
LAG = 10.0
ESTIMATE_PERIOD = 0.1
LASERS = {"LaserL": ((0.75, 0.25, 0.0), 90.0), "LaserR": ((0.75, -0.25, 0.0), -90.0)}
LASER_STD_V, LASER_STD_W = 0.02, 0.01
CAMERA = (0.2, 0.0, 0.3)
FEATURE_STD = 0.01
ENC_STD = 0.05
CONSTRAINT_STD = 0.01


def machine():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name"))
    except Exception:  # noqa: BLE001
        model = platform.processor() or platform.machine()
    return model


def readings(duration, seed):
    """All readings of the run, time-ordered: (t, tick, sensor, z, cov, marker id or None)."""
    sc = sim.DiffDriveScenario(duration=duration, r=R_TRUE, L=L_TRUE, seed=seed)
    enc = sc.encoders(std=ENC_STD)
    items = [(t, int(round(t * RATE)), 0, "Odo", z, enc.cov, None) for t, z in zip(enc.t, enc.z)]
    for name, (S, yaw) in LASERS.items():
        q = rf.rpy_degrees_to_quaternion(0, 0, yaw)
        od = sc.odometer(rate=10.0, displacement=S, misalignment=q, std_v=LASER_STD_V, std_w=LASER_STD_W, name=name)
        items += [(t, int(round(t * RATE)), 1, name, z, od.cov, None) for t, z in zip(od.t, od.z)]
    feats = sc.features(displacement=CAMERA, rate=10.0, max_range=4.0, std=FEATURE_STD, name="camera")
    items += [
        (t, int(round(t * RATE)), 2, f"FM_{i}", z, feats.cov, int(i)) for t, z, i in zip(feats.t, feats.z, feats.ids)
    ]
    items.sort(key=lambda it: (it[1], it[2], it[3]))
    return sc, items


def batches(items, duration):
    """Readings grouped per 0.1 s of simulated time: [(t_estimate, [items])]."""
    out, j, per = [], 0, int(round(ESTIMATE_PERIOD * RATE))
    n_batches = int(round(duration / ESTIMATE_PERIOD))
    for b in range(1, n_batches + 1):
        last_tick = b * per
        group = []
        while j < len(items) and items[j][1] <= last_tick:
            group.append(items[j])
            j += 1
        out.append((last_tick * DT, group))
    return out


def rotate(q, v):
    return sim.quat_to_rot(q) @ np.asarray(v, dtype=float)


def window_rmse(scenario, times, positions):
    truth = scenario.pose_at(np.asarray(times))[:, :3]
    err = np.linalg.norm(np.asarray(positions) - truth, axis=1)
    return float(np.sqrt(np.mean(err**2))), float(err[-1])


# ---------------------------------------------------------------------------------------------
# roamfree
# ---------------------------------------------------------------------------------------------


def run_roamfree(scenario, groups, method, full_budget=False, threshold=None):
    RF = rf.FusionProblem(fixed_lag_length=LAG, t0=0.0, solver=method, keep_history=False)
    if threshold is not None:
        RF.set_relinearization_threshold(threshold)
    if full_budget:
        RF.set_tolerances(0.0, 0.0, 0.0, 0.0)  # always run the 5 iterations
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [R_TRUE], fixed=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [L_TRUE], fixed=True)
    for name, (S, yaw) in LASERS.items():
        RF.add_sensor(name, type=rf.SensorType.GENERIC_ODOMETER)
        RF.set_sensor_displacement(name, S, fixed=True)
        RF.set_sensor_misalignment(name, [0.0, 0.0, yaw], fixed=True)
    RF.add_sensor("Camera", type=rf.SensorType.FIXED_FEATURE_POSITION)
    RF.set_sensor_displacement("Camera", CAMERA, fixed=True)
    markers = set()
    est_times, add_times, iters, edges, cg, statuses, parts = [], [], [], [], [], {}, []
    for t_est, group in groups:
        start = time.perf_counter()
        for t, _k, _o, sensor, z, cov, mid in group:
            if mid is not None and mid not in markers:
                # first sighting: the marker where the current estimate of the pose puts it
                pose = RF.predict(t)
                guess = pose[:3] + rotate(pose[3:], np.asarray(CAMERA) + z)
                RF.add_sensor(sensor, type=rf.SensorType.FIXED_FEATURE_POSITION)
                RF.add_parameter(rf.ParameterType.EUCLIDEAN_3D, f"{sensor}_Fposition", guess, fixed=False)
                RF.share_geometric_parameters(sensor, "Camera")
                markers.add(mid)
            res = RF.add_measurement(sensor, t, z, cov)
            statuses[res.status.value] = statuses.get(res.status.value, 0) + 1
        t_add = time.perf_counter() - start
        start = time.perf_counter()
        RF.estimate(iterations=5)
        t_solve = time.perf_counter() - start
        if t_est > LAG + 1e-9:
            est_times.append(t_solve)
            add_times.append(t_add)
            iters.append(RF.stats.iterations)
            edges.append(RF.stats.edges)
            cg.append(getattr(RF.stats, "cg_iterations", 0))
            parts.append(RF.stats.timings)
        yield  # lockstep: every estimator does its 0.1 s before any does the next
    tw, xw = RF.get_window()
    rmse, last = window_rmse(scenario, tw, xw[:, :3])
    marker_err = [
        np.linalg.norm(RF.get_parameter(f"FM_{i}_Fposition") - scenario.default_feature_positions()[i])
        for i in sorted(markers)
    ]
    return {
        "est": est_times,
        "add": add_times,
        "iters": iters,
        "edges": edges,
        "cg": cg,
        "poses": len(tw),
        "rmse": rmse,
        "last": last,
        "marker_rmse": float(np.sqrt(np.mean(np.square(marker_err)))),
        "statuses": statuses,
        "markers": len(markers),
        "parts": parts,
    }


# ---------------------------------------------------------------------------------------------
# GTSAM
# ---------------------------------------------------------------------------------------------


def arc_pose3(gtsam, v, w, dt):
    """Relative pose after moving dt at forward speed v, yaw rate w (planar arc)."""
    half = 0.5 * w * dt
    chord = v * dt * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)
    return gtsam.Pose3(gtsam.Rot3.Rz(w * dt), np.array([chord * math.cos(half), chord * math.sin(half), 0.0]))


def twist_pose3(gtsam, v_o, w_o, dt):
    """Relative pose of a constant 3-D body twist over dt (exponential map, rot first)."""
    return gtsam.Pose3.Expmap(np.concatenate([w_o, v_o]) * dt)


def run_gtsam(scenario, groups, kind):
    import gtsam

    X = lambda k: gtsam.symbol("x", k)  # noqa: E731
    Lm = lambda i: gtsam.symbol("l", i)  # noqa: E731
    if kind == "incremental":
        smoother = gtsam.IncrementalFixedLagSmoother(LAG, gtsam.ISAM2Params())
    else:
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(5)
        smoother = gtsam.BatchFixedLagSmoother(LAG, lm)

    sv = R_TRUE / 2 * math.sqrt(2) * ENC_STD
    sw = R_TRUE / L_TRUE * math.sqrt(2) * ENC_STD
    c = CONSTRAINT_STD
    enc_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([c, c, sw, sv, c, c]) * DT)
    laser_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([LASER_STD_W] * 3 + [LASER_STD_V] * 3) * DT)
    laser_geom = {
        name: (np.asarray(S), sim.quat_to_rot(rf.rpy_degrees_to_quaternion(0, 0, yaw)))
        for name, (S, yaw) in LASERS.items()
    }
    cam = np.asarray(CAMERA)

    guess = {0: gtsam.Pose3()}  # current best guess of every pose in the window
    landmarks = {}
    upd_times, sizes, iters = [], [], []
    first = True
    for t_est, group in groups:
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps = {}
        if first:
            values.insert(X(0), gtsam.Pose3())
            stamps[X(0)] = 0.0
            graph.add(gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
            first = False
        for t, k, _o, sensor, z, _cov, mid in group:
            if sensor == "Odo":
                v = R_TRUE / 2 * (z[0] + z[1])
                w = R_TRUE / L_TRUE * (z[1] - z[0])
                delta = arc_pose3(gtsam, v, w, DT)
                graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), delta, enc_noise))
                guess[k] = guess[k - 1].compose(delta)
                values.insert(X(k), guess[k])
                stamps[X(k)] = t
            elif mid is None:  # a laser: body twist over the interval ending at t
                S, R_os = laser_geom[sensor]
                w_o = R_os @ z[3:]
                v_o = R_os @ z[:3] - np.cross(w_o, S)
                graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), twist_pose3(gtsam, v_o, w_o, DT), laser_noise))
            else:
                p_body = cam + z
                rng = float(np.linalg.norm(p_body))
                noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([FEATURE_STD / rng, FEATURE_STD / rng, FEATURE_STD]))
                if mid not in landmarks:
                    landmarks[mid] = guess[k].transformFrom(p_body)
                    values.insert(Lm(mid), landmarks[mid])
                graph.add(gtsam.BearingRangeFactor3D(X(k), Lm(mid), gtsam.Unit3(p_body), rng, noise))
        for mid in landmarks:  # never marginalize the landmarks
            stamps[Lm(mid)] = t_est
        start = time.perf_counter()
        result = smoother.update(graph, values, stamps)
        t_upd = time.perf_counter() - start
        if t_est > LAG + 1e-9:
            upd_times.append(t_upd)
            iters.append(result.getIterations())
            sizes.append(smoother.getFactors().nrFactors())
        # refresh the guesses of the window from the estimate (new poses are composed on them)
        est = smoother.calculateEstimate()
        newest = max(guess)
        guess = {k: est.atPose3(X(k)) for k in guess if k >= newest - int(LAG * RATE) and est.exists(X(k))}
        yield
    est = smoother.calculateEstimate()
    ks = sorted(guess)
    pos = [est.atPose3(X(k)).translation() for k in ks]
    rmse, last = window_rmse(scenario, [k * DT for k in ks], pos)
    truth_lm = scenario.default_feature_positions()
    lm_err = [np.linalg.norm(est.atPoint3(Lm(i)) - truth_lm[i]) for i in sorted(landmarks)]
    return {
        "upd": upd_times,
        "factors": sizes,
        "iters": iters,
        "rmse": rmse,
        "last": last,
        "poses": len(ks),
        "marker_rmse": float(np.sqrt(np.mean(np.square(lm_err)))),
    }


def pct(xs, q):
    return float(np.percentile(np.asarray(xs), q))


def lockstep(scenario, groups, peer_kinds, methods, args):
    """One run of every estimator in the same process, in lockstep (each one's 0.1 s cycle in
    turn), so that the load of the shared machine falls on all of them alike: (roamfree's results
    by solver, the peers' by kind)."""
    runners = {("peer", kind): run_gtsam(scenario, groups, kind) for kind in peer_kinds}
    for m in methods:
        # PCG costs ~10x a Cholesky solve here: its all-5-iterations variant is left out; the
        # incremental method has no cost-based stop rules to switch off
        single = m in (rf.SolverMethod.PCG, rf.SolverMethod.INCREMENTAL)
        for full in (False,) if single else (False, True):
            label = m.value + (" (tolerances 0: all 5 iterations)" if full else "")
            runners[("roamfree", label)] = run_roamfree(scenario, groups, m, full_budget=full, threshold=args.threshold)

    def failed(key, e):
        print(f"{key[0]} {key[1]} failed: {type(e).__name__}: {e}")

    done = in_turn(runners, pause=args.pause, on_failure=failed)
    results = {k[1]: v for k, v in done.items() if k[0] == "roamfree"}
    peers = {k[1]: v for k, v in done.items() if k[0] == "peer"}
    return results, peers


def pooled(runs, samples):
    """Each estimator's entries from the first run that has it, with the per-estimate lists named
    in `samples` concatenated over the runs (a run where it failed adds nothing)."""
    out = {}
    for name in dict.fromkeys(name for run in runs for name in run):
        having = [run[name] for run in runs if name in run]
        out[name] = dict(having[0]) | {key: [x for entry in having for x in entry[key]] for key in samples}
    return out


def ratios_by_run(runs, labels):
    """Each run's estimate median and p99 over each peer's, and the median of the runs."""
    print()
    print("| roamfree solver | peer | run | estimate median / peer median | estimate p99 / peer p99 |")
    print("|---|---|---|---|---|")
    for name in runs[0][0]:
        for kind in runs[0][1]:
            pairs = []
            for k, (results, peers) in enumerate(runs):
                if name not in results or kind not in peers:
                    continue
                r, p = results[name], peers[kind]
                pairs.append(
                    (statistics.median(r["est"]) / statistics.median(p["upd"]), pct(r["est"], 99) / pct(p["upd"], 99))
                )
                print(f"| {name} | {labels[kind]} | {k + 1} | {pairs[-1][0]:.2f} | {pairs[-1][1]:.2f} |")
            if pairs:
                medians = [statistics.median(x[i] for x in pairs) for i in (0, 1)]
                print(f"| {name} | {labels[kind]} | median of {len(pairs)} | {medians[0]:.2f} | {medians[1]:.2f} |")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-gtsam", action="store_true")
    parser.add_argument(
        "--methods",
        default="GAUSS_NEWTON,LEVENBERG_MARQUARDT,PCG,INCREMENTAL",
        help="roamfree solvers, comma-separated (rf.SolverMethod names)",
    )
    parser.add_argument(
        "--peers",
        default="incremental,batch",
        help="GTSAM smoothers beside roamfree, comma-separated: incremental (iSAM2), batch",
    )
    parser.add_argument(
        "--pause",
        type=float,
        default=0.0,
        help="seconds asleep after each estimator's 0.1 s cycle (a 10 Hz tracker idles between updates)",
    )
    parser.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="INCREMENTAL's relinearization threshold (default: the library's)",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="runs of the whole lockstep: latencies pooled, and each run's ratio to the peers",
    )
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats: at least 1")

    print(
        f"machine: {machine()}, {platform.system()} {platform.release()}, python {platform.python_version()}, "
        f"date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    scenario, items = readings(args.duration, args.seed)
    groups = batches(items, args.duration)
    counts = {}
    for it in items:
        key = "encoders" if it[3] == "Odo" else ("lasers" if it[6] is None else "markers")
        counts[key] = counts.get(key, 0) + 1
    print(
        f"run: {args.duration:.0f} s simulated, lag {LAG:.0f} s, estimate every {ESTIMATE_PERIOD} s; readings "
        + ", ".join(f"{k} {v}" for k, v in counts.items())
        + f"; statistics over the {len([g for g in groups if g[0] > LAG + 1e-9])} estimates with t > {LAG:.0f} s"
        + (f"; {args.pause * 1e3:.0f} ms asleep after each estimator's cycle" if args.pause > 0 else "")
    )

    peer_kinds = []
    if not args.no_gtsam:
        try:
            import gtsam  # noqa: F401

            peer_kinds = [k.strip() for k in args.peers.split(",") if k.strip()]
            for kind in peer_kinds:
                if kind not in ("incremental", "batch"):
                    parser.error(f"--peers: unknown GTSAM smoother {kind!r} (incremental, batch)")
        except ImportError:
            print("gtsam is not installed (pip install gtsam): no peer columns")
    methods = [rf.SolverMethod(name.strip()) for name in args.methods.split(",") if name.strip()]
    runs = [lockstep(scenario, groups, peer_kinds, methods, args) for _ in range(args.repeats)]
    # the accuracies are deterministic (the first run's); the latencies pool the runs
    results = pooled([r[0] for r in runs], ("est", "add", "iters", "edges", "cg", "parts"))
    peers = pooled([r[1] for r in runs], ("upd", "factors", "iters"))
    results = {k: results[k] for k in sorted(results, key=lambda n: (n.split()[0] != "GAUSS_NEWTON", n))}

    print()
    print(
        "| solver | window poses | edges (median) | iterations (median; CG iterations per estimate for PCG) | ms/iteration (median) | estimate ms median | estimate ms p99 "
        "| add_measurement ms per 0.1 s (median) | cycle ms median | cycle ms p99 | window RMSE (mm) "
        "| newest pose error (mm) | marker RMSE (mm) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, r in results.items():
        cycle = [a + e for a, e in zip(r["add"], r["est"])]
        print(
            f"| roamfree {name} | {r['poses']} | {statistics.median(r['edges']):.0f} | {statistics.median(r['iters']):.0f}"
            f"{' (CG {:.0f})'.format(statistics.median(r['cg'])) if any(r['cg']) else ''} "
            f"| {statistics.median([e / max(i, 1) for e, i in zip(r['est'], r['iters'])]) * 1e3:.2f} "
            f"| {statistics.median(r['est']) * 1e3:.2f} | {pct(r['est'], 99) * 1e3:.2f} "
            f"| {statistics.median(r['add']) * 1e3:.2f} | {statistics.median(cycle) * 1e3:.2f} | {pct(cycle, 99) * 1e3:.2f} "
            f"| {r['rmse'] * 1e3:.1f} | {r['last'] * 1e3:.1f} | {r['marker_rmse'] * 1e3:.1f} |"
        )
    labels = {
        "incremental": "GTSAM IncrementalFixedLagSmoother (iSAM2)",
        "batch": "GTSAM BatchFixedLagSmoother (LM, 5 it.)",
    }
    for kind, p in peers.items():
        print(
            f"| {labels[kind]} | {p['poses']} | {statistics.median(p['factors']):.0f} factors | {statistics.median(p['iters']):.0f} "
            f"| {statistics.median([u / max(i, 1) for u, i in zip(p['upd'], p['iters'])]) * 1e3:.2f} "
            f"| {statistics.median(p['upd']) * 1e3:.2f} | {pct(p['upd'], 99) * 1e3:.2f} | (in update) "
            f"| {statistics.median(p['upd']) * 1e3:.2f} | {pct(p['upd'], 99) * 1e3:.2f} "
            f"| {p['rmse'] * 1e3:.1f} | {p['last'] * 1e3:.1f} | {p['marker_rmse'] * 1e3:.1f} |"
        )
    if peers and results:
        print()
        print(
            "| roamfree solver | peer | estimate median / peer median | estimate p99 / peer p99 | cycle median / peer median | cycle p99 / peer p99 |"
        )
        print("|---|---|---|---|---|---|")
        for name, r in results.items():
            cycle = [a + e for a, e in zip(r["add"], r["est"])]
            for kind, p in peers.items():
                pm, pp = statistics.median(p["upd"]), pct(p["upd"], 99)
                print(
                    f"| {name} | {labels[kind]} | {statistics.median(r['est']) / pm:.2f} | {pct(r['est'], 99) / pp:.2f} "
                    f"| {statistics.median(cycle) / pm:.2f} | {pct(cycle, 99) / pp:.2f} |"
                )
    if peers and results and len(runs) > 1:
        ratios_by_run(runs, labels)
    if results:
        names = ("setup", "linearize", "assembly", "factorize", "cost")
        print()
        print("Where a roamfree estimate's time goes (`stats.timings`, ms, medians over the estimates):")
        print()
        print("| solver | " + " | ".join(names) + " | rest of the estimate |")
        print("|---|" + "---|" * (len(names) + 1))
        for name, r in results.items():
            medians = [statistics.median(t.get(k, 0.0) for t in r["parts"]) * 1e3 for k in names]
            rest = statistics.median(e - sum(t.values()) for e, t in zip(r["est"], r["parts"])) * 1e3
            print(f"| {name} | " + " | ".join(f"{m:.2f}" for m in medians) + f" | {rest:.2f} |")
    for name, r in results.items():
        if set(r["statuses"]) - {"ATTACHED"}:
            print(f"note: roamfree {name} reading statuses {r['statuses']}")


if __name__ == "__main__":
    main()
