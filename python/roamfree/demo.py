"""The built-in demo, ``roamfree demo``.

Default: the ROAMFREE paper's section 6 experiment (the LURCH wheelchair), simulated with the
paper's numbers (:mod:`roamfree.sim.lurch`): the offline calibration from the first 60 s of
its own readings, in the paper's sequence and all at once, then 240 s of online tracking with
the calibrated parameters fixed and the markers tracked online. It prints the paper's Tables 1
and 2 beside the paper's own numbers and the online error and latency statistics, and writes
Figs. 10 and 11 as PNG files (matplotlib).

``--scenario diff-drive``: offline calibration of a differential-drive robot's wheel radius and
baseline from wheel encoders and a GPS, without ground truth. The simulated robot
(:mod:`roamfree.sim`) drives eights with true r = 0.159 m and L = 0.545 m (the ROAMFREE paper's
Table 2 estimates), 50 Hz encoders and a 1 Hz GPS antenna 0.3 m ahead of the odometric centre
with 2 cm noise. The estimator starts from the paper's initial guesses r = 0.150 m, L = 0.500 m
and solves the whole run as one batch with Levenberg-Marquardt. The ground truth is used only
to report errors.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import sim
from .api import FusionProblem, ParameterType, SensorType, SolverMethod, SolveStats

TRUE_R, TRUE_L = 0.159, 0.545
GUESS_R, GUESS_L = 0.150, 0.500
GPS_DISPLACEMENT = (0.3, 0.0, 0.0)
GPS_STD = 0.02


@dataclass
class DemoResult:
    r: float
    L: float
    rmse_initial: float  #: position RMSE of the dead-reckoned initial guess (m)
    rmse: float  #: position RMSE of the estimate (m)
    stats: SolveStats
    duration: float
    readings: int
    seconds_total: float


def position_rmse(estimated: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((estimated[:, :3] - truth[:, :3]) ** 2, axis=1))))


def run_demo(duration: float = 60.0, seed: int = 0, iterations: int = 50) -> DemoResult:
    started = time.perf_counter()
    scenario = sim.DiffDriveScenario(duration=duration, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=seed)
    encoders = scenario.encoders()
    gps = scenario.gps(rate=1.0, displacement=GPS_DISPLACEMENT, std=GPS_STD)

    RF = FusionProblem(
        fixed_lag_length=None, t0=scenario.t0, x0=[0, 0, 0, 1, 0, 0, 0], solver=SolverMethod.LEVENBERG_MARQUARDT
    )
    RF.add_sensor("Odo", type=SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(ParameterType.EUCLIDEAN_1D, "Odo_r", [GUESS_R], fixed=False)
    RF.add_parameter(ParameterType.EUCLIDEAN_1D, "Odo_L", [GUESS_L], fixed=False)
    RF.add_sensor("GPS", type=SensorType.ABSOLUTE_POSITION)
    RF.set_sensor_displacement("GPS", list(GPS_DISPLACEMENT), fixed=True)

    for t, z in zip(encoders.t, encoders.z):
        RF.add_measurement("Odo", t, z, encoders.cov)
    for t, z in zip(gps.t, gps.z):
        RF.add_measurement("GPS", t, z, gps.cov)

    truth = scenario.ground_truth()
    _, initial = RF.get_trajectory()
    RF.estimate(iterations=iterations)
    times, estimated = RF.get_trajectory()
    assert np.allclose(times, truth.t), "one pose node per encoder reading"
    return DemoResult(
        r=float(RF.get_parameter("Odo_r")[0]),
        L=float(RF.get_parameter("Odo_L")[0]),
        rmse_initial=position_rmse(initial, truth.poses),
        rmse=position_rmse(estimated, truth.poses),
        stats=RF.stats,
        duration=duration,
        readings=len(encoders.t) + len(gps.t),
        seconds_total=time.perf_counter() - started,
    )


def format_report(res: DemoResult) -> str:
    s = res.stats
    lines = [
        "roamfree demo: differential-drive calibration from encoders (50 Hz) + GPS (1 Hz, 2 cm, lever arm 0.3 m)",
        f"simulated {res.duration:.0f} s on an eight, {res.readings} readings, no ground truth used by the estimator",
        "",
        f"{'parameter':<22}{'initial':>10}{'estimated':>12}{'true':>10}{'error':>12}",
        f"{'wheel radius r (m)':<22}{GUESS_R:>10.4f}{res.r:>12.5f}{TRUE_R:>10.4f}{(res.r - TRUE_R) * 1000:>+9.3f} mm",
        f"{'baseline L (m)':<22}{GUESS_L:>10.4f}{res.L:>12.5f}{TRUE_L:>10.4f}{(res.L - TRUE_L) * 1000:>+9.3f} mm",
        "",
        f"position RMSE vs ground truth: {res.rmse * 100:.2f} cm  (dead reckoning with the initial guesses: "
        f"{res.rmse_initial * 100:.1f} cm)",
        f"solver: {s.method}, {s.iterations} iterations ({s.rejected_steps} rejected steps), {s.edges} edges, "
        f"{s.tangent_dim} unknowns, cost {s.initial_cost:.4g} -> {s.final_cost:.4g}, {s.termination}, "
        f"{s.seconds * 1000:.0f} ms ({s.seconds / max(s.iterations, 1) * 1000:.1f} ms/iteration)",
    ]
    return "\n".join(lines)


def run_lurch(seed: int = 0, duration: float = 240.0, window: float = 60.0, out: Path | None = None) -> str:
    """The LURCH calibration (sequence and joint) and online runs; returns the printed report.
    Writes fig10_calibration.png and fig11_online.png into ``out`` unless it is None."""
    from .experiments import calibrate, lurch_report, track

    started, cpu = time.perf_counter(), time.process_time()
    scenario = sim.LurchScenario(duration=duration, seed=seed)
    sequence = calibrate(scenario, "sequence", window=window, covariances=True)
    joint = calibrate(scenario, "joint", window=window)
    lines = [
        f"roamfree demo: the LURCH wheelchair of the ROAMFREE paper's section 6, simulated (seed {seed}): "
        f"{duration:g} s of eights among 14 floor markers",
        "",
        lurch_report.calibration_summary(sequence),
        lurch_report.calibration_summary(joint),
        "",
        lurch_report.table1(sequence),
        "",
        lurch_report.table2(sequence),
        "",
    ]
    online = track(scenario, sequence.parameters)
    lines.append(lurch_report.online_summary(online))
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
            figures = [
                lurch_report.figure10(sequence, out / "fig10_calibration.png"),
                lurch_report.figure11(online, out / "fig11_online.png"),
            ]
            lines.append("figures: " + ", ".join(str(f) for f in figures))
        except ImportError:
            lines.append("figures: not written (matplotlib is not installed: pip install matplotlib)")
    lines.append(f"demo total {time.perf_counter() - started:.1f} s wall clock, {time.process_time() - cpu:.1f} s CPU")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    description = re.sub(r":\w+:`([^`]*)`", r"\1", __doc__.split("\n\n")[1])  # no reST roles in --help
    parser = argparse.ArgumentParser(prog="roamfree demo", description=description)
    parser.add_argument(
        "--scenario",
        choices=("lurch", "diff-drive"),
        default="lurch",
        help="lurch: the paper's section 6 (default); diff-drive: encoder + GPS calibration",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed of the simulated noise (default 0)")
    parser.add_argument(
        "--duration", type=float, default=None, help="simulated seconds (default 240 for lurch, 60 for diff-drive)"
    )
    parser.add_argument(
        "--window", type=float, default=60.0, help="lurch: seconds of log in the calibration batch (default 60)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("roamfree-demo"),
        help="lurch: folder for the figures (default ./roamfree-demo)",
    )
    parser.add_argument("--no-figures", action="store_true", help="lurch: do not write the figures")
    parser.add_argument("--iterations", type=int, default=50, help="diff-drive: solver iteration budget (default 50)")
    args = parser.parse_args(argv)
    if args.scenario == "diff-drive":
        print(format_report(run_demo(args.duration or 60.0, args.seed, args.iterations)))
        return 0
    duration = 240.0 if args.duration is None else args.duration
    if not args.window <= duration:
        parser.error(f"--window ({args.window:g} s) must not exceed --duration ({duration:g} s)")
    print(run_lurch(args.seed, duration, args.window, None if args.no_figures else args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
