"""Streaming-memory benchmark: a 1-hour simulated stream through a 10 s fixed-lag window.

50 Hz diff-drive encoders (master, r and L known) and 1 Hz GPS with a 0.3 m lever arm, the
simulator's eight, fed in time order to `FusionProblem(fixed_lag_length=10, keep_history=False)`;
`estimate(iterations=N)` every P seconds of simulated time (defaults: N = 2 at 10 Hz; see
--iterations / --period). The simulator runs one simulated minute at a time (a 60 s
`DiffDriveScenario` per minute, t0 = 60 m, seed = m; 60 s is two periods of the eight, so each
minute starts where the previous one ended, to a sub-millimetre), so that its own arrays stay
small and constant and RSS measures the estimator. Every simulated minute it records the
process's current RSS (VmRSS from /proc/self/status) and peak RSS (getrusage ru_maxrss), the
window size (pose nodes in `get_window()`, edges from `stats`) and the position error of the
window against the ground truth; prints those at 5, 30 and 60 minutes (and the other
checkpoints asked for) and the growth between the first and the last checkpoint.

Prints markdown tables; copy them into bench/RESULTS.md with the machine and the date.
"""

from __future__ import annotations

import argparse
import gc
import platform
import resource
import subprocess
import time

import numpy as np
import roamfree as rf
from roamfree import sim

R_TRUE, L_TRUE = 0.159, 0.545
RATE = 50.0
LAG = 10.0
GPS_ARM = (0.3, 0.0, 0.0)
CHUNK = 60.0


