"""Pose-graph benchmark: roamfree's Levenberg-Marquardt vs GTSAM's on the standard g2o files.

For each file, in the same run, both solvers start from the file's vertices:

* roamfree: ``rf.g2o.load(file).optimize(solver=LEVENBERG_MARQUARDT, max_iterations=N)``, the
  first vertex held fixed, the solver's default stop rules (unless ``--function-tolerance`` /
  ``--step-tolerance``);
* GTSAM 4.3.0 (PyPI wheel): ``gtsam.readG2o`` plus a ``PriorFactor`` holding the first pose at its
  file value (isotropic σ = 1e-6, the gauge equivalent of our fixed vertex), then
  ``LevenbergMarquardtOptimizer`` with default ``LevenbergMarquardtParams`` (relative and absolute
  decrease 1e-5, λ₀ = 1e-5, factor 10, bound 1e5, COLAMD, multifrontal Cholesky) but
  ``maxIterations = N``. Its loop (``NonlinearOptimizer::defaultOptimize``) is run step by step
  with ``iterate()`` and the same ``checkConvergence`` test, so that the stop rule is known.

Both final poses are evaluated by the **same** function, GTSAM's ``graph.error`` of the file
without the prior (= roamfree's cost ``½ Σ eᵀ Ω e``). Wall times are medians of ``--repeats``
runs of the solve alone (file reading excluded; GTSAM's time includes building the optimizer,
i.e. its ordering). GTSAM's wheel is single-threaded; roamfree uses rayon's threads
(``RAYON_NUM_THREADS``).

``--method DOGLEG`` compares the two dogleg trust-region solvers instead: roamfree's ``DOGLEG`` and
GTSAM's ``DoglegOptimizer`` with default ``DoglegParams`` (the same decrease tolerances, Δ₀ = 1,
Powell's path), and writes its own section ("Pose graphs, dogleg").

``--trace FILE`` prints the per-iteration trace of both solvers on one file instead (roamfree's
replayed with budgets 1, 2, …: cost, step; GTSAM's: cost and λ), and the undamped Gauss-Newton
path on GTSAM's own linearization retracted two ways: by GTSAM's ``retract`` (the group
exponential, ``X·Exp(ξ)``) and by roamfree's ⊞ (translation added in the world frame, rotation
``R·Exp(ω)``), which separates what the retraction does from what the damping does;
``--profile`` adds the time split of one roamfree iteration. ``--results bench/RESULTS.md`` writes the "Pose graphs" section.
"""

from __future__ import annotations

import os

# numpy's OpenBLAS threads spin for a while after each call; on a 2-core machine they take a core
# from whichever solver runs next (measured: sphere2500 in 0.38 s instead of 0.23 s). Before numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import datetime
import math
import os
import pathlib
import platform
import shlex
import statistics
import sys
import time

import numpy as np
import roamfree as rf

FILES = [
    "intel.g2o",
    "M3500.g2o",
    "M3500a.g2o",
    "M3500b.g2o",
    "M3500c.g2o",
    "city10000.g2o",
    "sphere2500.g2o",
    "sphere_bignoise_vertex3.g2o",
    "parking-garage.g2o",
    "torus3D.g2o",
    "cubicle.g2o",
]
LM = rf.SolverMethod.LEVENBERG_MARQUARDT
#: --method: roamfree's solver, GTSAM's optimizer class and its parameters class, section title
METHODS = {
    "LM": (LM, "LevenbergMarquardtOptimizer", "LevenbergMarquardtParams", "## Pose graphs"),
    "DOGLEG": (rf.SolverMethod.DOGLEG, "DoglegOptimizer", "DoglegParams", "## Pose graphs, dogleg"),
}


def default_data() -> pathlib.Path:
    base = os.environ.get("ROAMFREE_DATA")
    root = pathlib.Path(__file__).resolve().parent.parent
    return (pathlib.Path(base) if base else root.parent / "shared" / "data") / "pose_graphs"


