"""Numbers that say how good a run is: error against ground truth, distance to absolute readings
(GNSS fixes), feature errors against surveyed positions, and per-sensor residual statistics.

* **ATE** (:func:`roamfree.report.absolute_trajectory_error`): position error at the estimate's
  times against the ground truth interpolated there, after the configured alignment; times in a
  gap of the ground truth (more than twice its median spacing) are left out, and against a planar
  ground truth (no ``z`` column) the error is horizontal.
* **Distance to fixes**: for each ``ABSOLUTE_POSITION`` reading, the distance from the
  estimated antenna position ``p + R S`` at its time (position interpolated linearly between the
  bracketing poses, orientation of the nearer one) to the fix — horizontal (x, y: a GNSS
  altitude is often useless) and 3-D; also after the best SE(2) alignment of the trajectory to
  the fixes, which scores the shape of a trajectory whose start heading was a guess.
* **Sensors**: per configured sensor (a ``one_per`` family together), the counts, what the
  outlier handling did, and the statistics of the whitened residuals of its edges in the cost
  (:func:`roamfree.report.residual_statistics`: χ²/dof ≈ 1 when the covariance is right).
"""

from __future__ import annotations

import numpy as np

from ..quaternions import quat_to_rot
from ..report import SensorResiduals, absolute_trajectory_error, residual_statistics, umeyama


def interpolate_positions(t, poses, at) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kept mask, positions (M, 3), rotations (M, 3, 3)) of a trajectory at times ``at`` inside it."""
    t = np.asarray(t, dtype=float)
    at = np.asarray(at, dtype=float)
    keep = (at >= t[0]) & (at <= t[-1]) if len(t) else np.zeros(len(at), bool)
    a = at[keep]
    p = np.stack([np.interp(a, t, poses[:, k]) for k in range(3)], axis=1) if len(a) else np.zeros((0, 3))
    j = np.clip(np.searchsorted(t, a), 1, max(len(t) - 1, 1))
    nearer = np.where(np.abs(t[j - 1] - a) <= np.abs(t[j] - a), j - 1, j) if len(t) > 1 else np.zeros(len(a), int)
    R = quat_to_rot(poses[nearer, 3:7]) if len(a) else np.zeros((0, 3, 3))
    return keep, p, R


def distance_to_fixes(t, poses, fix_t, fix_z, lever_arm) -> dict | None:
    """Distances of a trajectory to absolute position readings (module comment)."""
    fix_t = np.asarray(fix_t, dtype=float)
    fix_z = np.asarray(fix_z, dtype=float).reshape(-1, 3)
    if len(t) < 2 or len(fix_t) == 0:
        return None
    keep, p, R = interpolate_positions(t, np.asarray(poses), fix_t)
    if not np.any(keep):
        return None
    antenna = p + np.einsum("nij,j->ni", R, np.asarray(lever_arm, dtype=float))
    z = fix_z[keep]
    horizontal = np.linalg.norm(antenna[:, :2] - z[:, :2], axis=1)
    spatial = np.linalg.norm(antenna - z, axis=1)
    out = {
        "fixes": int(np.count_nonzero(keep)),
        "horizontal_rms": float(np.sqrt(np.mean(horizontal**2))),
        "horizontal_median": float(np.median(horizontal)),
        "horizontal_max": float(np.max(horizontal)),
        "spatial_rms": float(np.sqrt(np.mean(spatial**2))),
    }
    if len(z) >= 3:
        try:
            R2, t2, _ = umeyama(antenna[:, :2], z[:, :2])
            aligned = np.linalg.norm(antenna[:, :2] @ R2.T + t2 - z[:, :2], axis=1)
            out["horizontal_rms_se2_aligned"] = float(np.sqrt(np.mean(aligned**2)))
            out["horizontal_median_se2_aligned"] = float(np.median(aligned))
        except ValueError:
            pass
    return out


def inside_ground_truth(t, gt_t) -> np.ndarray:
    """Mask of the times ``t`` whose bracketing ground-truth samples are at most twice the median
    spacing apart: ground truth is not interpolated across its gaps (a motion-capture system
    losing track), where the chord between two samples is not where the robot was."""
    t = np.asarray(t, dtype=float)
    gt_t = np.asarray(gt_t, dtype=float)
    if len(gt_t) < 2:
        return np.zeros(len(t), dtype=bool)
    j = np.clip(np.searchsorted(gt_t, t), 1, len(gt_t) - 1)
    spacing = gt_t[j] - gt_t[j - 1]
    return (t >= gt_t[0]) & (t <= gt_t[-1]) & (spacing <= 2.0 * np.median(np.diff(gt_t)))


def trajectory_error(t, poses, ground_truth, alignment, planar: bool = False) -> dict | None:
    """The ATE (module comment) at the estimate's times inside the ground truth (not in its gaps);
    ``planar``: the ground truth has no height, so the estimate's is not compared either."""
    if ground_truth is None or len(t) == 0:
        return None
    keep = inside_ground_truth(t, ground_truth[0])
    if not keep.any():
        return None
    poses = np.array(poses, dtype=float)[keep]
    if planar:
        poses[:, 2] = 0.0
    try:
        e = absolute_trajectory_error(np.asarray(t)[keep], poses, *ground_truth, alignment=alignment)
    except ValueError:
        return None
    return {"rmse": e.rmse, "max": e.max, "mean": e.mean, "median": e.median, "poses": int(len(e.errors)),
            "alignment": alignment or "none"}  # fmt: skip


