"""What a run leaves to report on: plain data, filled by whoever ran the estimation.

A :class:`RunRecord` holds the estimated trajectory, optional ground truth and absolute readings
(GNSS fixes) to draw beside it, the history of every estimated parameter, and per sensor its
reading counts and the **normalized residuals** of its edges at the final estimate. Nothing here
calls the solver: the command line fills a record from a :class:`roamfree.FusionProblem`
(trajectory, counts, parameters and their covariances) and, once the core exposes them, from its
per-edge residuals.

Normalized residuals: an edge with error e and reading covariance Σ = L Lᵀ has the whitened
residual r = L⁻¹ e, each component ~ N(0, 1) when the sensor's noise model is right. Over a
sensor's M edges of dimension d, the chi-square per degree of freedom

    χ²/dof = Σᵢ ‖rᵢ‖² / (M d)

is ≈ 1 for a consistent model, ≫ 1 when the configured covariance is too small (or outliers
remain), ≪ 1 when it is too large. At the estimate the residuals have fewer degrees of freedom
than M d (the estimated states absorb some), so a well-modelled sensor shows a little under 1.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(eq=False)
class ParameterHistory:
    """One estimated parameter over a run.

    ``values``: (K, n) estimates, one row per solve of an online run (at ``times``, (K,), e.g.
    the newest pose's time), or one row for a batch run (``times=None``). ``sigmas``: (K, n)
    standard deviations (square roots of the marginal covariance's diagonal), if computed.
    ``initial``: (n,) the initial guess; ``truth``: (n,) the true value, when known (simulation).
    ``components``: a label per component (default ``[0]``, ``[1]``, …).
    """

    name: str
    values: np.ndarray
    sigmas: np.ndarray | None = None
    times: np.ndarray | None = None
    initial: np.ndarray | None = None
    truth: np.ndarray | None = None
    components: Sequence[str] | None = None

    def __post_init__(self):
        # a 1-D array is one estimate of a vector, or, with times, a scalar over time
        over_time = self.times is not None

        def rows(v) -> np.ndarray:
            v = np.asarray(v, dtype=float)
            return v.reshape(-1, 1) if v.ndim == 1 and over_time else np.atleast_2d(v)

        self.values = rows(self.values)
        k, n = self.values.shape
        if self.sigmas is not None:
            self.sigmas = rows(self.sigmas)
            if self.sigmas.shape != (k, n):
                raise ValueError(f"parameter '{self.name}': sigmas {self.sigmas.shape} for values {self.values.shape}")
        if self.times is not None:
            self.times = np.asarray(self.times, dtype=float).reshape(-1)
            if self.times.shape[0] != k:
                raise ValueError(f"parameter '{self.name}': {self.times.shape[0]} times for {k} estimates")
        for what in ("initial", "truth"):
            v = getattr(self, what)
            if v is not None:
                v = np.asarray(v, dtype=float).reshape(-1)
                if v.shape[0] != n:
                    raise ValueError(f"parameter '{self.name}': {what} has {v.shape[0]} values, the estimate {n}")
                setattr(self, what, v)
        if self.components is not None and len(self.components) != n:
            raise ValueError(f"parameter '{self.name}': {len(self.components)} component labels for {n} values")

    @property
    def online(self) -> bool:
        return self.times is not None and len(self.times) > 1

    def label(self, i: int) -> str:
        if self.values.shape[1] == 1:
            return self.name
        return f"{self.name} {self.components[i] if self.components else f'[{i}]'}"


@dataclass(eq=False)
class SensorResiduals:
    """One sensor's readings and residuals.

    ``normalized``: (M, d) whitened residuals of its edges that are in the cost at the final
    estimate (module comment), ``None`` when not available. ``attached``, ``waiting``,
    ``rejected``, ``rejected_reasons``: the problem's counts (:meth:`FusionProblem.get_counts`).
    ``disabled``: edges taken out of the cost by outlier rejection (consensus); ``robust_kernel``:
    e.g. ``'CAUCHY k=2.385'``; ``gate``: the Mahalanobis gate (χ²), if any.
    """

    sensor: str
    sensor_type: str = ""
    normalized: np.ndarray | None = None
    attached: int = 0
    waiting: int = 0
    rejected: int = 0
    rejected_reasons: dict = field(default_factory=dict)
    disabled: int = 0
    robust_kernel: str | None = None
    gate: float | None = None

    def __post_init__(self):
        if self.normalized is not None:
            r = np.asarray(self.normalized, dtype=float)
            self.normalized = r.reshape(-1, 1) if r.ndim == 1 else r
            if self.normalized.ndim != 2:
                raise ValueError(f"sensor '{self.sensor}': normalized residuals must be (M, d), got {r.shape}")

    @classmethod
    def from_counts(cls, sensor: str, sensor_type: str, counts: dict, **kw) -> SensorResiduals:
        """From a :meth:`FusionProblem.get_counts` dict."""
        return cls(
            sensor,
            sensor_type,
            attached=int(counts.get("attached", 0)),
            waiting=int(counts.get("waiting", 0)),
            rejected=int(counts.get("rejected", 0)),
            rejected_reasons=dict(counts.get("rejected_reasons", {})),
            **kw,
        )


@dataclass(frozen=True)
class ResidualStatistics:
    """Summary of one sensor's normalized residuals (see the module comment for χ²/dof)."""

    count: int
    dimension: int
    chi2_per_dof: float
    #: mean of each component (a bias the model does not capture shows here)
    mean: tuple[float, ...]
    #: standard deviation of each component (≈ 1 for a consistent covariance)
    std: tuple[float, ...]
    max_abs: float
    #: fraction of components beyond 3 (0.27 % for N(0, 1))
    beyond_3sigma: float


def residual_statistics(normalized: np.ndarray | None) -> ResidualStatistics | None:
    """The :class:`ResidualStatistics` of (M, d) normalized residuals, ``None`` for none."""
    if normalized is None or normalized.size == 0:
        return None
    r = np.asarray(normalized, dtype=float)
    m, d = r.shape
    return ResidualStatistics(
        count=m,
        dimension=d,
        chi2_per_dof=float(np.sum(r**2) / (m * d)),
        mean=tuple(float(v) for v in r.mean(axis=0)),
        std=tuple(float(v) for v in r.std(axis=0)),
        max_abs=float(np.max(np.abs(r))),
        beyond_3sigma=float(np.mean(np.abs(r) > 3.0)),
    )


@dataclass(eq=False)
class RunRecord:
    """Everything a report shows about one run (module comment).

    ``mode``: ``'batch'`` (calibration) or ``'online'`` (tracking). ``times`` (N,), ``poses``
    (N, 7) ``[x y z qw qx qy qz]``: the estimated trajectory in the world frame.
    ``ground_truth``: (times, poses (·, ≥3)) if known; ``alignment``: how the estimate is aligned
    to it for the error (None, 'se2', 'se3', 'sim3'; see :mod:`roamfree.report.alignment`).
    ``absolute_readings``: sensor name → (times, positions (M, 3)) in the world frame, drawn on
    the trajectory (e.g. GNSS in local ENU). ``metadata``: name → text (configuration, log,
    solver, ENU origin, …), shown as a table.
    """

    title: str
    mode: str
    times: np.ndarray
    poses: np.ndarray
    ground_truth: tuple[np.ndarray, np.ndarray] | None = None
    alignment: str | None = None
    absolute_readings: dict = field(default_factory=dict)
    parameters: list[ParameterHistory] = field(default_factory=list)
    sensors: list[SensorResiduals] = field(default_factory=list)
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.mode not in ("batch", "online"):
            raise ValueError(f"run mode must be 'batch' or 'online', got {self.mode!r}")
        self.times = np.asarray(self.times, dtype=float).reshape(-1)
        self.poses = np.asarray(self.poses, dtype=float).reshape(-1, 7)
        if self.poses.shape[0] != self.times.shape[0]:
            raise ValueError(f"{self.times.shape[0]} times for {self.poses.shape[0]} poses")
        if self.ground_truth is not None:
            t, p = self.ground_truth
            t = np.asarray(t, dtype=float).reshape(-1)
            p = np.asarray(p, dtype=float)
            if p.ndim != 2 or p.shape[0] != t.shape[0] or p.shape[1] < 3:
                raise ValueError(f"ground truth: {t.shape[0]} times for positions of shape {p.shape}")
            self.ground_truth = (t, p)
        readings = {}
        for name, (t, p) in self.absolute_readings.items():
            t = np.asarray(t, dtype=float).reshape(-1)
            p = np.asarray(p, dtype=float).reshape(-1, 3)
            if p.shape[0] != t.shape[0]:
                raise ValueError(f"absolute readings of '{name}': {t.shape[0]} times for {p.shape[0]} positions")
            readings[name] = (t, p)
        self.absolute_readings = readings

    @property
    def t0(self) -> float:
        """The time that plots count from (the first pose's)."""
        return float(self.times[0]) if len(self.times) else 0.0