def is_3d(path: pathlib.Path) -> bool:
    with open(path) as f:
        for line in f:
            if line.startswith("VERTEX_SE3:QUAT") or line.startswith("EDGE_SE3:QUAT"):
                return True
            if line.startswith("VERTEX_SE2") or line.startswith("EDGE_SE2"):
                return False
    raise ValueError(f"{path}: no pose lines")


# --- GTSAM -------------------------------------------------------------------------------


def gtsam_problem(path: pathlib.Path, three_d: bool):
    """(graph without prior, graph with the gauge prior, initial values)."""
    import gtsam

    graph, initial = gtsam.readG2o(str(path), three_d)
    first = rf.g2o.load(path, indefinite_information="NEAREST_PSD").fixed_ids[0]
    with_prior = gtsam.NonlinearFactorGraph(graph)
    if three_d:
        noise = gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)
        with_prior.add(gtsam.PriorFactorPose3(first, initial.atPose3(first), noise))
    else:
        noise = gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)
        with_prior.add(gtsam.PriorFactorPose2(first, initial.atPose2(first), noise))
    return graph, with_prior, initial


def run_gtsam(with_prior, initial, max_iterations: int, trace: list | None = None, method: str = "LM"):
    """NonlinearOptimizer::defaultOptimize, step by step; returns (values, iterations, rule, seconds)."""
    import gtsam

    _, optimizer_class, params_class, _ = METHODS[method]
    params = getattr(gtsam, params_class)()
    params.setMaxIterations(max_iterations)
    start = time.perf_counter()
    optimizer = getattr(gtsam, optimizer_class)(with_prior, initial, params)
    current = optimizer.error()
    rule = "max_iterations"
    while optimizer.iterations() < max_iterations:
        current = optimizer.error()
        optimizer.iterate()
        new = optimizer.error()
        if trace is not None:
            trace.append((optimizer.iterations(), new, optimizer.lambda_() if method == "LM" else optimizer.getDelta()))
        if not math.isfinite(new):
            rule = "non_finite"
            break
        if new <= params.getErrorTol():
            rule = "error_below_threshold"
            break
        decrease = current - new
        if decrease <= params.getAbsoluteErrorTol() or decrease / current <= params.getRelativeErrorTol():
            if method == "LM" and new == current and optimizer.lambda_() >= params.getlambdaUpperBound():
                rule = "lambda_bound"
            elif decrease <= params.getAbsoluteErrorTol():
                rule = "absolute_decrease"
            else:
                rule = "relative_decrease"
            break
    seconds = time.perf_counter() - start
    return optimizer.values(), optimizer.iterations(), rule, seconds


def gtsam_values(poses: np.ndarray, ids: np.ndarray, three_d: bool):
    import gtsam

    values = gtsam.Values()
    for i, x in zip(ids, poses):
        if three_d:
            values.insert(int(i), gtsam.Pose3(gtsam.Rot3.Quaternion(*x[3:]), x[:3]))
        else:
            values.insert(int(i), gtsam.Pose2(*x))
    return values


# --- one file ----------------------------------------------------------------------------


