"""What ``roamfree calibrate`` and ``roamfree track`` leave in their output folder.

| file | content |
|---|---|
| ``trajectory.tum`` | the estimated trajectory T_WO, TUM (``t x y z qx qy qz qw``; evo reads it) |
| ``trajectory.kitti``, ``trajectory_times.txt`` | the same as KITTI 3×4 rows and their times |
| ``online.tum`` | tracking: the newest pose after each estimate, as an online system had it |
| ``dead_reckoning.tum`` | the master's readings alone, from the same first pose, initial parameters |
| ``calibrated.yaml`` | the configuration with the estimates and their 1σ (:mod:`roamfree.config.calibrated`) |
| ``sensors.csv`` | per sensor: counts, outlier handling, χ²/dof and bias of the whitened residuals |
| ``features.csv`` | estimated features against the surveyed ones (``reference_features``) |
| ``summary.json`` | every number above, the parameters with 1σ, the observability findings, timings |
| ``report/index.html`` | the report (:mod:`roamfree.report`): trajectory, error, parameters, residuals |
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ..config.parameters import quaternion_to_rpy_degrees
from ..io import write_kitti, write_tum
from ..report import ParameterHistory, RunRecord, write_report


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_trajectories(out: Path, t, X, online=None, dead_reckoning=None) -> list[str]:
    written = []
    if len(t):
        write_tum(out / "trajectory.tum", t, X)
        write_kitti(out / "trajectory.kitti", X, t=t, times_path=out / "trajectory_times.txt")
        written += ["trajectory.tum", "trajectory.kitti", "trajectory_times.txt"]
    if online:
        write_tum(out / "online.tum", np.array([o[0] for o in online]), np.array([o[1] for o in online]))
        written.append("online.tum")
    if dead_reckoning is not None and len(dead_reckoning[0]):
        write_tum(out / "dead_reckoning.tum", *dead_reckoning)
        written.append("dead_reckoning.tum")
    return written


def write_sensor_table(path: Path, rows: list[dict]) -> None:
    columns = ["sensor", "type", "logical_sensors", "attached", "waiting", "rejected", "rejected_reasons", "not_fed",
               "edges_in_cost", "chi2_per_dof", "mean", "beyond_3sigma", "disabled_by_consensus",
               "disabled_sensor_edges", "robust_kernel", "downweighted_below_half", "gate_chi2"]  # fmt: skip
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for row in rows:
            cells = []
            for c in columns:
                v = row.get(c)
                if isinstance(v, dict):
                    v = "; ".join(f"{k}: {n}" for k, n in v.items() if n) or ""
                elif isinstance(v, list):
                    v = " ".join(f"{x:+.3f}" for x in v)
                elif isinstance(v, float):
                    v = f"{v:.4g}"
                cells.append("" if v is None else v)
            w.writerow(cells)


def write_feature_table(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["feature", "estimate", "reference", "error_m", "first_sighted_s"])
        for r in rows:
            w.writerow([r["feature"], " ".join(f"{v:.4f}" for v in r["estimate"]),
                        " ".join(f"{v:.4f}" for v in r["reference"]), f"{r['error']:.4f}",
                        "" if r["first_sighted"] is None else f"{r['first_sighted']:.2f}"])  # fmt: skip


def parameter_histories(session, parameters: list[dict], state, online: bool) -> list[ParameterHistory]:
    """The report's parameter records: batch (the estimate ±1σ beside the initial guess) or, for
    an online run, the values over time; misalignments as roll, pitch, yaw in degrees."""
    out = []
    for p in parameters:
        if p.get("feature") or p.get("time_varying"):
            continue
        name = p["name"]
        quaternion = p.get("unit") == "rpy_deg"
        labels = ["roll°", "pitch°", "yaw°"] if quaternion else None
        if online and name in state.histories and len(state.histories[name]) > 1:
            hist = state.histories[name]
            times = np.array([h[0] for h in hist])
            values = np.array([quaternion_to_rpy_degrees(h[1]) if quaternion else h[1] for h in hist])
            if all(h[2] is not None for h in hist):
                sig = np.array([np.degrees(h[2]) if quaternion else h[2] for h in hist])
            else:
                sig = None
            out.append(
                ParameterHistory(name, values, sigmas=sig, times=times, initial=p.get("initial"), components=labels)
            )
        else:
            sigma = p.get("sigma")
            out.append(
                ParameterHistory(
                    name,
                    np.atleast_1d(p["value"]),
                    sigmas=None if sigma is None else np.atleast_1d(sigma),
                    initial=p.get("initial"),
                    components=labels,
                )  # fmt: skip
            )
    return out


def write_run_report(out: Path, session, state, t, X, parameters, sensor_records, metadata, ground_truth) -> Path:
    cfg = session.config
    absolute = {n: (np.array(ts), np.array(zs)) for n, (ts, zs) in state.absolute.items() if ts}
    record = RunRecord(
        f"{cfg.name or 'roamfree'} — {session.mode}",
        "batch" if session.mode == "calibrate" else "online",
        t,
        X,
        ground_truth=ground_truth,
        alignment=None if cfg.ground_truth is None else cfg.ground_truth.alignment,
        absolute_readings=absolute,
        parameters=parameter_histories(session, parameters, state, session.mode == "track"),
        sensors=sensor_records,
        metadata={k: v for k, v in metadata.items() if v is not None},
    )
    return write_report(record, out / "report")


def write_summary(path: Path, summary: dict) -> None:
    path.write_text(json.dumps(_jsonable(summary), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
