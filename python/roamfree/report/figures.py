"""The report's figures, drawn with matplotlib's object API on the Agg canvas (no pyplot, no
display, no global state: safe in a worker thread or a headless CI).

Each function takes a :class:`~roamfree.report.record.RunRecord` (and what it needs besides),
writes one PNG and returns its path, or ``None`` when the record has nothing to draw. Times on
the axes count from the first pose (``record.t0``), since log stamps are often Unix seconds.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .alignment import TrajectoryError, align, associate
from .record import RunRecord, residual_statistics

_DPI = 110
_ESTIMATE = "#1f5fa8"
_TRUTH = "#222222"
_BAND = "#8fb4e3"
_READINGS = ["#d9822b", "#3a9a4a", "#a33ea1", "#c23b3b"]


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=_DPI)
    return path


def _grid(n: int, max_cols: int = 3) -> tuple[int, int]:
    cols = min(n, max_cols)
    return math.ceil(n / cols), cols


def plot_trajectory(record: RunRecord, path: Path) -> Path | None:
    """XY view of the estimate, the ground truth and the absolute readings, equal axes."""
    if len(record.times) == 0:
        return None
    fig = Figure(figsize=(7.5, 6.5), layout="constrained")
    ax = fig.add_subplot()
    est = record.poses[:, :3]
    label = "estimate"
    if record.ground_truth is not None:
        t_gt, p_gt = record.ground_truth
        ax.plot(p_gt[:, 0], p_gt[:, 1], color=_TRUTH, lw=1.2, ls="--", label="ground truth")
        if record.alignment is not None:
            _, x, y = associate(record.times, est, t_gt, p_gt)
            if len(x) >= 3:
                est = align(x, y, record.alignment).apply(est)
                label = f"estimate ({record.alignment.upper()}-aligned)"
    for k, (name, (_, p)) in enumerate(record.absolute_readings.items()):
        ax.plot(p[:, 0], p[:, 1], ".", ms=3, color=_READINGS[k % len(_READINGS)], alpha=0.6, label=f"{name} readings")
    ax.plot(est[:, 0], est[:, 1], color=_ESTIMATE, lw=1.6, label=label)
    ax.plot(est[0, 0], est[0, 1], "o", color=_ESTIMATE, ms=7, label="start")
    ax.plot(est[-1, 0], est[-1, 1], "s", color=_ESTIMATE, ms=7, label="end")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_title("Trajectory (world frame, top view)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_position_error(record: RunRecord, error: TrajectoryError | None, path: Path) -> Path | None:
    """Position error against ground truth over time, with the ATE RMSE and max."""
    if error is None or len(error.errors) == 0:
        return None
    fig = Figure(figsize=(8.5, 3.6), layout="constrained")
    ax = fig.add_subplot()
    t = error.times - record.t0
    ax.plot(t, error.errors, color=_ESTIMATE, lw=1.2, label="‖position error‖")
    ax.axhline(error.rmse, color="#c23b3b", lw=1.0, ls="--", label=f"RMSE {error.rmse:.3g} m")
    i = int(np.argmax(error.errors))
    ax.plot(t[i], error.errors[i], "v", color="#c23b3b", label=f"max {error.max:.3g} m")
    ax.set_xlabel("t − t0 (s)")
    ax.set_ylabel("error (m)")
    aligned = f", {record.alignment.upper()}-aligned" if record.alignment else ""
    ax.set_title(f"Position error against ground truth (ATE RMSE {error.rmse:.3g} m, max {error.max:.3g} m{aligned})")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def plot_parameters(record: RunRecord, path: Path, max_panels: int = 24) -> Path | None:
    """One panel per parameter component: value ±1σ over the run (online), or the estimate
    ±1σ beside the initial guess (batch); the true value when known."""
    panels = [(p, i) for p in record.parameters for i in range(p.values.shape[1])][:max_panels]
    if not panels:
        return None
    rows, cols = _grid(len(panels))
    fig = Figure(figsize=(3.6 * cols, 2.7 * rows), layout="constrained")
    for k, (p, i) in enumerate(panels):
        ax = fig.add_subplot(rows, cols, k + 1)
        sigma = None if p.sigmas is None else p.sigmas[:, i]
        if p.online:
            t = p.times - record.t0
            ax.plot(t, p.values[:, i], color=_ESTIMATE, lw=1.3, label="estimate")
            if sigma is not None:
                ax.fill_between(
                    t, p.values[:, i] - sigma, p.values[:, i] + sigma, color=_BAND, alpha=0.5, lw=0, label="±1σ"
                )
            if p.initial is not None:
                ax.axhline(p.initial[i], color="#888888", ls=":", lw=1.0, label="initial")
            ax.set_ylim(*_value_limits(p, i))
            ax.set_xlabel("t − t0 (s)")
        else:
            v = p.values[-1, i]
            if p.initial is not None:
                ax.plot([0], [p.initial[i]], "o", mfc="white", mec="#888888", ms=7, label="initial")
            ax.errorbar(
                [1],
                [v],
                yerr=None if sigma is None else [sigma[-1]],
                fmt="o",
                color=_ESTIMATE,
                capsize=5,
                label="estimate ±1σ",
            )
            ax.set_xticks([0, 1], ["initial", "estimate"])
            ax.set_xlim(-0.6, 1.6)
        title = p.label(i)
        if not p.online:
            title += f" = {p.values[-1, i]:.6g}" + ("" if sigma is None else f" ± {sigma[-1]:.2g}")
        if p.truth is not None:
            ax.axhline(p.truth[i], color=_TRUTH, ls="--", lw=1.0, label="truth")
        ax.set_title(title, fontsize=10)
        ax.grid(True, alpha=0.3)
        if k == 0:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(
        "Parameters" + (" over the run" if any(p.online for p, _ in panels) else ": estimate and initial guess")
    )
    return _save(fig, path)


def _value_limits(p, i: int) -> tuple[float, float]:
    """Y range of an online parameter panel: its values, initial guess and truth, padded by
    three final σ; the wide bands of the first estimates, before the readings determine the
    parameter, would otherwise flatten everything else."""
    v = p.values[:, i]
    points = [v[np.isfinite(v)]]
    for extra in (p.initial, p.truth):
        if extra is not None:
            points.append(extra[i : i + 1])
    allv = np.concatenate(points)
    lo, hi = float(allv.min()), float(allv.max())
    final_sigma = 0.0
    if p.sigmas is not None:
        s = p.sigmas[:, i][np.isfinite(p.sigmas[:, i])]
        final_sigma = float(s[-1]) if len(s) else 0.0
    pad = max(3 * final_sigma, 0.08 * (hi - lo), 1e-9 * max(abs(lo), abs(hi), 1.0))
    return lo - pad, hi + pad


def plot_residuals(record: RunRecord, path: Path) -> Path | None:
    """Per sensor, the histogram of its normalized residual components with the N(0, 1) density."""
    sensors = [s for s in record.sensors if residual_statistics(s.normalized) is not None]
    if not sensors:
        return None
    rows, cols = _grid(len(sensors))
    fig = Figure(figsize=(max(3.8 * cols, 6.0), 3.0 * rows), layout="constrained")
    grid = np.linspace(-5, 5, 401)
    density = np.exp(-0.5 * grid**2) / math.sqrt(2 * math.pi)
    for k, s in enumerate(sensors):
        ax = fig.add_subplot(rows, cols, k + 1)
        stats = residual_statistics(s.normalized)
        r = s.normalized.ravel()
        lim = max(5.0, min(float(np.percentile(np.abs(r), 99.5)), 50.0))
        ax.hist(
            np.clip(r, -lim, lim), bins=60, range=(-lim, lim), density=True, color=_BAND, edgecolor=_ESTIMATE, lw=0.4
        )
        ax.plot(grid, density, color="#c23b3b", lw=1.3, label="N(0, 1)")
        ax.set_title(f"{s.sensor}  (χ²/dof {stats.chi2_per_dof:.2f}, n = {stats.count}×{stats.dimension})", fontsize=9)
        ax.set_xlabel("normalized residual")
        ax.set_xlim(-lim, lim)
        ax.grid(True, alpha=0.3)
        if k == 0:
            ax.legend(fontsize=7)
    fig.suptitle("Normalized residuals per sensor (values beyond the axis at its ends)", fontsize=10)
    return _save(fig, path)
