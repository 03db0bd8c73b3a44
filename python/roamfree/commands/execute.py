"""``roamfree calibrate`` and ``roamfree track``: one configuration, one log, one output folder.

Both read the configuration and the log (:func:`roamfree.config.session.load_config`), replay
the log (:mod:`roamfree.commands.run`) and write the outputs (:mod:`roamfree.commands.outputs`).
They differ in the solver section they use and in how they estimate:

* ``calibrate`` — the ``calibrate:`` section (default: batch, Levenberg-Marquardt, 100
  iterations): every reading in one long window, solved at the end (and every ``1/rate`` s of
  log while reading, if a rate is set);
* ``track`` — the ``track:`` section (default: a 10 s fixed-lag window, Gauss-Newton, 5
  iterations at 10 Hz of log time): the online smoother, replayed as fast as it goes or at
  ``--realtime-factor``; ``--hold-parameters`` holds the configured parameters (a calibrated
  file's) fixed, since estimating calibration parameters inside a short window from a poor
  start is not stable (docs/real-data.md).

After the estimate, the observability check (:mod:`roamfree.config.observability`) names the
estimated parameters the data did not determine. Exit status: 0; 2 for a configuration or log
that cannot be used (one line on stderr); 1 if the final solve failed (outputs still written);
130 after Ctrl-C (outputs written for the part done).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..api import SolverError, SolverMethod
from ..config import ConfigError
from ..config.calibrated import write_calibrated
from ..config.observability import check, estimated_parameters
from ..config.parameters import quaternion_to_rpy_degrees
from ..config.schema import read_config
from ..config.session import Session
from ..config.sources import read_ground_truth, read_reference_features
from ..config.yaml_io import read_yaml
from . import outputs
from .metrics import distance_to_fixes, feature_errors, sensor_statistics, trajectory_error
from .progress import Progress
from .run import CHUNK, final_estimate, replay, solve_batch
from .split_check import Z_LIMIT, split_check

DESCRIPTIONS = {
    "calibrate": "Calibrate offline: read the whole log into one batch problem (long window, Levenberg-Marquardt), "
    "estimate the trajectory and the calibration parameters with their 1σ, and say which ones the data could not "
    "determine.",
    "track": "Track online: replay the log through the fixed-lag smoother (window, iterations and rate of the "
    "configuration's track: section), as fast as it can or at --realtime-factor.",
}


def parser(mode: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"roamfree {mode}", description=DESCRIPTIONS[mode])
    p.add_argument("config", help="YAML configuration (docs/configuration.md)")
    p.add_argument("log", nargs="?", help="a ROS bag (.bag, .db3, .mcap, ROS 2 bag folder) or a folder of the "
                   "configuration's CSV files (default: the configuration's log:)")  # fmt: skip
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--duration", type=float, help="use only this many seconds of the log")
    p.add_argument("--start", type=float, help="start this many seconds after the log's first reading")
    p.add_argument("--iterations", type=int, help="solver iterations (calibrate: in all; track: per estimate)")
    p.add_argument("--solver", choices=[m.value for m in SolverMethod], type=str.upper, help="solver method")
    if mode == "track":
        p.add_argument("--window", type=float, help="fixed-lag window length (s)")
        p.add_argument("--rate", type=float, help="estimates per second of log time")
        p.add_argument("--realtime-factor", type=float, help="replay at this many times real time (default: as fast "
                       "as possible)")  # fmt: skip
        p.add_argument("--hold-parameters", action="store_true", help="hold every configured parameter at its value "
                       "(e.g. a calibrated file's); features first seen in the log are still estimated")  # fmt: skip
    if mode == "calibrate":
        p.add_argument("--split-check", action="store_true", help="also calibrate the log's two halves apart and "
                       "say which parameters they disagree on beyond their 1σ (twice the solving time)")  # fmt: skip
    p.add_argument("--no-report", action="store_true", help="do not draw the HTML report")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p


def _overrides(config, mode: str, args) -> None:
    section = getattr(config, mode)
    for field_name, value in (("iterations", args.iterations), ("method", args.solver),
                              ("window", getattr(args, "window", None)), ("rate", getattr(args, "rate", None))):  # fmt: skip
        if value is not None:
            if field_name in ("iterations", "window", "rate") and not value > 0:
                raise ConfigError(f"--{field_name}: must be positive, got {value}")
            setattr(section, field_name, SolverMethod(value) if field_name == "method" else value)
            section.model_fields_set.add(field_name)


def _span(session) -> tuple[float, float] | None:
    """(first, last) time stamp of the log's readings, for the progress bar (bags: their record times)."""
    times = [
        (float(s.t[0]), float(s.t[-1]))
        for st in session.sources.streams
        if hasattr(st, "t") and len(st.t)
        for s in [st]
    ]
    bag = session.sources.bag
    if bag is not None:
        try:
            from rosbags.highlevel import AnyReader

            with AnyReader(bag.paths) as reader:
                times.append((reader.start_time * 1e-9, reader.end_time * 1e-9))
        except Exception:  # noqa: BLE001 - the bar is a convenience: without it, no total
            return None
    if not times:
        return None
    first = min(a for a, _ in times) + session.start
    last = max(b for _, b in times)
    if session.duration is not None:
        last = min(last, first + session.duration)
    return first, last


