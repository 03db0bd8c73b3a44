"""The calibration run of the paper's section 6: the first 60 s of the log solved as one batch
(every pose kept, ~5000 edges) by Levenberg-Marquardt, from Table 2's initial guesses, with
the marker positions estimated throughout.

Two ways to it:

* ``'sequence'``, the paper's: "We first determined the camera misalignment, then the wheel
  radius and baseline, and finally the laser range-finders yaw." Stage k estimates the
  parameters of stages 1..k (each stage starts where the previous one stopped), so the last
  stage is the joint problem started close to its minimum. Holding an earlier stage's
  parameters at their value instead keeps the bias they took from the still-wrong later ones
  (the camera's is fitted with r and L 6 and 8 % short): on the simulated log, r ends 4.6 mm
  and L 15 mm off, the markers up to 8 cm (docs/lurch.md).
* ``'joint'``: everything at once from the initial guesses.

Both run Levenberg-Marquardt to its stop tolerances, at most ``iterations`` per stage. The
ground truth is used only to report errors.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..api import SolverMethod, SolveStats
from ..sim import LurchScenario
from .lurch_setup import (
    GROUPS,
    LurchParameters,
    ReadingFeed,
    make_problem,
    marker_estimates,
    marker_sensor,
    parameters_of,
    set_free,
    trajectory_errors,
)

#: The paper's order: camera misalignment, then r and L, then the laser yaws.
SEQUENCE = (("camera",), ("camera", "kinematics"), ("camera", "kinematics", "lasers"))
JOINT = (("camera", "kinematics", "lasers"),)


@dataclasses.dataclass(frozen=True)
class Stage:
    """One solve: the groups it estimated, its solver statistics, the parameters after it and
    the wall time of its ``estimate`` call (s)."""

    free: tuple[str, ...]
    stats: SolveStats
    parameters: LurchParameters
    seconds: float


@dataclasses.dataclass(frozen=True)
class CalibrationResult:
    """What a calibration run found. ``markers``: {index (0 = M1): estimated position (3,)};
    ``times``, ``errors``: x-y position error (m) of the final trajectory against the truth;
    ``covariances``: {parameter name: its marginal covariance at the solution, in its tangent
    space} for r, L, the three misalignments (rotation vectors, rad^2) and every marker
    (empty unless asked for)."""

    mode: str
    window: float
    stages: tuple[Stage, ...]
    parameters: LurchParameters
    markers: dict[int, np.ndarray]
    times: np.ndarray
    errors: np.ndarray
    readings: int
    seconds_feeding: float
    covariances: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    @property
    def iterations(self) -> int:
        return sum(s.stats.iterations for s in self.stages)

    @property
    def solve_seconds(self) -> float:
        """Time spent in the solver, over every stage (s)."""
        return sum(s.stats.seconds for s in self.stages)

    @property
    def edges(self) -> int:
        return self.stages[-1].stats.edges


def calibrate(
    scenario: LurchScenario,
    mode: str = "sequence",
    window: float = 60.0,
    guess: LurchParameters | None = None,
    iterations: int = 100,
    covariances: bool = False,
) -> CalibrationResult:
    """Calibrate from the readings of the scenario's first ``window`` seconds (see the module
    docstring for ``mode``); with ``covariances``, also the marginal covariances of the
    calibration parameters and markers at the solution."""
    if mode not in ("sequence", "joint"):
        raise ValueError(f"mode must be 'sequence' or 'joint', got {mode!r}")
    if not 0 < window <= scenario.duration:
        raise ValueError(f"window must be in (0, {scenario.duration:g}] s (the scenario's duration), got {window!r}")
    guess = LurchParameters.initial_guess() if guess is None else guess
    plan = SEQUENCE if mode == "sequence" else JOINT
    started = time.perf_counter()
    RF = make_problem(scenario, guess, free=GROUPS, solver=SolverMethod.LEVENBERG_MARQUARDT)
    feed = ReadingFeed.from_scenario(scenario)
    feed.feed_until(RF, scenario.t0 + window)
    seconds_feeding = time.perf_counter() - started
    stages = []
    for free in plan:
        set_free(RF, free)
        started = time.perf_counter()
        RF.estimate(iterations=iterations)
        stages.append(Stage(free, RF.stats, parameters_of(RF), time.perf_counter() - started))
    times, errors = trajectory_errors(RF, scenario)
    names = [name for group in GROUPS.values() for name in group]
    names += [f"{marker_sensor(m)}_Fposition" for m in sorted(feed.markers_seen)]
    covariance = {name: RF.get_parameter_covariance(name) for name in names} if covariances else {}
    return CalibrationResult(
        mode,
        window,
        tuple(stages),
        stages[-1].parameters,
        marker_estimates(RF, feed.markers_seen),
        times,
        errors,
        feed.calls,
        seconds_feeding,
        covariance,
    )
