"""The ``roamfree`` command line: ``calibrate`` and ``track`` (a configuration on a log,
:mod:`roamfree.commands.execute`), ``demo`` (the paper's LURCH experiment) and ``posegraph``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def posegraph_main(argv: Sequence[str]) -> int:
    """``roamfree posegraph FILE.g2o [--out OUT.g2o] [--solver ...] [--max-iterations N]``."""
    from . import _core, g2o
    from .api import SolverMethod

    parser = argparse.ArgumentParser(
        prog="roamfree posegraph",
        description="Optimize a g2o pose graph (first vertex held fixed) and print the solver's statistics. "
        "Cost = 1/2 sum e^T Omega e with e = Log(Z^-1 Xi^-1 Xj), GTSAM's graph.error().",
    )
    parser.add_argument("file", help="g2o file (VERTEX_SE2/EDGE_SE2 or VERTEX_SE3:QUAT/EDGE_SE3:QUAT)")
    parser.add_argument("--out", help="write the optimized graph to this g2o file")
    parser.add_argument(
        "--solver", default="LEVENBERG_MARQUARDT", choices=[m.value for m in SolverMethod], type=str.upper
    )
    parser.add_argument("--max-iterations", type=int, default=100)
    parser.add_argument(
        "--indefinite-information",
        default="REJECT",
        choices=[o.value for o in g2o.IndefiniteInformation],
        type=str.upper,
        help="what to do with information matrices that are not positive definite (default: refuse the file)",
    )
    args = parser.parse_args(list(argv))
    if args.max_iterations < 0:
        parser.error("--max-iterations must be >= 0")
    try:
        problem = g2o.load(args.file, indefinite_information=args.indefinite_information)
        for tag, count in problem.skipped.items():
            print(f"roamfree posegraph: skipped {count} line(s) tagged {tag}", file=sys.stderr)
        if problem.repaired_edges:
            print(
                f"roamfree posegraph: {problem.repaired_edges} information matrices were not positive definite and "
                f"were repaired ({args.indefinite_information})",
                file=sys.stderr,
            )
        stats = problem.optimize(solver=args.solver, max_iterations=args.max_iterations)
        if args.out:
            problem.save(args.out)
    except (OSError, ValueError, _core.SolverError) as e:
        print(f"roamfree posegraph: error: {e}", file=sys.stderr)
        return 1
    print(
        f"file            {args.file} ({problem.dimension}-D, {problem.vertex_count} poses, {problem.edge_count} edges)"
    )
    print(f"solver          {stats.method}")
    print(f"initial cost    {stats.initial_cost:.10g}")
    print(f"final cost      {stats.final_cost:.10g}")
    print(f"iterations      {stats.iterations} ({stats.rejected_steps} rejected steps)")
    print(f"time            {stats.seconds:.3f} s")
    print(f"stop reason     {stats.termination}")
    if args.out:
        print(f"written         {args.out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {
        "calibrate": "calibrate offline from a log: batch estimate of trajectory and parameters with 1σ",
        "track": "track online: replay a log through the fixed-lag smoother",
        "demo": "the paper's LURCH experiment, simulated: calibration, then online tracking",
        "posegraph": "optimize a g2o pose graph (2-D or 3-D) and print the solver's statistics",
    }
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: roamfree COMMAND [options]\n\ncommands:")
        for name, text in commands.items():
            print(f"  {name:<11}{text}")
        print("\n'roamfree COMMAND --help' explains each.")
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command in ("calibrate", "track"):
        try:
            from .commands.execute import run

            return run(command, rest)
        except KeyboardInterrupt:
            print(f"roamfree {command}: interrupted", file=sys.stderr)
            return 130
    if command == "demo":
        from .demo import main as demo_main

        return demo_main(rest)
    if command == "posegraph":
        return posegraph_main(rest)
    print(f"roamfree: unknown command '{command}' (one of: {', '.join(commands)})", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