def _parameters(session, report, estimated, varying) -> list[dict]:
    problem = session.problem
    family_params = session.feature_parameters
    out = []
    for e in estimated:
        value = problem.get_parameter(e.name)
        initial = _initial(session, e.name)
        entry = {"name": e.name, "value": value, "sigma": report.sigmas.get(e.name), "initial": initial,
                 "feature": e.name in family_params, "first_sighted": session.first_sighted.get(e.name)}  # fmt: skip
        if e.degrees:
            entry.update(value=quaternion_to_rpy_degrees(value), unit="rpy_deg", quaternion=value)
            if initial is not None:
                entry["initial"] = quaternion_to_rpy_degrees(initial)
        out.append(entry)
    t_end = problem.get_newest_pose()[0]
    for name in varying:
        out.append({"name": name, "value": problem.get_parameter(name, t=t_end), "sigma": None, "time_varying": True,
                    "samples": len(problem.get_parameter_samples(name)[0])})  # fmt: skip
    return out


def _initial(session, name: str):
    """The configured initial value of a parameter (quaternion for a misalignment), if fixed in the file."""
    for logical in session.sources.sensors:
        s = logical.config
        holder = logical.family or logical.name
        if name == f"{holder}_displacement" and s.displacement is not None:
            return np.asarray(s.displacement.value, dtype=float)
        if name == f"{holder}_misalignment" and s.misalignment is not None:
            return s.misalignment.quaternion_wxyz()
        for suffix, p in s.parameters.items():
            if name in (f"{logical.name}_{suffix}", suffix) and p.value != "first_sight":
                return np.atleast_1d(p.initial(logical.key))
    p = session.config.parameters.get(name)
    return None if p is None else np.atleast_1d(p.initial())


def _never_calibrated(session) -> list[str]:
    """The estimated calibration parameters whose configured value carries no ``sigma``, i.e. a
    guess rather than a calibration's output (features first seen in the log excluded)."""
    estimated = {e.name for e in estimated_parameters(session)[0]}
    names = []
    for logical in session.sources.sensors:
        s = logical.config
        holder = logical.family or logical.name
        if s.same_placement_as is None:
            if s.displacement is not None and s.displacement.sigma is None:
                names.append(f"{holder}_displacement")
            if s.misalignment is not None and s.misalignment.sigma_deg is None:
                names.append(f"{holder}_misalignment")
        for suffix, p in s.parameters.items():
            if p.value != "first_sight" and p.sigma is None:
                names.append(f"{logical.name}_{suffix}")
    names += [n for n, p in session.config.parameters.items() if p.sigma is None]
    return sorted({n for n in names if n in estimated})


def _fmt(v) -> str:
    a = np.atleast_1d(np.asarray(v, dtype=float))
    return f"{a[0]:.6g}" if len(a) == 1 else "[" + " ".join(f"{x:.5g}" for x in a) + "]"


def run(mode: str, argv) -> int:
    args = parser(mode).parse_args(list(argv))
    out = Path(args.out)
    t_wall = time.perf_counter()
    try:
        config = read_config(args.config)
        raw, _ = read_yaml(args.config)
        _overrides(config, mode, args)
        log = args.log
        if log is None:
            if config.log is None:
                raise ConfigError(f"{args.config}: no LOG given and the configuration has no log: field")
            log = Path(args.config).parent / config.log
        if args.duration is not None and not args.duration > 0:
            raise ConfigError(f"--duration: must be positive, got {args.duration}")
        session = Session(config, log, mode, config_path=args.config, duration=args.duration, start=args.start)
        if getattr(args, "hold_parameters", False):
            for name in session.problem.parameters:
                session.problem.set_parameter_fixed(name, True)
        elif mode == "track":
            guesses = _never_calibrated(session)
            if guesses:
                print(f"roamfree track: warning: {', '.join(guesses)} estimated online from the configuration's "
                      f"guesses (no sigma: not a calibrated file); a {session.solver.window:g} s window may not "
                      "determine them (docs/real-data.md): calibrate first and track the calibrated file, or pass "
                      "--hold-parameters", file=sys.stderr)  # fmt: skip
        ground_truth = (
            None if config.ground_truth is None else read_ground_truth(config.ground_truth, session.sources.folder)
        )
        reference = (None if config.reference_features is None
                     else read_reference_features(config.reference_features, session.sources.folder))  # fmt: skip
        out.mkdir(parents=True, exist_ok=True)
        solver = session.solver
        with Progress(not args.quiet) as progress:
            history = [e.name for e in estimated_parameters(session)[0]] if mode == "track" else None
            iterations = solver.iterations if mode == "track" else CHUNK
            state = replay(session, progress, solver.rate, iterations, getattr(args, "realtime_factor", None),
                           history=history, span=_span(session))  # fmt: skip
            if mode == "calibrate" and state.interrupted is None:
                solve_batch(session, state, progress, solver.iterations)
            elif mode == "track":
                final_estimate(session, state, solver.iterations)
    except ConfigError as e:
        print(f"roamfree {mode}: error: {e}", file=sys.stderr)
        return 2
    return _finish(mode, args, session, state, out, raw, ground_truth, reference, t_wall)


