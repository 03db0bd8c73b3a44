"""The built-in demo: offline calibration of a differential-drive robot's wheel radius and
baseline from wheel encoders and a GPS, without ground truth.

The simulated robot (:mod:`roamfree.sim`) drives eights with true r = 0.159 m and
L = 0.545 m (the ROAMFREE paper's Table 2 estimates), 50 Hz encoders and a 1 Hz GPS antenna
0.3 m ahead of the odometric centre with 2 cm noise. The estimator starts from the paper's
initial guesses r = 0.150 m, L = 0.500 m and solves the whole run as one batch with
Levenberg-Marquardt. The ground truth is used only to report errors.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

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


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="roamfree demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the simulated noise (default 0)")
    parser.add_argument("--iterations", type=int, default=50, help="solver iteration budget (default 50)")
    args = parser.parse_args(argv)
    print(format_report(run_demo(args.duration, args.seed, args.iterations)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
