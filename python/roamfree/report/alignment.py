"""Trajectory alignment and absolute trajectory error (ATE).

An estimate and a ground truth may be in different world frames (odometry-only estimates have
an arbitrary heading; a GNSS-anchored one does not). The alignment is the transform T that
minimises Σ ‖y_i − T(x_i)‖² over the associated positions x_i (estimate) and y_i (ground truth),
in closed form (Umeyama, "Least-squares estimation of transformation parameters between two
point patterns", IEEE TPAMI 13(4), 1991):

    μx, μy the means, Σ = 1/n Σ (y_i − μy)(x_i − μx)ᵀ = U D Vᵀ (SVD),
    S = diag(1, …, 1, det U · det V),  R = U S Vᵀ,
    s = tr(D S) / σx²  (σx² = 1/n Σ ‖x_i − μx‖²; s = 1 unless the scale is estimated),
    t = μy − s R μx.

``'se3'``: rotation and translation; ``'sim3'``: and scale; ``'se2'``: rotation about z and
translation in x, y only (planar robots: z is left as it is); ``None``: no alignment.

Association: the ground truth's positions are interpolated linearly at the estimate's times
(estimate poses outside the ground truth's time span are left out), or, with ``max_dt``, each
estimate pose is paired with the nearest ground-truth pose within ``max_dt`` seconds (as evo
does). The ATE is then the RMSE (and max, mean, median) of ‖y_i − T(x_i)‖.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Alignment:
    """y ≈ scale · rotation @ x + translation."""

    rotation: np.ndarray
    translation: np.ndarray
    scale: float = 1.0

    def apply(self, points) -> np.ndarray:
        return self.scale * np.asarray(points, dtype=float) @ self.rotation.T + self.translation


IDENTITY = Alignment(np.eye(3), np.zeros(3))


def umeyama(x, y, with_scale: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """(R, t, s) minimising Σ ‖y_i − (s R x_i + t)‖² for points (n, d) (module comment)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n, d = x.shape
    if y.shape != x.shape:
        raise ValueError(f"umeyama: point sets of shapes {x.shape} and {y.shape}")
    if n < d:
        raise ValueError(f"umeyama: {n} points cannot determine a {d}-D rotation")
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    U, D, Vt = np.linalg.svd(yc.T @ xc / n)
    S = np.eye(d)
    S[-1, -1] = np.sign(np.linalg.det(U) * np.linalg.det(Vt)) or 1.0
    if np.linalg.matrix_rank(yc.T @ xc / n, tol=1e-12 * max(D[0], 1e-300)) < d - 1:
        raise ValueError("umeyama: the points are (nearly) collinear; the rotation is not determined")
    R = U @ S @ Vt
    var_x = float(np.mean(np.sum(xc**2, axis=1)))
    s = float(np.trace(np.diag(D) @ S) / var_x) if with_scale else 1.0
    return R, my - s * R @ mx, s


def align(x, y, method: str | None) -> Alignment:
    """The :class:`Alignment` of positions ``x`` (n, 3) onto ``y`` (n, 3) by ``method``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if method is None:
        return IDENTITY
    if method in ("se3", "sim3"):
        R, t, s = umeyama(x, y, with_scale=method == "sim3")
        return Alignment(R, t, s)
    if method == "se2":
        R2, t2, _ = umeyama(x[:, :2], y[:, :2])
        R = np.eye(3)
        R[:2, :2] = R2
        return Alignment(R, np.array([t2[0], t2[1], 0.0]))
    raise ValueError(f"alignment must be None, 'se2', 'se3' or 'sim3', got {method!r}")


def associate(t_est, p_est, t_gt, p_gt, max_dt: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, estimate positions, ground-truth positions) paired as the module comment says."""
    t_est = np.asarray(t_est, dtype=float)
    t_gt = np.asarray(t_gt, dtype=float)
    p_est = np.asarray(p_est, dtype=float)[:, :3]
    p_gt = np.asarray(p_gt, dtype=float)[:, :3]
    if len(t_gt) == 0 or len(t_est) == 0:
        return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
    if np.any(np.diff(t_gt) < 0):
        raise ValueError("ground truth times must be non-decreasing")
    if max_dt is None:
        inside = (t_est >= t_gt[0]) & (t_est <= t_gt[-1])
        ts = t_est[inside]
        gt = np.stack([np.interp(ts, t_gt, p_gt[:, k]) for k in range(3)], axis=1)
        return ts, p_est[inside], gt
    j = np.clip(np.searchsorted(t_gt, t_est), 1, len(t_gt) - 1) if len(t_gt) > 1 else np.zeros(len(t_est), int)
    if len(t_gt) > 1:
        j = np.where(np.abs(t_gt[j - 1] - t_est) <= np.abs(t_gt[j] - t_est), j - 1, j)
    close = np.abs(t_gt[j] - t_est) <= max_dt
    return t_est[close], p_est[close], p_gt[j[close]]


@dataclass(frozen=True, eq=False)
class TrajectoryError:
    """Position errors of an estimate against ground truth after alignment."""

    times: np.ndarray
    errors: np.ndarray
    alignment: Alignment
    #: estimate poses with no ground truth to compare with (outside its span, or beyond max_dt)
    unmatched: int

    @property
    def rmse(self) -> float:
        return float(np.sqrt(np.mean(self.errors**2))) if len(self.errors) else float("nan")

    @property
    def max(self) -> float:
        return float(np.max(self.errors)) if len(self.errors) else float("nan")

    @property
    def mean(self) -> float:
        return float(np.mean(self.errors)) if len(self.errors) else float("nan")

    @property
    def median(self) -> float:
        return float(np.median(self.errors)) if len(self.errors) else float("nan")


def absolute_trajectory_error(
    t_est, est, t_gt, gt, alignment: str | None = None, max_dt: float | None = None
) -> TrajectoryError:
    """ATE of the estimate (times (N,), poses (N, ≥3)) against ground truth (module comment)."""
    ts, x, y = associate(t_est, est, t_gt, gt, max_dt)
    if len(ts) == 0:
        raise ValueError("no estimate pose has ground truth at its time (check the time bases)")
    T = align(x, y, alignment)
    errors = np.linalg.norm(y - T.apply(x), axis=1)
    return TrajectoryError(ts, errors, T, int(len(np.asarray(t_est)) - len(ts)))