def _kernel_text(problem, name: str) -> str | None:
    kernel, k = problem.get_robust_kernel(name)
    return None if kernel is None else f"{kernel.value} k={k:g}"


def sensor_statistics(session) -> tuple[list[dict], list[SensorResiduals]]:
    """Per configured sensor (families together): a summary dict and the report's
    :class:`SensorResiduals` (module comment)."""
    problem = session.problem
    groups: dict[str, list] = {}
    for logical in session.sources.sensors:
        groups.setdefault(logical.family or logical.name, []).append(logical)
    rows, records = [], []
    for name, members in groups.items():
        cfg = members[0].config
        counts = {"attached": 0, "waiting": 0, "rejected": 0, "rejected_reasons": {}}
        active, outliers, inactive, downweighted, edges = [], 0, 0, 0, 0
        for m in members:
            c = problem.get_counts(m.name)
            for k in ("attached", "waiting", "rejected"):
                counts[k] += c[k]
            for reason, n in c["rejected_reasons"].items():
                counts["rejected_reasons"][reason.value] = counts["rejected_reasons"].get(reason.value, 0) + n
            res = problem.get_sensor_residuals(m.name)
            edges += len(res.t)
            if len(res.t) == 0:
                continue
            r = res.residuals if isinstance(res.residuals, np.ndarray) else None
            if r is not None and r.size:
                active.append(r[res.active])
            outliers += int(np.count_nonzero(res.outlier))
            inactive += int(np.count_nonzero(~res.active & ~res.outlier))
            downweighted += int(np.count_nonzero(res.active & (res.weight < 0.5)))
        dims = {a.shape[1] for a in active if a.size}
        normalized = np.concatenate([a for a in active if a.size]) if len(dims) == 1 else None
        stats = residual_statistics(normalized)
        not_fed = {
            "before_first_master": sum(session.before_first_master.get(m.name, 0) for m in members),
            "outside_time_window": sum(session.outside_window.get(m.name, 0) for m in members),
            "invalid": sum(session.invalid.get(m.name, [0])[0] for m in members),
        }
        kernel = _kernel_text(problem, members[0].name)
        row = {
            "sensor": name,
            "type": cfg.type,
            "logical_sensors": len(members),
            **{k: counts[k] for k in ("attached", "waiting", "rejected")},
            "rejected_reasons": counts["rejected_reasons"],
            "not_fed": not_fed,
            "invalid_example": next((session.invalid[m.name][1] for m in members if m.name in session.invalid), None),
            "edges": edges,
            "edges_in_cost": 0 if normalized is None else int(normalized.shape[0]),
            "disabled_by_consensus": outliers,
            "disabled_sensor_edges": inactive,
            "robust_kernel": kernel,
            "downweighted_below_half": downweighted,
            "gate_chi2": cfg.gate,
        }
        if stats is not None:
            row.update(
                chi2_per_dof=stats.chi2_per_dof,
                residual_dimension=stats.dimension,
                mean=list(stats.mean),
                std=list(stats.std),
                beyond_3sigma=stats.beyond_3sigma,
                max_abs=stats.max_abs,
            )
        rows.append(row)
        record = SensorResiduals.from_counts(name, cfg.type, counts, normalized=normalized, disabled=outliers,
                                             robust_kernel=kernel, gate=cfg.gate)  # fmt: skip
        records.append(record)
    return rows, records


def feature_errors(session, reference: dict) -> list[dict]:
    """Estimated feature positions of the reference's ``one_per`` sensor against the surveyed ones."""
    ref = session.config.reference_features
    out = []
    problem = session.problem
    for logical in session.sources.sensors:
        if logical.family != ref.sensor:
            continue
        name = f"{logical.name}_Fposition"
        if name not in problem.parameters or logical.key not in reference:
            continue
        est = problem.get_parameter(name)
        truth = reference[logical.key]
        n = len(ref.position)
        out.append({
            "feature": logical.key,
            "estimate": est[:n].tolist(),
            "reference": truth[:n].tolist(),
            "error": float(np.linalg.norm(est[:n] - truth[:n])),
            "first_sighted": session.first_sighted.get(name),
        })  # fmt: skip
    return out