def _finish(mode, args, session, state, out: Path, raw, ground_truth, reference, t_wall) -> int:
    problem = session.problem
    config = session.config
    t, X = problem.get_trajectory()
    dr = session.dead_reckoning.get_trajectory()
    written = outputs.write_trajectories(out, t, X, state.online if mode == "track" else None, dr)
    estimated, varying = estimated_parameters(session)
    try:
        report = check(problem, estimated, config.observability)
    except (SolverError, ValueError) as e:
        from ..config.observability import ObservabilityReport

        report = ObservabilityReport(checked=[e.name for e in estimated])
        print(f"roamfree {mode}: covariances unavailable: {e}", file=sys.stderr)
    parameters = _parameters(session, report, estimated, varying)
    split = _split_check(mode, args, session, state, t, X)
    sigmas = {p["name"]: p["sigma"] for p in parameters if p.get("sigma") is not None}
    write_calibrated(out / "calibrated.yaml", session, raw, sigmas, report.findings, log=str(session.log))
    written.append("calibrated.yaml")
    rows, records = sensor_statistics(session)
    outputs.write_sensor_table(out / "sensors.csv", rows)
    written.append("sensors.csv")
    features = feature_errors(session, reference) if reference else []
    if features:
        outputs.write_feature_table(out / "features.csv", features)
        written.append("features.csv")
    metrics = _metrics(session, state, t, X, dr, ground_truth, features)
    summary = {
        "mode": mode, "configuration": str(args.config), "log": str(session.log), "interrupted": state.interrupted,
        "duration_of_log_used": None if state.t_first is None else state.t_last - state.t_first,
        "t0": session.t0, "x0": session.x0, "solver": session.solver.model_dump(mode="json"),
        "estimates": state.estimates, "iterations": state.iterations, "solver_failures": state.solver_failures,
        "first_solver_failure": state.first_failure,
        "last_solve": None if state.last_stats is None else state.last_stats.__dict__,
        "seconds": {"reading": state.feed_seconds, "solving": state.solve_seconds, "total": time.perf_counter() - t_wall},
        "parameters": parameters, "not_determined": [f.__dict__ for f in report.findings],
        "covariance_regularized": report.regularized,
        "split_check": None if split is None else [f.as_dict() for f in split],
        "sensors": rows, "features": features, "metrics": metrics,
        "enu_origin": None if session.sources.enu.origin is None else list(session.sources.enu.origin),
    }  # fmt: skip
    outputs.write_summary(out / "summary.json", summary)
    written.append("summary.json")
    if not args.no_report:
        meta = {"configuration": str(args.config), "log": str(session.log), "solver": _solver_text(session),
                "interrupted": state.interrupted}  # fmt: skip
        for k, f in enumerate(report.findings, 1):
            meta[f"not determined {k}"] = f.message
        for k, f in enumerate([f for f in split or [] if not f.consistent], 1):
            meta[f"halves disagree {k}"] = f.message
        if features:
            meta["features vs surveyed"] = f"RMS {metrics['features']['rms']:.3f} m over {len(features)} features"
        outputs.write_run_report(out, session, state, t, X, parameters, records, meta, ground_truth)
        written.append("report/index.html")
    _print_summary(mode, session, state, parameters, report, metrics, out, written, split)
    if state.interrupted:
        print(f"roamfree {mode}: interrupted ({state.interrupted}); outputs written for the part done", file=sys.stderr)
        if state.solving is not None and state.solving.is_alive():
            # a solve is still running in the core: leave without waiting for it
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(130)
        return 130
    if mode == "calibrate" and state.solver_failures:
        print(f"roamfree {mode}: the solve failed: {state.first_failure}", file=sys.stderr)
        return 1
    return 0