def bench_file(path: pathlib.Path, args) -> dict:
    three_d = is_3d(path)
    row = {"file": path.name, "note": ""}
    try:
        rf.g2o.load(path)
        option = "REJECT"
    except ValueError as e:
        if "not positive definite" not in str(e):
            raise
        option = args.repair
        row["note"] = (
            f"roamfree refuses the file by default ({str(e).split('; ')[1].split(' (')[0]}); run with {option}"
        )
    tol = dict(function_tolerance=args.function_tolerance, step_tolerance=args.step_tolerance)
    times, stats, problem = [], None, None
    for _ in range(args.repeats):
        problem = rf.g2o.load(path, indefinite_information=option)
        start = time.perf_counter()
        stats = problem.optimize(solver=METHODS[args.method][0], max_iterations=args.max_iterations, **tol)
        times.append(time.perf_counter() - start)
    row.update(
        n=problem.vertex_count,
        m=problem.edge_count,
        rf_iterations=stats.iterations,
        rf_rule=stats.termination,
        rf_seconds=statistics.median(times),
        rf_initial=stats.initial_cost,
        rf_own_cost=stats.final_cost,
    )
    ids, poses = problem.poses()
    if args.profile:
        problem.reset()
        row["parts"] = problem.time_parts(repeats=5)
    if args.no_gtsam:
        return row
    graph, with_prior, initial = gtsam_problem(path, three_d)
    row["rf_cost"] = graph.error(gtsam_values(poses, ids, three_d))
    gtimes = []
    for _ in range(args.repeats):
        values, iterations, rule, seconds = run_gtsam(with_prior, initial, args.max_iterations, method=args.method)
        gtimes.append(seconds)
    row.update(
        gt_initial=graph.error(initial),
        gt_cost=graph.error(values),
        gt_iterations=iterations,
        gt_rule=rule,
        gt_seconds=statistics.median(gtimes),
    )
    return row


CONVERGED_RF = {"cost_converged", "absolute_cost_converged", "gradient_converged", "step_converged", "no_descent"}
CONVERGED_GT = {"relative_decrease", "absolute_decrease", "lambda_bound", "error_below_threshold"}


