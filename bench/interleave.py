"""Two builds of roamfree timed side by side, one step at a time, on a machine whose speed drifts.

On a shared machine the same build's median online update moves by up to 2x within minutes, so
runs of two builds one after the other compare the machine as much as the builds. Here each
build runs in its own process (``PYTHONPATH`` = a directory holding its ``roamfree`` package,
e.g. one unpacked from ``maturin build``), and the two are stepped in turn: one estimate of the
online simulation (``online``), or one LURCH joint calibration (``calibration``), then the
other's, the order alternating from one step to the next. Each step's ratio compares the two
builds at the same moment; the table gives the median ratio and its quartiles. Run it a second
time with the two builds swapped: a ratio that is the builds' and not the processes' is the
inverse there.

    python bench/interleave.py online BASE_DIR NEW_DIR [--duration 40]
    python bench/interleave.py calibration BASE_DIR NEW_DIR [--steps 16] [--seed 0]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent


def child_online(duration, seed):
    """One build's online run (bench/online_latency.py's), an estimate per line on stdin."""
    sys.path.insert(0, str(BENCH))
    import online_latency as ol

    scenario, items = ol.readings(duration, seed)
    run = ol.run_roamfree(scenario, ol.batches(items, duration), ol.rf.SolverMethod.INCREMENTAL)
    print("ready", flush=True)
    try:
        while sys.stdin.readline():
            next(run)
            print("done", flush=True)
    except StopIteration as stop:
        r = stop.value
        print(json.dumps({"steps": r["est"], "rmse": r["rmse"], "marker": r["marker_rmse"]}), flush=True)


def child_calibration(seed):
    """One build's LURCH joint calibration (bench/lurch.py's), once per line on stdin."""
    sys.path.insert(0, str(BENCH))
    import lurch

    scenario = lurch.sim.LurchScenario(duration=lurch.WINDOW, seed=seed)
    lurch.calibrate_timed(scenario, "joint")  # the first run pays for the imports and the pages
    print("ready", flush=True)
    while sys.stdin.readline().strip() == "go":
        (stage,), _, _ = lurch.calibrate_timed(scenario, "joint")
        _edges, _dim, iterations, wall, _cpu, refused, factorize = stage
        print(json.dumps([wall, factorize, iterations, refused]), flush=True)


def spawn(build, args):
    command = [sys.executable, __file__, "--child", *args]
    env = dict(os.environ, PYTHONPATH=str(Path(build).resolve()))
    p = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    if p.stdout.readline().strip() != "ready":
        sys.exit(f"the build in {build} did not start")
    return p


def step(p):
    p.stdin.write("go\n")
    p.stdin.flush()
    return p.stdout.readline().strip()


def quartiles(values):
    q = statistics.quantiles(values, n=4)
    return q[0], statistics.median(values), q[2]


def main():
    if "--child" in sys.argv:
        mode, *rest = sys.argv[sys.argv.index("--child") + 1 :]
        if mode == "online":
            child_online(float(rest[0]), int(rest[1]))
        else:
            child_calibration(int(rest[0]))
        return
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mode", choices=["online", "calibration"])
    parser.add_argument("base", help="directory holding the base build's roamfree package")
    parser.add_argument("new", help="directory holding the new build's roamfree package")
    parser.add_argument("--duration", type=float, default=40.0, help="online: simulated seconds (default 40)")
    parser.add_argument("--steps", type=int, default=16, help="calibration: solves per build (default 16)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    child_args = (
        [args.mode, str(args.duration), str(args.seed)] if args.mode == "online" else [args.mode, str(args.seed)]
    )
    procs = [spawn(args.base, child_args), spawn(args.new, child_args)]
    results = [[], []]
    done = [None, None]
    k = 0
    while None in done and (args.mode == "online" or k < args.steps):
        for i in [0, 1] if k % 2 == 0 else [1, 0]:
            if done[i] is None:
                line = step(procs[i])
                if args.mode == "online":
                    if line != "done":
                        done[i] = json.loads(line)
                else:
                    results[i].append(json.loads(line))
        k += 1
    for p in procs:
        p.stdin.close()
        p.wait()
    print(f"{args.mode}: base {args.base}, new {args.new}")
    print()
    if args.mode == "online":
        base, new = done
        ratios = [b / a for a, b in zip(base["steps"], new["steps"])]
        print("| build | estimate ms median | window RMSE mm | marker RMSE mm |")
        print("|---|---|---|---|")
        for name, r in (("base", base), ("new", new)):
            print(
                f"| {name} | {statistics.median(r['steps']) * 1e3:.2f} | {r['rmse'] * 1e3:.2f} | {r['marker'] * 1e3:.2f} |"
            )
        label = "estimate, new / base"
    else:
        ratios = [b[0] / a[0] for a, b in zip(*results)]
        print("| build | wall s median | factorizations s median | iterations | refused steps |")
        print("|---|---|---|---|---|")
        for name, r in zip(("base", "new"), results):
            wall, fact = statistics.median(x[0] for x in r), statistics.median(x[1] for x in r)
            print(f"| {name} | {wall:.3f} | {fact:.4f} | {r[0][2]} | {r[0][3]} |")
        label = "calibration wall time, new / base"
    low, mid, high = quartiles(ratios)
    print()
    print(f"| {label}, per step | first quartile | median | third quartile | steps |")
    print("|---|---|---|---|---|")
    print(f"| | {low:.3f} | {mid:.3f} | {high:.3f} | {len(ratios)} |")


if __name__ == "__main__":
    main()
