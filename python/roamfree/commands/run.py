"""Running a configured session: replaying the log into the problem, estimating as configured,
and keeping what a report needs (absolute readings, the online poses, parameter histories).

* **Replay** feeds the readings in time order. With a ``rate``, the problem is estimated every
  ``1/rate`` s of log time, once every reading up to that time is in (the online smoother's
  cycle; for a batch it keeps the dead-reckoning guess near the solution); ``realtime_factor``
  paces the replay against the wall clock (1: as recorded, 2: twice as fast), else it runs as
  fast as it can.
* **Batch solve**: the final estimate in chunks of :data:`FINAL_CHUNK` iterations, until the
  solver stops (converged, no descent) or the budget is used, so that progress shows; each chunk
  runs in a worker thread, so that Ctrl-C stops at once and the outputs hold the last chunk
  finished.

Ctrl-C (``KeyboardInterrupt``) stops either step; :attr:`RunState.interrupted` says where, and
the problem keeps everything computed so far, for the outputs to be written from it.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..api import SolverError

#: iterations per estimate call while reading a batch (rate) or per online estimate default
CHUNK = 5
#: iterations per estimate call of the final batch solve (Levenberg-Marquardt's damping starts
#: afresh at each call, so a chunk must be long enough to adapt it)
FINAL_CHUNK = 20
#: a parameter history point every this many seconds of log at most (online runs)
HISTORY_EVERY = 1.0


@dataclass
class RunState:
    """What a run did, beside the problem's own state."""

    interrupted: str | None = None
    #: absolute-position sensor → ([t], [z]) as fed (for the trajectory figure and GPS distances)
    absolute: dict = field(default_factory=dict)
    #: (t, newest pose) after each online estimate
    online: list = field(default_factory=list)
    #: parameter name → [(t, value, sigma)] over an online run
    histories: dict = field(default_factory=dict)
    estimates: int = 0
    solver_failures: int = 0
    first_failure: str | None = None
    iterations: int = 0
    feed_seconds: float = 0.0
    solve_seconds: float = 0.0
    last_stats: object = None
    #: a solve still running in its worker thread after Ctrl-C
    solving: object = None
    t_first: float | None = None
    t_last: float | None = None


def _absolute_sensors(session) -> set[str]:
    return {s.name for s in session.sources.sensors if s.config.type == "ABSOLUTE_POSITION"}


def _estimate(session, state: RunState, iterations: int) -> bool:
    t = time.perf_counter()
    try:
        session.problem.estimate(iterations)
    except SolverError as e:
        state.solver_failures += 1
        state.first_failure = state.first_failure or str(e)
        return False
    finally:
        state.solve_seconds += time.perf_counter() - t
    state.estimates += 1
    state.last_stats = session.problem.stats
    state.iterations += state.last_stats.iterations
    return True


def _record_history(session, state: RunState, names: list[str], t: float) -> None:
    if not names:
        return
    try:
        joint = session.problem.get_joint_parameter_covariance(names)
        sigma = np.sqrt(np.clip(np.diag(joint.covariance), 0.0, None))
    except (SolverError, ValueError, NotImplementedError):
        joint, sigma = None, None
    for name in names:
        value = session.problem.get_parameter(name)
        s = None if joint is None else sigma[joint.blocks[name]]
        state.histories.setdefault(name, []).append((t, value, s))


def replay(session, progress, rate: float | None, iterations: int, realtime_factor: float | None = None,
           history: list[str] | None = None, span: tuple[float, float] | None = None) -> RunState:  # fmt: skip
    """Feed the session's readings (module comment); ``history``: constant parameters to record
    after estimates (online runs); ``span``: the log's time span, for the progress bar."""
    state = RunState()
    absolute = _absolute_sensors(session)
    t_start = span[0] if span else None
    bar = progress.bar("reading", None if span is None else max(span[1] - span[0], 1e-9))
    period = None if rate is None else 1.0 / rate
    next_estimate = None
    next_history = -math.inf
    wall0 = time.perf_counter()
    feed_time = 0.0
    last_bar = 0.0
    try:
        for r in session.readings():
            if state.t_first is None:
                state.t_first = r.t
                t_start = r.t if t_start is None else t_start
                next_estimate = None if period is None else r.t + period
            if next_estimate is not None and r.t >= next_estimate:
                if _estimate(session, state, iterations):
                    tn, pose = session.problem.get_newest_pose()
                    state.online.append((tn, pose))
                    if history and tn >= next_history:
                        _record_history(session, state, history, tn)
                        next_history = tn + HISTORY_EVERY
                next_estimate += period * max(1, math.floor((r.t - next_estimate) / period) + 1)
            if realtime_factor:
                ahead = (r.t - t_start) / realtime_factor - (time.perf_counter() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
            t0 = time.perf_counter()
            if session.feed(r) is not None and r.sensor in absolute:
                ts, zs = state.absolute.setdefault(r.sensor, ([], []))
                ts.append(r.t)
                zs.append(np.asarray(r.z, dtype=float))
            feed_time += time.perf_counter() - t0
            state.t_last = r.t
            if t0 - last_bar > 0.1:
                last_bar = t0
                bar.update(r.t - t_start, f"t={r.t - t_start:.0f} s, {state.estimates} estimates")
    except KeyboardInterrupt:
        state.interrupted = f"reading the log, at t = {state.t_last - t_start:.1f} s" if state.t_last else "reading"
    state.feed_seconds = feed_time
    if state.t_last is not None:
        bar.update(state.t_last - t_start, "done")
    return state


def _estimate_in_background(session, state: RunState, iterations: int) -> bool:
    """:func:`_estimate` in a worker thread, so that Ctrl-C interrupts the wait at once: the
    problem stays readable meanwhile (the solve runs on a snapshot), so the outputs can be written
    from the last finished chunk while the worker is still busy (:attr:`RunState.solving`)."""
    result = []
    worker = threading.Thread(target=lambda: result.append(_estimate(session, state, iterations)), daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(0.2)
    except KeyboardInterrupt:
        state.solving = worker
        raise
    return bool(result and result[0])


def solve_batch(session, state: RunState, progress, max_iterations: int) -> None:
    """The final estimate in chunks of :data:`FINAL_CHUNK` iterations (module comment)."""
    bar = progress.bar("solving", max_iterations)
    done = 0
    try:
        while done < max_iterations:
            chunk = min(FINAL_CHUNK, max_iterations - done)
            if not _estimate_in_background(session, state, chunk):
                break
            stats = session.problem.stats
            done += stats.iterations
            bar.update(done, f"cost {stats.final_cost:.6g}")
            if stats.termination != "max_iterations" or stats.iterations == 0:
                break
    except KeyboardInterrupt:
        state.interrupted = f"solving, after {done} iterations"
    bar.update(max_iterations, "done")


def final_estimate(session, state: RunState, iterations: int) -> None:
    """One last estimate of an online run, over the readings fed since the previous one."""
    if state.interrupted is None and _estimate(session, state, iterations):
        state.online.append(session.problem.get_newest_pose())
