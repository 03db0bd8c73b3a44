"""Tables and figures of the LURCH reproduction, beside the paper's own numbers: Table 1 (marker
positions), Table 2 (calibration parameters), the online run's error and latency statistics,
Fig. 10 (calibration run) and Fig. 11 (online run), x-y position error against time.

Figures need matplotlib (Agg backend, PNG files); the tables are plain text.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..sim import lurch as truth
from ..sim.maths import quat_conj, quat_mul
from . import paper
from .lurch_calibration import CalibrationResult
from .lurch_online import OnlineResult
from .lurch_setup import LurchParameters


def rotation_error_degrees(estimate, true) -> float:
    """Angle of the rotation between two unit quaternions (w, x, y, z), degrees."""
    d = quat_mul(quat_conj(np.asarray(true, dtype=float)), np.asarray(estimate, dtype=float))
    return math.degrees(2.0 * math.atan2(np.linalg.norm(d[1:]), abs(d[0])))


def marker_errors(markers: dict[int, np.ndarray]) -> dict[int, float]:
    """{marker: distance of its estimate from the truth (m)}."""
    return {m: float(np.linalg.norm(p - truth.MARKER_POSITIONS[m])) for m, p in markers.items()}


def table1(result: CalibrationResult) -> str:
    """Table 1: the markers' estimates, truth and error, beside the paper's estimates and errors."""
    errors = marker_errors(result.markers)
    lines = [
        f"Table 1: marker positions after the calibration run ({result.mode}), m; error: distance to the truth; "
        "sigma: sqrt(trace) of the estimator's covariance (cm)",
        f"{'':5}{'estimate x, y, z':>26}{'truth x, y':>17}{'error':>10}{'sigma':>8}   |"
        f"{'paper: estimate x, y, z':>28}{'error':>10}",
    ]
    for m in range(len(truth.MARKER_POSITIONS)):
        gt = truth.MARKER_POSITIONS[m]
        ours = (
            f"{result.markers[m][0]:>8.3f}{result.markers[m][1]:>9.3f}{result.markers[m][2]:>9.3f}"
            f"{gt[0]:>8.3f}{gt[1]:>9.3f}{errors[m] * 100:>7.2f} cm{_marker_sigma(result, m):>8}"
            if m in result.markers
            else f"{'(never seen)':>26}{gt[0]:>8.3f}{gt[1]:>9.3f}{'':>18}"
        )
        theirs = paper.TABLE1_ESTIMATES[m]
        lines.append(
            f"M{m + 1:<4}{ours}   |{theirs[0]:>10.3f}{theirs[1]:>9.3f}{theirs[2]:>9.3f}"
            f"{paper.TABLE1_ERRORS_CM[m]:>7.2f} cm"
        )
    ours = np.array(list(errors.values())) * 100
    lines.append(
        f"error: max {ours.max():.2f} cm, mean {ours.mean():.2f} cm (the paper's: max "
        f"{paper.TABLE1_ERRORS_CM.max():.2f} cm, mean {paper.TABLE1_ERRORS_CM.mean():.2f} cm)"
    )
    return "\n".join(lines)


def _marker_sigma(result: CalibrationResult, m: int) -> str:
    """sqrt(trace) of the marker's covariance (cm): the RMS its error norm would have."""
    c = result.covariances.get(f"FM_{m + 1}_Fposition")
    return "" if c is None else f"{math.sqrt(np.trace(c)) * 100:.2f}"


def _quaternion(q) -> str:
    return " ".join(f"{c:+.4f}" for c in q)


def table2(result: CalibrationResult, guess: LurchParameters | None = None) -> str:
    """Table 2: estimate, initial guess and truth of each parameter and the error, with the
    paper's estimate and guess on the line below."""
    est, guess, true = result.parameters, guess or LurchParameters.initial_guess(), LurchParameters.truth()
    yaw = LurchParameters.yaw_degrees
    sigma = _sigmas(result)
    rows = [
        ("r (m)", f"{est.r:.5f}", f"{guess.r:.3f}", f"{true.r:.3f}", f"{(est.r - true.r) * 1e3:+.3f} mm{sigma['r']}"),
        ("L (m)", f"{est.L:.5f}", f"{guess.L:.3f}", f"{true.L:.3f}", f"{(est.L - true.L) * 1e3:+.3f} mm{sigma['L']}"),
        (
            "camera q (w x y z)",
            _quaternion(est.camera),
            _quaternion(guess.camera),
            _quaternion(true.camera),
            f"{rotation_error_degrees(est.camera, true.camera):.3f} deg{sigma['camera']}",
        ),
    ]
    for side in ("left", "right"):
        e, g, t = est.laser(side), guess.laser(side), true.laser(side)
        rows.append(
            (
                f"{side} laser q z",
                f"{e[3]:+.4f} (yaw {yaw(e):+.2f} deg)",
                f"{g[3]:+.4f} (yaw {yaw(g):+.0f} deg)",
                f"{t[3]:+.4f} (yaw {yaw(t):+.2f} deg)",
                f"{yaw(e) - yaw(t):+.3f} deg{sigma[side]}",
            )
        )
    theirs = [
        (f"{paper.TABLE2_R[0]:.3f}", f"{paper.TABLE2_R[1]:.3f}"),
        (f"{paper.TABLE2_L[0]:.3f}", f"{paper.TABLE2_L[1]:.3f}"),
        tuple(_quaternion(q) for q in paper.TABLE2_CAMERA),
        tuple(f"{qz:+.4f}" for qz in paper.TABLE2_LASER_LEFT_QZ),
        tuple(f"{qz:+.4f}" for qz in paper.TABLE2_LASER_RIGHT_QZ),
    ]
    width = 34
    lines = [
        f"Table 2: calibration parameters ({result.mode}); truth = the paper's estimates (camera normalised); "
        "sigma: the estimator's marginal standard deviation (camera: of its largest axis)",
        f"{'parameter':<20}{'estimate':<{width}}{'initial guess':<{width}}{'truth':<{width}}error",
    ]
    for (name, e, g, t, err), (pe, pg) in zip(rows, theirs):
        lines.append(f"{name:<20}{e:<{width}}{g:<{width}}{t:<{width}}{err}")
        lines.append(f"{'  paper':<20}{pe:<{width}}{pg}")
    return "\n".join(lines)


