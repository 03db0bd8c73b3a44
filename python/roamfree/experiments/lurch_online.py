"""The online run of the paper's section 6: pose tracking with the calibrated parameters held
fixed and the markers tracked online (SLAM-like: each marker's position starts at its first
sighting and is estimated from then on), in a 10 s fixed-lag window whose old poses are
marginalized.

The loop is the paper's listing 6 driven by the simulated log instead of a ROS clock: every
1/rate seconds of log time, the readings of that period are added (as their callbacks would)
and ``estimate(iterations=5)`` runs with Gauss-Newton. Recorded per estimate: its latency
(wall time of the call), its iterations, and the x-y error of the newest pose it returns (the
real-time estimate) against the truth. At the end, the error of the whole trajectory (the
history of marginalized poses, each at its last estimate before it left the window, then the
window), which is the paper's Fig. 11.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..api import SolverMethod, SolveStats
from ..sim import LurchScenario
from .lurch_setup import LurchParameters, ReadingFeed, make_problem, marker_estimates, trajectory_errors


@dataclasses.dataclass(frozen=True)
class OnlineResult:
    """What the online run found.

    estimate_times : (M,) time of the newest pose of each estimate (s)
    newest_errors  : (M, 2) x-y error of that pose (m)
    latencies      : (M,) wall time of each ``estimate`` call (s)
    iterations     : (M,) solver iterations of each estimate
    times, errors  : (N,), (N, 2) the final trajectory's x-y errors (m)
    markers        : {index (0 = M1): estimated position (3,)} at the end
    add_calls, add_seconds : ``add_measurement`` calls and the wall time spent in them (s)
    """

    solver: str
    window: float
    estimate_times: np.ndarray
    newest_errors: np.ndarray
    latencies: np.ndarray
    iterations: np.ndarray
    times: np.ndarray
    errors: np.ndarray
    markers: dict[int, np.ndarray]
    add_calls: int
    add_seconds: float
    last_stats: SolveStats
    marginalizations: int

    def newest_error_norms(self) -> np.ndarray:
        return np.linalg.norm(self.newest_errors, axis=1)


def track(
    scenario: LurchScenario,
    parameters: LurchParameters,
    window: float = 10.0,
    rate: float = 10.0,
    iterations: int = 5,
    solver: SolverMethod = SolverMethod.GAUSS_NEWTON,
    duration: float | None = None,
) -> OnlineResult:
    """Track the scenario's log (its first ``duration`` s, default all) with ``parameters``."""
    duration = scenario.duration if duration is None else duration
    RF = make_problem(scenario, parameters, free=(), fixed_lag_length=window, solver=solver, keep_history=True)
    feed = ReadingFeed.from_scenario(scenario)
    steps = int(round(duration * rate))
    estimate_times, latencies, its = np.zeros(steps), np.zeros(steps), np.zeros(steps)
    newest_errors = np.zeros((steps, 2))
    for k in range(steps):
        feed.feed_until(RF, scenario.t0 + (k + 1) / rate, clock=time.perf_counter)
        started = time.perf_counter()
        pose = RF.estimate(iterations=iterations)
        latencies[k] = time.perf_counter() - started
        its[k] = RF.stats.iterations
        estimate_times[k], _ = RF.get_newest_pose()
        newest_errors[k] = pose[:2] - scenario.pose_at(estimate_times[k])[:2]
    times, errors = trajectory_errors(RF, scenario)
    return OnlineResult(
        SolverMethod(solver).value,
        window,
        estimate_times,
        newest_errors,
        latencies,
        its.astype(int),
        times,
        errors,
        marker_estimates(RF, feed.markers_seen),
        feed.calls,
        feed.seconds_in_add,
        RF.stats,
        RF.marginalizations,
    )
