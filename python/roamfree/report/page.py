"""The report page: one ``index.html`` with its PNG figures beside it, in an output folder.

:func:`write_report` draws the figures of :mod:`roamfree.report.figures` and lays them out with
the tables a reader looks for first: the summary (trajectory length, duration, ATE), the
parameters (initial guess, estimate, 1σ, truth), and per sensor its readings (attached, waiting,
rejected with reasons, disabled by outlier rejection) and residual statistics (χ²/dof, bias).
Every value from the record is HTML-escaped.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from .alignment import TrajectoryError, absolute_trajectory_error
from .figures import plot_parameters, plot_position_error, plot_residuals, plot_trajectory
from .record import RunRecord, residual_statistics

_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto; max-width: 1100px;
       color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { font-size: 1.2em; margin-top: 1.8em;
       border-bottom: 1px solid #ddd; padding-bottom: 0.2em; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.92em; }
th, td { border: 1px solid #ddd; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f5f8; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.cards { display: flex; gap: 1em; flex-wrap: wrap; margin: 0.8em 0; }
.card { background: #f3f5f8; border-radius: 6px; padding: 0.6em 1em; min-width: 9em; }
.card .v { font-size: 1.4em; font-weight: 600; } .card .k { font-size: 0.8em; color: #555; }
.warn { color: #a33; font-weight: 600; } .ok { color: #2a7a3a; }
img { max-width: 100%; border: 1px solid #eee; margin: 0.5em 0; }
p.note { font-size: 0.88em; color: #555; }
"""


def _e(value) -> str:
    return html.escape(str(value))


def _num(v: float, digits: int = 4) -> str:
    if v is None or not np.isfinite(v):
        return "—"
    return f"{v:.{digits}g}"


def _table(header: list[str] | None, rows: list[list[str]], numeric: set[int] = frozenset()) -> str:
    head = "" if header is None else "<tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>"
    body = "".join(
        "<tr>"
        + "".join(f'<td class="num">{c}</td>' if i in numeric else f"<td>{c}</td>" for i, c in enumerate(row))
        + "</tr>"
        for row in rows
    )
    return f"<table>{head}{body}</table>"


def _path_length(poses: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(poses[:, :3], axis=0), axis=1))) if len(poses) > 1 else 0.0


def _summary(record: RunRecord, error: TrajectoryError | None) -> str:
    cards = [
        ("poses", f"{len(record.times)}"),
        ("duration", f"{record.times[-1] - record.times[0]:.1f} s" if len(record.times) > 1 else "—"),
        ("path length", f"{_path_length(record.poses):.1f} m"),
    ]
    if error is not None:
        cards += [("ATE RMSE", f"{error.rmse:.3g} m"), ("ATE max", f"{error.max:.3g} m")]
    return (
        '<div class="cards">'
        + "".join(f'<div class="card"><div class="v">{_e(v)}</div><div class="k">{_e(k)}</div></div>' for k, v in cards)
        + "</div>"
    )


def _parameters_table(record: RunRecord) -> str:
    rows = []
    for p in record.parameters:
        for i in range(p.values.shape[1]):
            sigma = None if p.sigmas is None else float(p.sigmas[-1, i])
            rows.append(
                [
                    _e(p.label(i)),
                    _num(None if p.initial is None else float(p.initial[i]), 6),
                    _num(float(p.values[-1, i]), 6),
                    _num(sigma, 3),
                    _num(None if p.truth is None else float(p.truth[i]), 6),
                    _num(
                        None if p.truth is None or not sigma else (float(p.values[-1, i]) - float(p.truth[i])) / sigma,
                        2,
                    ),
                ]
            )
    return _table(
        ["parameter", "initial guess", "final estimate", "1σ", "truth", "(estimate − truth)/σ"], rows, {1, 2, 3, 4, 5}
    )


