"""Real-log benchmark: roamfree and GTSAM on the UTIAS "Lost in the Woods" log, same readings.

The model, shared by every method (``bench/_woods.py``): wheel odometry (v, ω) at 10 Hz as the
master (roamfree ``GENERIC_ODOMETER``; GTSAM ``BetweenFactorPose2`` of the same arcs), laser
range-bearing to 17 landmarks from 0.219 m ahead of the robot centre (roamfree
``FIXED_FEATURE_RANGE_BEARING`` per landmark sharing the displacement; GTSAM
``BearingRangeFactor2D`` from the laser pose), Huber k = 1.345 on every range-bearing reading,
the data set's noise variances, the first pose held at Vicon's, landmark positions unknown and
initialized at their first reading from the current pose estimate.

Methods (``--methods``):

* ``rf-batch``, ``gtsam-lm``: Levenberg-Marquardt on the whole log from dead reckoning, at
  most 100 iterations, stopped at a relative cost decrease of 1e-5 (GTSAM's default rule;
  roamfree ``set_tolerances(1e-5)``); ``rf-dogleg``: the same batch with roamfree's dogleg.
* ``rf-fls``: roamfree's fixed-lag smoother, 10 s window, one ``estimate(iterations=5)`` per
  0.1 s of log, in two configurations: the incremental method with first-estimate Jacobians,
  relinearization threshold 0.001 and no deferred marginalization (the set-up
  ``docs/online.md`` recommends for this log), and Gauss-Newton with deferred marginalization
  at its default 1 cm; ``--variant`` replaces them by other configurations, e.g. ``--variant
  solver=LM iterations=20``, ``--variant iterations=5 --variant defer=none`` for Gauss-Newton
  beside no deferral).
* ``gtsam-bfls``: ``BatchFixedLagSmoother`` (10 s, LM to GTSAM's default convergence every
  update); ``gtsam-ifls``: ``IncrementalFixedLagSmoother`` (iSAM2, default parameters);
  ``gtsam-full`` (diagnosis): iSAM2 without marginalization, relinearized every update, the
  causal full-history reference an online method can at best reach.

The online methods run in lockstep (one 0.1 s step each in turn) in this process. Reported:
newest-pose ATE against Vicon (RMS position error of the estimate of the newest pose at each
update, Vicon-valid steps only; whole trajectory for batch; no alignment, x0 is Vicon's),
landmark errors of the final estimates against ``landmarks.csv``, latency of each update
(roamfree: ``estimate``, and the cycle with the step's ``add_measurement`` calls, where the
window's marginalization happens; GTSAM: ``update`` + ``calculateEstimate``) over the updates
with t > lag, and, for batch, iterations, solve and build time and the final cost evaluated by
the one cost function of ``_woods.cost``. A model-check table prices both models at the same
values. Copy the tables into bench/RESULTS.md with the machine and the date.
"""

from __future__ import annotations

import os

# numpy's OpenBLAS threads spin for a while after each call; on a 2-core machine they take a core
# from whichever solver runs next (measured: sphere2500 in 0.38 s instead of 0.23 s). Before numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import pickle
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _woods as W  # noqa: E402
import _woods_roamfree as R  # noqa: E402
from _lockstep import in_turn  # noqa: E402

BATCH = ("rf-batch", "rf-dogleg", "gtsam-lm")
ONLINE = ("rf-fls", "gtsam-bfls", "gtsam-ifls", "gtsam-full")
GTSAM_LABELS = {
    "gtsam-bfls": "GTSAM BatchFixedLagSmoother (LM to convergence)",
    "gtsam-ifls": "GTSAM IncrementalFixedLagSmoother (iSAM2)",
    "gtsam-full": "GTSAM iSAM2, full history (reference)",
}


def machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name"))
    except Exception:  # noqa: BLE001
        model = platform.processor() or platform.machine()
    try:
        commit = subprocess.run(
            ["git", "-C", str(Path(__file__).parent), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
    except Exception:  # noqa: BLE001
        commit = "?"
    return f"{model}, {platform.system()} {platform.release()}, python {platform.python_version()}, commit {commit}"


def pct(xs, q) -> float:
    return float(np.percentile(np.asarray(xs), q)) if len(xs) else float("nan")


def parse_variant(words) -> R.OnlineConfig:
    """``solver=LM iterations=20 lag=20 huber=none tol=1e-6 init=truth delay=5 every=100
    defer=none fej=on``."""
    kw = {}
    names = {"tol": "function_tolerance", "it": "iterations", "thr": "threshold"}
    for word in words:
        key, _, value = word.partition("=")
        key = names.get(key, key)
        if key in ("solver", "init"):
            kw[key] = value
        elif key in ("iterations", "delay", "every"):
            kw[key] = int(value)
        elif key in ("lag", "huber", "function_tolerance", "defer", "threshold"):
            kw[key] = None if value.lower() in ("none", "full") else float(value)
        elif key == "fej":
            if value.lower() not in ("on", "off"):
                raise SystemExit(f"--variant: fej takes on or off, not {value!r}")
            kw[key] = value.lower() == "on"
        else:
            raise SystemExit(f"--variant: unknown key {key!r} in {word!r}")
    return R.OnlineConfig(**kw)


# --- batch -------------------------------------------------------------------------------


def run_gtsam_batch(log: W.WoodsLog, huber) -> dict:
    import _woods_gtsam as G
    import gtsam

    start = time.perf_counter()
    graph, values, f = G.batch_graph(log, huber)
    build = time.perf_counter() - start
    start = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, gtsam.LevenbergMarquardtParams())
    result = opt.optimize()
    solve = time.perf_counter() - start
    P, L = G.read_values(f, result, log.steps, sorted(set(log.rb_id.tolist())))
    return {
        "poses": P,
        "landmarks": L,
        "build": build,
        "solve": solve,
        "iterations": opt.iterations(),
        "own_cost": graph.error(result),
    }


def batch_row(log, name, r, huber) -> dict:
    err = W.position_errors(log, np.arange(log.steps), r["poses"])
    lm = W.landmark_errors(log, r["landmarks"])
    return {
        "method": name,
        "ate": W.ate(err),
        "lm_median": float(np.median(lm)),
        "lm_max": float(lm.max()),
        "iterations": r["iterations"],
        "solve": r["solve"],
        "build": r["build"],
        "cost": W.cost(log, r["poses"], r["landmarks"], huber)["total"],
        "own_cost": r["own_cost"],
    }


def model_check(log, solutions: dict, huber) -> list:
    """Cost of both models (odometry and range-bearing parts) at the same values."""
    import _woods_gtsam as G

    odo, rb, f = G.split_graphs(log, huber)
    ids = sorted(set(log.rb_id.tolist()))
    points = {"Vicon truth": (log.truth, {j: log.landmarks[j] for j in ids})}
    points.update(solutions)
    rows = []
    for name, (P, L) in points.items():
        ours = W.cost(log, P, L, huber)
        values = G.values_of(f, P, L)
        rows.append((name, ours["odometry"], odo.error(values), ours["range_bearing"], rb.error(values)))
    return rows


# --- online ------------------------------------------------------------------------------


def online_row(log, name, rec, lag) -> dict:
    err = W.position_errors(log, rec.ks, rec.newest)
    lm = W.landmark_errors(log, rec.landmarks)
    timed = [i for i, k in enumerate(rec.ks) if lag is None or log.t[k] > lag + 1e-9] or list(range(len(rec.ks)))
    solve = [rec.solve[i] for i in timed]
    cycle = [rec.solve[i] + rec.add[i] for i in timed]
    return {
        "method": name,
        "ate": W.ate(err),
        "lm_median": float(np.median(lm)),
        "lm_max": float(lm.max()),
        "solve": (statistics.median(solve), pct(solve, 99), max(solve)),
        "cycle": (statistics.median(cycle), pct(cycle, 99), max(cycle)),
        "add": statistics.median([rec.add[i] for i in timed]),
        "iterations": statistics.median(rec.iterations),
        "capped": float(np.mean(rec.capped)),
        "deferred": max(rec.deferred) if rec.deferred else None,
        "updates": len(rec.ks),
    }


def run_online_methods(log, methods, variants, huber, lag, track=False) -> dict:
    runners = {}
    for cfg in variants if "rf-fls" in methods else []:
        runners[cfg.label] = (R.run_online(log, cfg, track_landmarks=track), cfg.lag)
    if any(m in methods for m in ONLINE[1:]):
        import _woods_gtsam as G

        kinds = {"gtsam-bfls": "batch", "gtsam-ifls": "isam2", "gtsam-full": "isam2-full"}
        for m in ONLINE[1:]:
            if m in methods:
                runners[GTSAM_LABELS[m]] = (G.run_online(log, kinds[m], lag, huber, R.OnlineRecord(), track), lag)
    lags = {name: lg for name, (_, lg) in runners.items()}
    started = time.perf_counter()

    def progress(step):
        if step % 1000 == 0:
            print(f"  … step {step} of {log.steps}, {time.perf_counter() - started:.0f} s", file=sys.stderr, flush=True)

    done = in_turn({name: gen for name, (gen, _) in runners.items()}, on_round=progress)
    return {name: online_row(log, name, rec, lags[name]) | {"record": rec} for name, rec in done.items()}


# --- tables ------------------------------------------------------------------------------


def median_of(rows, key, index=None):
    vals = [r[key] if index is None else r[key][index] for r in rows]
    return statistics.median(vals)


def print_batch(rows_by_method: dict) -> None:
    print(
        "| batch method | ATE (cm) | landmarks median / max (cm) | iterations | solve (s) | build (s) | final cost, shared function | final cost, own model |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, rows in rows_by_method.items():
        r = rows[0]
        print(
            f"| {name} | {r['ate'] * 100:.2f} | {r['lm_median'] * 100:.2f} / {r['lm_max'] * 100:.2f} | {r['iterations']} "
            f"| {median_of(rows, 'solve'):.2f} | {median_of(rows, 'build'):.2f} | {r['cost']:.3f} | {r['own_cost']:.3f} |"
        )
    names = list(rows_by_method)
    peer = "GTSAM LevenbergMarquardtOptimizer"
    for ours in ("roamfree LM", "roamfree dogleg"):
        if ours in names and peer in names:
            ratio = median_of(rows_by_method[ours], "solve") / median_of(rows_by_method[peer], "solve")
            print(f"\n{ours} / GTSAM LM batch solve time: {ratio:.2f}")


def print_model_check(rows) -> None:
    print(
        "| values | odometry: roamfree twist residual | odometry: GTSAM Between | range-bearing: roamfree | range-bearing: GTSAM |"
    )
    print("|---|---|---|---|---|")
    for name, a, b, c, d in rows:
        print(f"| {name} | {a:.4f} | {b:.4f} | {c:.6f} | {d:.6f} |")


def print_online(log, rows_by_method: dict) -> None:
    print(
        "| online method | newest-pose ATE (cm) | landmarks median / max (cm) | iterations (median) | updates at the cap "
        "| update ms median / p99 / max | add ms (median) | cycle ms median / p99 / max | deferred poses (max) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, rows in rows_by_method.items():
        r = rows[0]
        s = [median_of(rows, "solve", i) * 1e3 for i in range(3)]
        c = [median_of(rows, "cycle", i) * 1e3 for i in range(3)]
        print(
            f"| {name} | {r['ate'] * 100:.2f} | {r['lm_median'] * 100:.2f} / {r['lm_max'] * 100:.2f} "
            f"| {r['iterations']:.0f} | {r['capped'] * 100:.1f} % | {s[0]:.1f} / {s[1]:.1f} / {s[2]:.1f} "
            f"| {median_of(rows, 'add') * 1e3:.2f} | {c[0]:.1f} / {c[1]:.1f} / {c[2]:.1f} "
            f"| {'' if r['deferred'] is None else r['deferred']} |"
        )
    sparse = [rows[0]["record"].ks for rows in rows_by_method.values()]
    common = set.intersection(*(set(ks) for ks in sparse))
    if any(len(ks) != len(common) for ks in sparse):
        print(f"\nnewest-pose ATE at the {len(common)} updates every method made:\n")
        print("| online method | newest-pose ATE at common updates (cm) |")
        print("|---|---|")
        for name, rows in rows_by_method.items():
            rec = rows[0]["record"]
            keep = [i for i, k in enumerate(rec.ks) if k in common]
            err = W.position_errors(log, [rec.ks[i] for i in keep], [rec.newest[i] for i in keep])
            print(f"| {name} | {W.ate(err) * 100:.2f} |")
    peers = [n for n in rows_by_method if n.startswith("GTSAM") and "full" not in n]
    ours = [n for n in rows_by_method if n.startswith("roamfree")]
    if peers and ours:
        print("\n| roamfree | peer | cycle median / peer median | cycle p99 / peer p99 |")
        print("|---|---|---|---|")
        for n in ours:
            for p in peers:
                a, b = rows_by_method[n], rows_by_method[p]
                print(
                    f"| {n} | {p} | {median_of(a, 'cycle', 0) / median_of(b, 'cycle', 0):.2f} "
                    f"| {median_of(a, 'cycle', 1) / median_of(b, 'cycle', 1):.2f} |"
                )


def print_landmarks(log, rows_by_method: dict) -> None:
    """Per landmark: sightings in its first 10 s, and each method's error at its first sight,
    when its first reading leaves a 10 s window, and at the end."""
    first = {}
    for k, j in zip(log.rb_k, log.rb_id):
        first.setdefault(int(j), int(k))
    names = list(rows_by_method)
    print(
        "| landmark | first seen (s) | readings in its first 10 s | "
        + " | ".join(f"{n}: error at first sight / +10 s / end (cm)" for n in names)
        + " |"
    )
    print("|---|---|---|" + "---|" * len(names))
    for j in sorted(first):
        k0 = first[j]
        n10 = int(np.sum((log.rb_id == j) & (log.rb_k < k0 + round(10 / W.DT))))
        cells = []
        for n in names:
            hist = dict((k, p) for k, p in rows_by_method[n][0]["record"].landmark_history.get(j, []))
            end = rows_by_method[n][0]["record"].landmarks[j]
            at = [hist.get(k0), hist.get(k0 + round(10 / W.DT))]
            e = [np.linalg.norm(np.asarray(p) - log.landmarks[j]) * 100 if p is not None else float("nan") for p in at]
            cells.append(f"{e[0]:.1f} / {e[1]:.1f} / {np.linalg.norm(end - log.landmarks[j]) * 100:.1f}")
        print(f"| {j} | {log.t[k0]:.1f} | {n10} | " + " | ".join(cells) + " |")


def print_segments(log, rows_by_method: dict, seconds: float) -> None:
    """Newest-pose ATE per stretch of ``seconds`` of log, per method: where the error is made."""
    edges = np.arange(0.0, log.t[-1] + seconds, seconds)
    names = list(rows_by_method)
    print("| log (s) | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for a, b in zip(edges[:-1], edges[1:]):
        cells = []
        for n in names:
            rec = rows_by_method[n][0]["record"]
            keep = [i for i, k in enumerate(rec.ks) if a <= log.t[k] < b]
            err = W.position_errors(log, [rec.ks[i] for i in keep], [rec.newest[i] for i in keep])
            cells.append(f"{W.ate(err) * 100:.2f}" if len(err) else "–")
        print(f"| {a:.0f}–{b:.0f} | " + " | ".join(cells) + " |")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--data", help="folder holding utias_lost_in_the_woods/ (default: $ROAMFREE_DATA, ../shared/data)"
    )
    parser.add_argument("--duration", type=float, help="use the first N seconds of the log (default: all 1260.8 s)")
    parser.add_argument(
        "--methods",
        default="rf-batch,gtsam-lm,rf-fls,gtsam-bfls,gtsam-ifls",
        help="comma-separated, of: " + ", ".join(BATCH + ONLINE),
    )
    parser.add_argument("--repeats", type=int, default=1, help="runs of every method (timing: median over the runs)")
    parser.add_argument("--lag", type=float, default=10.0, help="window of the fixed-lag smoothers (s)")
    parser.add_argument(
        "--variant",
        nargs="+",
        action="append",
        metavar="KEY=VALUE",
        help="a roamfree fixed-lag configuration (repeatable): solver=GN|LM|INC iterations=N lag=S huber=K|none tol=F init=reading|truth delay=N every=N defer=S|none fej=on|off thr=F (INC's relinearization threshold)",
    )
    parser.add_argument(
        "--no-huber", action="store_true", help="least squares on the range-bearing readings (every method)"
    )
    parser.add_argument(
        "--landmarks", action="store_true", help="per-landmark table: error at first sight, 10 s later, final"
    )
    parser.add_argument(
        "--segments", type=float, help="also print the newest-pose ATE per stretch of this many seconds"
    )
    parser.add_argument("--save", help="pickle every record to this file (for later analysis)")
    args = parser.parse_args(argv)

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = set(methods) - set(BATCH + ONLINE)
    if unknown:
        raise SystemExit(f"--methods: unknown {sorted(unknown)}; choose from {BATCH + ONLINE}")
    huber = None if args.no_huber else W.HUBER_K
    # by default the recommended incremental set-up (docs/online.md) beside Gauss-Newton
    defaults = [
        R.OnlineConfig(solver="INC", lag=args.lag, huber=huber, defer=None, fej=True, threshold=0.001),
        R.OnlineConfig(lag=args.lag, huber=huber),
    ]
    variants = [parse_variant(v) for v in args.variant] if args.variant else defaults
    log = W.load(W.data_folder(args.data), args.duration)
    print(f"machine: {machine()}, date {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"command: python bench/real_logs.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(
        f"log: {log.steps} steps ({log.t[-1]:.1f} s), {len(log.rb_k)} range-bearing readings of "
        f"{len(set(log.rb_id.tolist()))} landmarks, {log.valid.mean() * 100:.1f} % of steps with Vicon; "
        f"Huber {huber}; lag {args.lag:g} s; repeats {args.repeats}\n"
    )

    batch, online, checks = {}, {}, None
    for _ in range(args.repeats):
        for method, solver, name in (("rf-batch", "LM", "roamfree LM"), ("rf-dogleg", "DL", "roamfree dogleg")):
            if method in methods:
                r = R.run_batch(log, solver=solver, huber=huber)
                r |= {"iterations": r["stats"].iterations, "own_cost": r["stats"].final_cost}
                batch.setdefault(name, []).append(batch_row(log, name, r, huber) | {"raw": r})
        if "gtsam-lm" in methods:
            r = run_gtsam_batch(log, huber)
            name = "GTSAM LevenbergMarquardtOptimizer"
            batch.setdefault(name, []).append(batch_row(log, name, r, huber) | {"raw": r})
    if batch:
        print_batch(batch)
        solutions = {
            f"{n} solution": (rows[0]["raw"]["poses"], rows[0]["raw"]["landmarks"]) for n, rows in batch.items()
        }
        dr = W.dead_reckoning(log)
        guesses = {}
        for k, j in zip(log.rb_k, log.rb_id):
            if int(j) not in guesses:
                i = int(np.flatnonzero((log.rb_k == k) & (log.rb_id == j))[0])
                guesses[int(j)] = W.landmark_from_reading(log, dr[k], log.rb_z[i])
        checks = model_check(log, {"dead reckoning": (dr, guesses)} | solutions, huber)
        print()
        print_model_check(checks)
        print(flush=True)
    for _ in range(args.repeats):
        for name, row in run_online_methods(log, methods, variants, huber, args.lag, args.landmarks).items():
            online.setdefault(name, []).append(row)
    if online:
        print_online(log, online)
    if args.segments and online:
        print()
        print_segments(log, online, args.segments)
    if args.landmarks and online:
        print()
        print_landmarks(log, online)
    if args.save:
        with open(args.save, "wb") as fh:
            pickle.dump({"batch": batch, "online": online, "checks": checks, "argv": sys.argv}, fh)


if __name__ == "__main__":
    main()