def table(rows: list[dict]) -> str:
    head = (
        "| file | poses | edges | initial cost | roamfree cost | GTSAM cost | cost ratio | roamfree it. (stop) "
        "| GTSAM it. (stop) | roamfree s | GTSAM s | time ratio | ms/it ratio | goal |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        if "gt_cost" not in r:
            lines.append(
                f"| {r['file']} | {r['n']} | {r['m']} | {r['rf_initial']:.6g} | {r['rf_own_cost']:.6g} | | "
                f"| {r['rf_iterations']} ({r['rf_rule']}) | | {r['rf_seconds']:.3f} | | | | |"
            )
            continue
        cost_ratio = r["rf_cost"] / r["gt_cost"]
        time_ratio = r["rf_seconds"] / r["gt_seconds"]
        per_it = (r["rf_seconds"] / max(r["rf_iterations"], 1)) / (r["gt_seconds"] / max(r["gt_iterations"], 1))
        both = r["rf_rule"] in CONVERGED_RF and r["gt_rule"] in CONVERGED_GT and not r["note"]
        if both:
            met = abs(cost_ratio - 1) <= 1e-3 and time_ratio <= 0.5 and r["rf_iterations"] <= r["gt_iterations"]
            goal = "met" if met else "not met"
        else:
            goal = "n/a"
        lines.append(
            f"| {r['file']} | {r['n']} | {r['m']} | {r['gt_initial']:.6g} | {r['rf_cost']:.6g} | {r['gt_cost']:.6g} "
            f"| {cost_ratio:.5f} | {r['rf_iterations']} ({r['rf_rule']}) | {r['gt_iterations']} ({r['gt_rule']}) "
            f"| {r['rf_seconds']:.3f} | {r['gt_seconds']:.3f} | {time_ratio:.2f} | {per_it:.2f} | {goal} |"
        )
    return "\n".join(lines)


def profile_table(rows: list[dict]) -> str:
    lines = [
        "| file | linearize all edges (ms) | cost evaluation (ms) | one warm GN iteration (ms) | rest: assembly + factorization + solve (ms) |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        p = r.get("parts")
        if p:
            rest = p["iteration"] - p["linearize"] - p["cost"]
            lines.append(
                f"| {r['file']} | {1e3 * p['linearize']:.1f} | {1e3 * p['cost']:.1f} | {1e3 * p['iteration']:.1f} "
                f"| {1e3 * rest:.1f} |"
            )
    return "\n".join(lines)


def print_trace(path: pathlib.Path, args) -> None:
    three_d = is_3d(path)
    try:
        problem = rf.g2o.load(path)
    except ValueError:
        problem = rf.g2o.load(path, indefinite_information=args.repair)
    tol = dict(function_tolerance=args.function_tolerance, step_tolerance=args.step_tolerance)
    print(f"roamfree LM on {path.name} (replayed; λ is not reported by the solver)")
    print("| iteration | cost | max step | step norm | rejected (cumulative) | stop |\n|---|---|---|---|---|---|")
    for r in problem.trace(solver=LM, max_iterations=args.max_iterations, **tol):
        print(
            f"| {r['iteration']} | {r['cost']:.10g} | {r['step_max']:.3e} | {r['step_norm']:.3e} "
            f"| {r['rejected_steps']} | {r['termination']} |"
        )
    if args.no_gtsam:
        return
    graph, with_prior, initial = gtsam_problem(path, three_d)
    rows: list = []
    _, _, rule, _ = run_gtsam(with_prior, initial, args.max_iterations, trace=rows)
    print(f"\nGTSAM LM on {path.name} (error includes the gauge prior; stop: {rule})")
    print("| iteration | error | λ after |\n|---|---|---|")
    for k, err, lam in rows:
        print(f"| {k} | {err:.10g} | {lam:.3g} |")
    paths = gauss_newton_paths(graph, with_prior, initial, three_d, len(rows) + 1)
    print(f"\nGauss-Newton on GTSAM's linearization of {path.name}, undamped (cost without the prior)")
    print("| iteration | retracted by X·Exp(ξ) (GTSAM) | by roamfree's ⊞ |\n|---|---|---|")
    for k, exponential, world in paths:
        print(f"| {k} | {exponential:.10g} | {world:.10g} |")


def gauss_newton_paths(graph, with_prior, initial, three_d: bool, iterations: int) -> list[tuple[int, float, float]]:
    """Undamped Gauss-Newton on GTSAM's linearization of ``with_prior``, from ``initial``, each step
    retracted by GTSAM's ``retract`` and by roamfree's ⊞: ``[(iteration, cost, cost)]``, costs of
    ``graph`` (no prior). GTSAM's tangent is (ω, v) for Pose3 and (v, ω) for Pose2, v in the body
    frame; roamfree's ⊞ adds ``R v`` to the translation and composes the rotation."""
    import gtsam

    def world_translation_retract(values, delta):
        out = gtsam.Values()
        for key in values.keys():
            xi = delta.at(key)
            if three_d:
                pose = values.atPose3(key)
                rotation = pose.rotation()
                out.insert(
                    key,
                    gtsam.Pose3(
                        rotation.compose(gtsam.Rot3.Expmap(xi[:3])),
                        pose.translation() + rotation.matrix() @ xi[3:],
                    ),
                )
            else:
                pose = values.atPose2(key)
                c, s_ = math.cos(pose.theta()), math.sin(pose.theta())
                out.insert(
                    key,
                    gtsam.Pose2(
                        pose.x() + c * xi[0] - s_ * xi[1], pose.y() + s_ * xi[0] + c * xi[1], pose.theta() + xi[2]
                    ),
                )
        return out

    rows = []
    exponential, world = initial, initial
    for k in range(1, iterations + 1):
        exponential = exponential.retract(with_prior.linearize(exponential).optimize())
        world = world_translation_retract(world, with_prior.linearize(world).optimize())
        rows.append((k, graph.error(exponential), graph.error(world)))
    return rows


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, Python {platform.python_version()}"
    )


def section(rows: list[dict], args, command: str) -> str:
    import gtsam  # noqa: F401  (its version is the wheel's)

    threads = os.environ.get("RAYON_NUM_THREADS", f"{os.cpu_count()} (rayon default)")
    title = METHODS[args.method][3]
    text = [
        f"{title} (`python bench/pose_graphs.py{' --method DOGLEG' if args.method == 'DOGLEG' else ''}`"
        + (", part of `make bench`)" if args.method == "LM" else ")"),
        "",
        f"{datetime.date.today().isoformat()}, {machine()}, release build, GTSAM 4.3.0 from its PyPI wheel "
        f"(single-threaded), roamfree threads: {threads}. Command: `{command}`.",
        "",
        f"Both solvers from the file's vertices, {'Levenberg-Marquardt' if args.method == 'LM' else 'dogleg'}, at most "
        f"{args.max_iterations} iterations, median wall time of {args.repeats} runs of the solve alone. Costs: "
        "GTSAM's `graph.error` of the file (no prior) at each solver's final poses (= roamfree's own "
        "cost ½ Σ eᵀΩe). Cost ratio and time ratio are roamfree / GTSAM; goal = time ratio ≤ 0.5, costs "
        "within 0.1 % and no more iterations than GTSAM, judged where both stop by a convergence rule. "
        "Stop rules: roamfree `cost_converged` (relative decrease below its function tolerance), "
        "`step_converged`, `no_descent`, `max_iterations`; GTSAM `relative_decrease` / `absolute_decrease` "
        f"(below 1e-5), {'`lambda_bound`, ' if args.method == 'LM' else ''}`max_iterations`.",
        "",
        table(rows),
    ]
    notes = [f"* {r['file']}: {r['note']}." for r in rows if r["note"]]
    if notes:
        text += ["", *notes]
    if any("parts" in r for r in rows):
        text += [
            "",
            "Where a roamfree iteration's time goes (medians of 5, at the file's vertices):",
            "",
            profile_table(rows),
        ]
    return "\n".join(text) + "\n"


def write_section(results: pathlib.Path, body: str, title: str) -> None:
    """Replace the section of ``results`` whose heading is ``title`` followed by " (" (or append it)."""
    text = results.read_text() if results.exists() else "# Benchmark results\n"
    start = text.find(title + " (")
    if start < 0:
        text = text.rstrip("\n") + "\n\n" + body
    else:
        end = text.find("\n## ", start + 1)
        text = text[:start] + body + ("" if end < 0 else text[end:])
    results.write_text(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=pathlib.Path, default=default_data(), help="folder of the .g2o files")
    parser.add_argument("--files", nargs="+", default=FILES, help="file names in --data (default: the benchmark set)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--max-iterations", type=int, default=100)
    parser.add_argument("--function-tolerance", type=float, default=None, help="roamfree's (default: the solver's)")
    parser.add_argument("--step-tolerance", type=float, default=None, help="roamfree's (default: the solver's)")
    parser.add_argument(
        "--repair",
        default="BLOCK_DIAGONAL",
        choices=["NEAREST_PSD", "BLOCK_DIAGONAL"],
        help="roamfree's option for files with indefinite information (cubicle)",
    )
    parser.add_argument("--method", default="LM", choices=list(METHODS), help="the solvers compared (default LM)")
    parser.add_argument("--trace", metavar="FILE", help="print the per-iteration trace of both solvers on one file")
    parser.add_argument("--profile", action="store_true", help="time the parts of one roamfree iteration")
    parser.add_argument("--no-gtsam", action="store_true", help="roamfree only")
    parser.add_argument("--results", type=pathlib.Path, help="write the section into this markdown file")
    args = parser.parse_args(argv)
    if not args.data.is_dir():
        print(f"pose_graphs.py: data folder {args.data} not found (set ROAMFREE_DATA or --data)", file=sys.stderr)
        return 2
    if args.trace:
        print_trace(args.data / args.trace, args)
        return 0
    rows = []
    for name in args.files:
        print(f"{name} ...", file=sys.stderr, flush=True)
        rows.append(bench_file(args.data / name, args))
    command = "python bench/pose_graphs.py " + " ".join(
        shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)
    )
    body = section(rows, args, command.strip()) if not args.no_gtsam else table(rows) + "\n"
    print(body)
    if args.results:
        write_section(args.results, body, METHODS[args.method][3])
    return 0


if __name__ == "__main__":
    sys.exit(main())