def machine():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        return next(line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name"))
    except Exception:  # noqa: BLE001
        return platform.processor() or platform.machine()


def vm_rss_kib():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1


def max_rss_kib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux


def chunk_readings(minute, seed):
    """One simulated minute: the scenario and its readings, time-ordered (t, sensor, z, cov)."""
    sc = sim.DiffDriveScenario(duration=CHUNK, r=R_TRUE, L=L_TRUE, seed=seed * 100003 + minute, t0=minute * CHUNK)
    enc = sc.encoders()
    gps = sc.gps(rate=1.0, displacement=GPS_ARM, std=0.02)
    items = [(t, 0, "Odo", z, enc.cov) for t, z in zip(enc.t.tolist(), enc.z)]
    items += [(t, 1, "GPS", z, gps.cov) for t, z in zip(gps.t.tolist(), gps.z)]
    items.sort(key=lambda i: (i[0], i[1]))
    return sc, items


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=int, default=60)
    parser.add_argument("--iterations", type=int, default=2)
    parser.add_argument("--period", type=float, default=0.1, help="simulated seconds between estimates")
    parser.add_argument("--solver", default="GAUSS_NEWTON")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoints", type=int, nargs="+", default=[1, 5, 10, 20, 30, 40, 50, 60])
    args = parser.parse_args()
    checkpoints = sorted(c for c in set(args.checkpoints) if 1 <= c <= args.minutes)

    print(
        f"machine: {machine()}, {platform.system()} {platform.release()}, python {platform.python_version()}, "
        f"date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
    )
    print(
        f"run: {args.minutes} simulated minutes, 50 Hz encoders + 1 Hz GPS, lag {LAG:.0f} s, keep_history=False, "
        f"{args.solver} estimate(iterations={args.iterations}) every {args.period:g} s of simulated time"
    )

    RF = rf.FusionProblem(fixed_lag_length=LAG, t0=0.0, solver=rf.SolverMethod(args.solver), keep_history=False)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [R_TRUE], fixed=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [L_TRUE], fixed=True)
    RF.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    RF.set_sensor_displacement("GPS", GPS_ARM, fixed=True)

    n_est = int(args.minutes * CHUNK / args.period) + 2
    est_seconds = np.zeros(n_est)  # preallocated: the benchmark itself must not grow
    n_done = 0
    rows = []
    wall0 = time.perf_counter()
    baseline = (vm_rss_kib(), max_rss_kib())
    k_next = 1  # the next estimate runs once every reading up to k_next * period is in

    def estimate():
        nonlocal n_done
        start = time.perf_counter()
        RF.estimate(iterations=args.iterations)
        est_seconds[n_done] = time.perf_counter() - start
        n_done += 1

    for minute in range(args.minutes):
        sc, items = chunk_readings(minute, args.seed)
        for t, _o, sensor, z, cov in items:
            while t > k_next * args.period + 1e-9:
                estimate()
                k_next += 1
            res = RF.add_measurement(sensor, t, z, cov)
            if res.status != rf.MeasurementStatus.ATTACHED:
                raise RuntimeError(f"reading {sensor} at t={t} was {res.status.value}: {res.reason}")
        while k_next * args.period <= sc.t_end + 1e-9:  # the estimates due at the end of the minute
            estimate()
            k_next += 1
        if minute + 1 in checkpoints:
            gc.collect()
            tw, xw = RF.get_window()
            keep = tw >= sc.t0 - 1e-9  # the window lies in this minute (10 s < 60 s); guard anyway
            tw, xw = tw[keep], xw[keep]
            truth = sc.pose_at(np.clip(tw, sc.t0, sc.t_end))[:, :3]
            err = np.linalg.norm(xw[:, :3] - truth, axis=1)
            s = RF.stats
            rows.append(
                {
                    "minute": minute + 1,
                    "wall": time.perf_counter() - wall0,
                    "rss": vm_rss_kib(),
                    "maxrss": max_rss_kib(),
                    "poses": len(RF.get_window()[0]),
                    "edges": s.edges,
                    "unknowns": s.tangent_dim,
                    "rmse": float(np.sqrt(np.mean(err**2))),
                    "last": float(err[-1]),
                    "marg": RF.marginalizations,
                    "est_med": float(np.median(est_seconds[:n_done])),
                    "est_p99": float(np.percentile(est_seconds[:n_done], 99)),
                }
            )
            print(
                f"  minute {minute + 1}: wall {rows[-1]['wall']:.0f} s, VmRSS {rows[-1]['rss'] / 1024:.1f} MiB, "
                f"window {rows[-1]['poses']} poses / {s.edges} edges, RMSE {rows[-1]['rmse'] * 1e3:.1f} mm",
                flush=True,
            )
        del sc, items

    counts = RF.counts
    print()
    print(
        f"baseline before the first reading (numpy, roamfree, problem built): VmRSS {baseline[0] / 1024:.1f} MiB, "
        f"peak {baseline[1] / 1024:.1f} MiB; estimates {n_done}; marginalizations {RF.marginalizations}; "
        + "; ".join(
            f"{k}: attached {v['attached']}, waiting {v['waiting']}, rejected {v['rejected']}"
            for k, v in counts.items()
        )
    )
    print()
    print(
        "| simulated minute | wall (s) | VmRSS (MiB) | peak RSS ru_maxrss (MiB) | window poses | edges | unknowns "
        "| window position RMSE (mm) | newest pose error (mm) | estimate ms median (so far) | estimate ms p99 (so far) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['minute']} | {r['wall']:.0f} | {r['rss'] / 1024:.1f} | {r['maxrss'] / 1024:.1f} | {r['poses']} "
            f"| {r['edges']} | {r['unknowns']} | {r['rmse'] * 1e3:.1f} | {r['last'] * 1e3:.1f} "
            f"| {r['est_med'] * 1e3:.2f} | {r['est_p99'] * 1e3:.2f} |"
        )
    first = next((r for r in rows if r["minute"] == 5), rows[0])
    last = rows[-1]
    print()
    print(
        f"growth from minute {first['minute']} to minute {last['minute']}: VmRSS {(last['rss'] - first['rss']) / 1024:+.2f} MiB, "
        f"peak RSS {(last['maxrss'] - first['maxrss']) / 1024:+.2f} MiB "
        f"(window poses {first['poses']} -> {last['poses']}, edges {first['edges']} -> {last['edges']})"
    )


if __name__ == "__main__":
    main()