def _sigmas(result: CalibrationResult) -> dict[str, str]:
    """Printable marginal standard deviations of Table 2's parameters ('' without covariances)."""
    c = result.covariances
    if not c:
        return dict.fromkeys(("r", "L", "camera", "left", "right"), "")
    camera = math.degrees(math.sqrt(np.linalg.eigvalsh(c["Camera_misalignment"]).max()))
    out = {
        "r": f" (sigma {math.sqrt(c['Odo_r'][0, 0]) * 1e3:.2f})",
        "L": f" (sigma {math.sqrt(c['Odo_L'][0, 0]) * 1e3:.2f})",
        "camera": f" (sigma {camera:.3f})",
    }
    for side in ("left", "right"):
        out[side] = f" (sigma {math.degrees(math.sqrt(c[f'Hokuyo_{side}_misalignment'][2, 2])):.3f})"
    return out


def calibration_summary(result: CalibrationResult) -> str:
    lines = [f"calibration ({result.mode}), first {result.window:g} s, {result.readings} readings:"]
    for k, stage in enumerate(result.stages, 1):
        s = stage.stats
        lines.append(
            f"  stage {k} [{', '.join(stage.free)}]: {s.edges} edges, {s.tangent_dim} unknowns, {s.iterations} "
            f"LM iterations ({s.rejected_steps} rejected), cost {s.initial_cost:.5g} -> {s.final_cost:.5g}, "
            f"{s.termination}, {s.seconds:.2f} s"
        )
    e = np.linalg.norm(result.errors, axis=1) * 100
    lines.append(
        f"  total {result.iterations} iterations, {result.solve_seconds:.2f} s solving (paper: ~{paper.CALIBRATION_EDGES} "
        f"edges in < {paper.CALIBRATION_SECONDS:g} s per problem); x-y position error max {e.max():.2f} cm, "
        f"RMS {math.sqrt(np.mean(e**2)):.2f} cm"
    )
    return "\n".join(lines)


def online_summary(result: OnlineResult) -> str:
    newest = result.newest_error_norms() * 100
    final = np.linalg.norm(result.errors, axis=1) * 100
    lat = result.latencies * 1e3
    marker = np.array(list(marker_errors(result.markers).values())) * 100
    return "\n".join(
        [
            f"online run: {result.window:g} s window, {len(lat)} estimates (iterations=5, {result.solver}), "
            f"{result.marginalizations} marginalizations, calibrated parameters fixed, markers tracked online",
            f"  newest pose (real time) x-y error: max {newest.max():.2f} cm, RMS {math.sqrt(np.mean(newest**2)):.2f}, "
            f"median {np.median(newest):.2f}, 95th percentile {np.percentile(newest, 95):.2f} cm",
            f"  final trajectory x-y error (Fig. 11): max {final.max():.2f} cm, RMS {math.sqrt(np.mean(final**2)):.2f} cm",
            f"  markers at the end: max error {marker.max():.2f} cm, mean {marker.mean():.2f} cm ({len(marker)} seen)",
            f"  estimate latency: median {np.median(lat):.1f} ms, 99th percentile {np.percentile(lat, 99):.1f} ms, "
            f"iterations median {int(np.median(result.iterations))}; add_measurement "
            f"{result.add_seconds / max(result.add_calls, 1) * 1e6:.1f} us per call",
        ]
    )


def _plot(path: Path, title: str, curves) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.6), dpi=110)
    for t, values, label, style in curves:
        ax.plot(t, values * 100, style, label=label, linewidth=0.9)
    ax.axhline(0.0, color="0.6", linewidth=0.6)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position error (cm)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def figure10(result: CalibrationResult, path: Path) -> Path:
    """The paper's Fig. 10: x-y position error of the calibration run's trajectory."""
    t, e = result.times, result.errors
    _plot(
        path,
        f"Fig. 10: x-y position error, calibration run ({result.mode}, {result.window:g} s batch)",
        [(t, e[:, 0], "x", "C0-"), (t, e[:, 1], "y", "C1-"), (t, np.linalg.norm(e, axis=1), "|x-y|", "k-")],
    )
    return path


def figure11(result: OnlineResult, path: Path) -> Path:
    """The paper's Fig. 11: x-y position error of the online run (final trajectory), and the
    newest pose of each estimate."""
    t, e = result.times, result.errors
    _plot(
        path,
        f"Fig. 11: x-y position error, online run ({result.window:g} s window, {result.solver})",
        [
            (t, e[:, 0], "x (final)", "C0-"),
            (t, e[:, 1], "y (final)", "C1-"),
            (t, np.linalg.norm(e, axis=1), "|x-y| (final)", "k-"),
            (result.estimate_times, result.newest_error_norms(), "|x-y| newest pose, real time", "C3:"),
        ],
    )
    return path