def _split_check(mode, args, session, state, t, X):
    """The halves' comparison (:mod:`roamfree.commands.split_check`) when asked for and possible."""
    if mode != "calibrate" or not getattr(args, "split_check", False) or state.interrupted or state.solver_failures:
        return None
    try:
        return split_check(session, t, X, session.log_first_time)
    except (ConfigError, SolverError, ValueError) as e:
        print(f"roamfree {mode}: split check not done: {e}", file=sys.stderr)
        return None


def _solver_text(session) -> str:
    s = session.solver
    window = "batch" if s.window is None else f"{s.window:g} s window"
    return f"{s.method.value}, {window}, {s.iterations} iterations" + (f", {s.rate:g} Hz" if s.rate else "")


def _metrics(session, state, t, X, dr, ground_truth, features) -> dict:
    m = {}
    gt = session.config.ground_truth
    alignment = None if gt is None else gt.alignment
    planar = gt is not None and gt.z is None
    if ground_truth is not None:
        m["ate"] = trajectory_error(t, X, ground_truth, alignment, planar)
        m["ate_dead_reckoning"] = trajectory_error(dr[0], dr[1], ground_truth, alignment, planar)
        if state.online and session.mode == "track":
            ot = np.array([o[0] for o in state.online])
            online = np.array([o[1] for o in state.online])
            m["ate_online"] = trajectory_error(ot, online, ground_truth, alignment, planar)
    for name, (ts, zs) in state.absolute.items():
        lever = session.problem.get_parameter(f"{name}_displacement")
        m[f"distance_to_{name}"] = distance_to_fixes(t, X, ts, zs, lever)
        m[f"distance_to_{name}_dead_reckoning"] = distance_to_fixes(dr[0], dr[1], ts, zs, lever)
    if features:
        errors = np.array([f["error"] for f in features])
        m["features"] = {"count": len(errors), "rms": float(np.sqrt(np.mean(errors**2))), "max": float(errors.max())}
    return m


def _print_summary(mode, session, state, parameters, report, metrics, out, written, split=None) -> None:
    cfg = session.config
    span = 0.0 if state.t_first is None else state.t_last - state.t_first
    fed = sum(c["attached"] + c["waiting"] + c["rejected"] for c in session.problem.counts.values())
    print(f"roamfree {mode}: {cfg.name or session.config_path} — {span:.1f} s of log, {fed} readings")
    if state.last_stats is not None:
        s = state.last_stats
        print(f"solver     {_solver_text(session)}: {state.estimates} estimates, {state.iterations} iterations, "
              f"last {s.termination}, final cost {s.final_cost:.6g}; {state.solve_seconds:.1f} s solving")  # fmt: skip
    shown = [p for p in parameters if not p.get("feature")]
    if shown:
        print("parameters (estimate ± 1σ; misalignments roll pitch yaw °, 1σ ° about the sensor axes)")
        for p in shown:
            sigma = "" if p.get("sigma") is None else f" ± {_fmt(p['sigma'])}"
            tv = " (time-varying: value at the end)" if p.get("time_varying") else ""
            print(f"  {p['name']:<28} {_fmt(p['value'])}{sigma}{tv}")
    n_features = sum(1 for p in parameters if p.get("feature"))
    if n_features:
        print(f"features   {n_features} estimated" + (f", {metrics['features']['rms']:.3f} m RMS from the surveyed "
              "positions" if "features" in metrics else ""))  # fmt: skip
    if report.findings:
        print("NOT DETERMINED by the data:")
        for f in report.findings:
            print(f"  ! {f.message}")
    if split is not None:
        bad = [f for f in split if not f.consistent]
        print(f"split check: the two halves of the log agree within {Z_LIMIT:g}σ on "
              f"{len(split) - len(bad)} of {len(split)} parameters" + (":" if bad else ""))  # fmt: skip
        for f in bad:
            print(f"  ! {f.message}")
    for key, label in (("ate", "ATE vs ground truth"), ("ate_online", "ATE of the online poses")):
        if metrics.get(key):
            extra = ""
            if key == "ate" and metrics.get("ate_dead_reckoning"):
                extra = f" (dead reckoning: {metrics['ate_dead_reckoning']['rmse']:.3f} m)"
            print(f"{label}: {metrics[key]['rmse']:.3f} m RMSE{extra}")
    for key, d in metrics.items():
        if key.startswith("distance_to_") and not key.endswith("_dead_reckoning") and d:
            dr = metrics.get(key + "_dead_reckoning")
            extra = "" if not dr else f" (dead reckoning: {dr['horizontal_rms']:.2f} m)"
            print(f"{key.replace('_', ' ')} fixes: {d['horizontal_rms']:.2f} m RMS horizontal{extra}")
    print(f"outputs in {out}: {', '.join(written)}")