def _sensors_table(record: RunRecord) -> str:
    rows = []
    for s in record.sensors:
        stats = residual_statistics(s.normalized)
        reasons = "; ".join(f"{_e(r)}: {n}" for r, n in sorted(s.rejected_reasons.items())) or "—"
        outliers = [f"disabled {s.disabled}"] if s.disabled else []
        if s.robust_kernel:
            outliers.append(_e(s.robust_kernel))
        if s.gate is not None:
            outliers.append(f"gate χ² {s.gate:g}")
        if stats is None:
            chi2, bias, beyond = "—", "—", "—"
        else:
            flag = "warn" if not 0.5 <= stats.chi2_per_dof <= 2.0 else "ok"
            chi2 = f'<span class="{flag}">{stats.chi2_per_dof:.3g}</span>'
            bias = " ".join(f"{m:+.2f}" for m in stats.mean)
            beyond = f"{100 * stats.beyond_3sigma:.2f} %"
        rows.append(
            [
                _e(s.sensor),
                _e(s.sensor_type),
                str(s.attached),
                str(s.waiting),
                f"{s.rejected}" + (f"<br><small>{reasons}</small>" if s.rejected else ""),
                "—" if stats is None else f"{stats.count} × {stats.dimension}",
                chi2,
                bias,
                beyond,
                ", ".join(outliers) or "—",
            ]
        )
    return _table(
        [
            "sensor",
            "type",
            "attached",
            "waiting",
            "rejected",
            "residuals",
            "χ²/dof",
            "mean residual",
            "|r| > 3",
            "outlier rejection",
        ],
        rows,
        {2, 3, 4, 5, 6, 8},
    )


def write_report(record: RunRecord, out_dir: str | Path) -> Path:
    """Write ``index.html`` and its figures into ``out_dir`` (created); returns the page's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    error = None
    if record.ground_truth is not None and len(record.times):
        try:
            error = absolute_trajectory_error(
                record.times, record.poses, *record.ground_truth, alignment=record.alignment
            )
        except ValueError:
            error = None  # no overlap in time: said on the page
    figures = {
        "trajectory": plot_trajectory(record, out / "trajectory.png"),
        "error": plot_position_error(record, error, out / "position_error.png"),
        "parameters": plot_parameters(record, out / "parameters.png"),
        "residuals": plot_residuals(record, out / "residuals.png"),
    }

    def img(key: str, alt: str) -> str:
        return f'<img src="{figures[key].name}" alt="{_e(alt)}">' if figures[key] is not None else ""

    what = f"{record.mode} run, {len(record.sensors)} sensors, {len(record.parameters)} estimated parameters"
    parts = [f"<h1>{_e(record.title)}</h1>", f"<p>{_e(what)}</p>", _summary(record, error)]
    if record.metadata:
        parts.append(_table(None, [[f"<b>{_e(k)}</b>", _e(v)] for k, v in record.metadata.items()]))
    parts += ["<h2>Trajectory</h2>", img("trajectory", "trajectory, top view")]
    if record.ground_truth is not None:
        parts.append("<h2>Error against ground truth</h2>")
        if error is None:
            parts.append('<p class="warn">The ground truth does not overlap the estimate in time.</p>')
        else:
            aligned = f"after {record.alignment.upper()} alignment" if record.alignment else "without alignment"
            parts.append(
                f"<p>ATE RMSE <b>{error.rmse:.4g} m</b>, max {error.max:.4g} m, mean {error.mean:.4g} m, "
                f"median {error.median:.4g} m over {len(error.errors)} poses ({_e(aligned)}; "
                f"{error.unmatched} poses without ground truth at their time).</p>"
            )
            parts.append(img("error", "position error over time"))
    if record.parameters:
        parts += ["<h2>Parameters</h2>", _parameters_table(record), img("parameters", "parameter convergence")]
    if record.sensors:
        parts += [
            "<h2>Sensors</h2>",
            _sensors_table(record),
            '<p class="note">Normalized residuals are the edges\' errors whitened by their reading covariance; '
            "each component is N(0, 1) when the sensor's covariance is right, so χ²/dof ≈ 1 (a little less "
            "at the estimate). Much larger: the covariance is too small or outliers remain; much smaller: it is "
            "too large. A mean residual away from 0 is a bias the model does not capture.</p>",
            img("residuals", "residual histograms"),
        ]
        if figures["residuals"] is None:
            parts.append('<p class="note">No residuals were given for any sensor.</p>')
    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{_e(record.title)}</title><style>{_STYLE}</style></head><body>\n"
        + "\n".join(parts)
        + "\n</body></html>\n"
    )
    path = out / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
