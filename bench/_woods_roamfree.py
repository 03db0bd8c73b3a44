"""The Woods model in roamfree, through the public API only (``real_logs.py``'s roamfree side).

* ``Odo``: the master, a ``GENERIC_ODOMETER`` at O reading ``[v, 0, 0, 0, 0, ω]`` with the
  variances of ``_woods.WoodsLog.odometry_cov``; the reading of step k gets the timestamp
  t_{k+1} (it is the speed over (t_k, t_{k+1}], see ``_woods``).
* ``Laser``: a ``FIXED_FEATURE_RANGE_BEARING`` sensor that only holds the geometry (the 0.219 m
  displacement); landmark j is the sensor ``Tree<j>`` sharing it, with its parameter
  ``Tree<j>_Fposition`` free and Huber's kernel. A landmark is added at its first reading,
  where that reading puts it from the current estimate of the pose it is taken at.
* The planar range-bearing model does not see a landmark's height: a prior holds F_z at 0
  (σ 1 mm) so that Gauss-Newton's normal equations stay positive definite; its x-y part has
  σ 100 m (information 10⁻⁴ m⁻², against ~10³ per reading: the prior moves nothing).

Each runner is a generator that does one 0.1 s step of the log per ``next`` (so that several
estimators run in lockstep and a shared machine's load falls on all of them alike) and returns
its record when the log ends.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import _woods as W
import numpy as np
import roamfree as rf

LANDMARK_PRIOR_VAR = [1e4, 1e4, 1e-6]
SOLVERS = {
    "GN": rf.SolverMethod.GAUSS_NEWTON,
    "LM": rf.SolverMethod.LEVENBERG_MARQUARDT,
    "DL": rf.SolverMethod.DOGLEG,
    "INC": rf.SolverMethod.INCREMENTAL,
}


@dataclass
class OnlineRecord:
    """What an online run measured, per update (step k, after its readings)."""

    ks: list = field(default_factory=list)
    newest: list = field(default_factory=list)  #: planar newest pose at each update
    add: list = field(default_factory=list)  #: s, the add_measurement calls of the step
    solve: list = field(default_factory=list)  #: s, the estimate / update call
    iterations: list = field(default_factory=list)
    capped: list = field(default_factory=list)  #: the update stopped at its iteration budget
    deferred: list = field(default_factory=list)  #: poses waiting outside the window
    landmarks: dict = field(default_factory=dict)  #: final estimates {j: [x, y]}
    landmark_history: dict = field(default_factory=dict)  #: {j: [(k, [x, y]), …]} if tracked
    extra: dict = field(default_factory=dict)


def problem(log: W.WoodsLog, lag, solver: str, huber) -> rf.FusionProblem:
    RF = rf.FusionProblem(
        fixed_lag_length=lag, t0=float(log.t[0]), x0=W.pose7(log.truth[0]), solver=SOLVERS[solver], keep_history=False
    )
    RF.add_sensor("Odo", type=rf.SensorType.GENERIC_ODOMETER, master=True)
    RF.add_sensor("Laser", type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
    RF.set_sensor_displacement("Laser", [log.d, 0.0, 0.0], fixed=True)
    return RF


def add_landmark(RF: rf.FusionProblem, j: int, guess, huber) -> None:
    name = f"Tree{j}"
    RF.add_sensor(name, type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
    value = [float(guess[0]), float(guess[1]), 0.0]
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_3D, f"{name}_Fposition", value, fixed=False)
    RF.share_geometric_parameters(name, "Laser")
    if huber is not None:
        RF.set_robust_kernel(name, rf.RobustKernel.HUBER, k=huber)
    RF.add_prior(f"{name}_Fposition", value, LANDMARK_PRIOR_VAR)


def landmark(RF: rf.FusionProblem, j: int) -> np.ndarray:
    return RF.get_parameter(f"Tree{j}_Fposition")[:2]


def _attach(res, what):
    if res != rf.MeasurementStatus.ATTACHED:
        raise RuntimeError(f"{what}: {res.status.value} ({res.reason})")


def add_step(RF: rf.FusionProblem, log: W.WoodsLog, k: int, seen: dict, huber, init=None) -> None:
    """Feed step k: the odometry over (t_{k-1}, t_k], then the range-bearing readings at t_k.

    ``init(j, i, pose)`` gives the first-sight position of landmark j from reading i and the
    planar pose estimate at t_k; by default, where the reading puts it.
    """
    if k > 0:
        z = [log.v[k - 1], 0.0, 0.0, 0.0, 0.0, log.w[k - 1]]
        _attach(RF.add_measurement("Odo", float(log.t[k]), z, log.odometry_cov), f"odometry at t={log.t[k]:.1f}")
    sl = log.readings_at(k)
    cov = [log.r_var, log.b_var]
    for i in range(sl.start, sl.stop):
        j = int(log.rb_id[i])
        if j not in seen:
            pose = W.planar(RF.get_newest_pose()[1])[0]
            guess = init(j, i, pose) if init else W.landmark_from_reading(log, pose, log.rb_z[i])
            add_landmark(RF, j, guess, huber)
            seen[j] = k
        _attach(RF.add_measurement(f"Tree{j}", float(log.t[k]), log.rb_z[i], cov), f"landmark {j} at t={log.t[k]:.1f}")


def run_batch(log: W.WoodsLog, solver="LM", iterations=100, function_tolerance=1e-5, huber=W.HUBER_K) -> dict:
    """Batch: the whole log from dead reckoning (the master's prediction), one estimate."""
    RF = problem(log, None, solver, huber)
    RF.set_tolerances(function_tolerance, 1e-12)
    seen = {}
    start = time.perf_counter()
    for k in range(log.steps):
        add_step(RF, log, k, seen, huber)
    build = time.perf_counter() - start
    start = time.perf_counter()
    RF.estimate(iterations=iterations)
    solve = time.perf_counter() - start
    _, P = RF.get_trajectory()
    return {
        "poses": W.planar(P),
        "landmarks": {j: landmark(RF, j) for j in seen},
        "build": build,
        "solve": solve,
        "stats": RF.stats,
    }


@dataclass(frozen=True)
class OnlineConfig:
    """A roamfree fixed-lag configuration (the rows of the online tables)."""

    solver: str = "GN"
    iterations: int = 5
    lag: float | None = 10.0
    huber: float | None = W.HUBER_K
    #: relative cost decrease that stops an estimate (roamfree's default 1e-12)
    function_tolerance: float = 1e-12
    #: landmark first-sight value: "reading" (from the pose estimate), "truth" (oracle)
    init: str = "reading"
    #: hold a landmark's readings back until it has this many (then add them all at once,
    #: the landmark initialized from the first); 1 = at once
    delay: int = 1
    #: estimate only every this many steps (the full-history reference runs at checkpoints)
    every: int = 1
    #: deferred marginalization's σ threshold (m); None: every pose marginalized as it leaves
    defer: float | None = 0.01
    #: first-estimate Jacobians on (True) or off (False); None: the library's default
    fej: bool | None = None
    #: INC's relinearization threshold; None: the library's default
    threshold: float | None = None

    @property
    def label(self) -> str:
        parts = [f"{self.solver} {self.iterations} it."]
        if self.lag != 10.0:
            parts.append("full history" if self.lag is None else f"lag {self.lag:g} s")
        if self.huber != W.HUBER_K:
            parts.append("no Huber" if self.huber is None else f"Huber {self.huber:g}")
        if self.function_tolerance != 1e-12:
            parts.append(f"tol {self.function_tolerance:g}")
        if self.init != "reading":
            parts.append(f"init {self.init}")
        if self.delay != 1:
            parts.append(f"delay {self.delay}")
        if self.every != 1:
            parts.append(f"every {self.every * W.DT:g} s")
        if self.defer != 0.01:
            parts.append("no deferral" if self.defer is None else f"deferral {self.defer:g} m")
        if self.fej is not None:
            parts.append("FEJ" if self.fej else "no FEJ")
        if self.threshold is not None:
            parts.append(f"relinearization threshold {self.threshold:g}")
        return "roamfree fixed-lag " + ", ".join(parts)


def run_online(log: W.WoodsLog, cfg: OnlineConfig, track_landmarks=False):
    """Fixed-lag smoother: one ``estimate(cfg.iterations)`` after each 0.1 s step."""
    RF = problem(log, cfg.lag, cfg.solver, cfg.huber)
    RF.set_tolerances(cfg.function_tolerance, 1e-12)
    RF.set_deferred_marginalization(cfg.defer)
    if cfg.fej is not None:
        RF.first_estimate_jacobians = cfg.fej
    if cfg.threshold is not None:
        RF.set_relinearization_threshold(cfg.threshold)
    rec = OnlineRecord()
    seen: dict = {}
    init = (lambda j, i, pose: log.landmarks[j]) if cfg.init == "truth" else None
    held: dict = {}  # landmark → its readings not fed yet (delayed initialization)
    for k in range(log.steps):
        start = time.perf_counter()
        if cfg.delay == 1:
            add_step(RF, log, k, seen, cfg.huber, init)
        else:
            _add_step_delayed(RF, log, k, seen, held, cfg)
        t_add = time.perf_counter() - start
        if k % cfg.every == 0 or k == log.steps - 1:
            start = time.perf_counter()
            RF.estimate(iterations=cfg.iterations)
            t_solve = time.perf_counter() - start
            st = RF.stats
            rec.ks.append(k)
            rec.newest.append(W.planar(RF.get_newest_pose()[1])[0])
            rec.add.append(t_add)
            rec.solve.append(t_solve)
            rec.iterations.append(st.iterations)
            rec.capped.append(st.termination == "max_iterations")
            rec.deferred.append(st.deferred_poses)
            if track_landmarks:
                for j in seen:
                    rec.landmark_history.setdefault(j, []).append((k, landmark(RF, j)))
        yield
    rec.landmarks = {j: landmark(RF, j) for j in seen}
    rec.extra["marginalizations"] = RF.marginalizations
    return rec


def _add_step_delayed(RF, log: W.WoodsLog, k: int, seen: dict, held: dict, cfg: OnlineConfig) -> None:
    """Like add_step, but a new landmark's readings wait until it has ``cfg.delay`` of them;
    it is then initialized from the first (at the pose estimate of its time) and all are fed."""
    if k > 0:
        z = [log.v[k - 1], 0.0, 0.0, 0.0, 0.0, log.w[k - 1]]
        _attach(RF.add_measurement("Odo", float(log.t[k]), z, log.odometry_cov), f"odometry at t={log.t[k]:.1f}")
    sl = log.readings_at(k)
    cov = [log.r_var, log.b_var]
    for i in range(sl.start, sl.stop):
        j = int(log.rb_id[i])
        if j in seen:
            _attach(RF.add_measurement(f"Tree{j}", float(log.t[k]), log.rb_z[i], cov), f"landmark {j}")
            continue
        held.setdefault(j, []).append(i)
        if len(held[j]) < cfg.delay:
            continue
        first = held.pop(j)
        kf = int(log.rb_k[first[0]])
        if log.t[kf] < RF.window_start:  # the first reading left the window meanwhile: start later
            first = [i2 for i2 in first if log.t[int(log.rb_k[i2])] >= RF.window_start]
        pose_t, _ = _pose_at(RF, float(log.t[int(log.rb_k[first[0]])]))
        guess = W.landmark_from_reading(log, pose_t, log.rb_z[first[0]])
        add_landmark(RF, j, guess, cfg.huber)
        seen[j] = k
        for i2 in first:
            t2 = float(log.t[int(log.rb_k[i2])])
            _attach(RF.add_measurement(f"Tree{j}", t2, log.rb_z[i2], cov), f"landmark {j} at t={t2:.1f}")


def _pose_at(RF, t: float):
    tw, Xw = RF.get_window()
    i = int(np.argmin(np.abs(tw - t)))
    return W.planar(Xw[i])[0], tw[i]
