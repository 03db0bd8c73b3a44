"""The base of every simulated scenario: a true motion as a function of time on a tick grid,
deterministic noise per seed and sensor name, and every sensor generator built on the two.

A subclass is a frozen dataclass with the fields ``duration`` (s after t0), ``seed`` and
``t0`` (s), whose ``tick_rate`` (Hz) gives the grid ``t_k = t0 + k / tick_rate``, k = 0..K,
and which implements the truth:

* ``pose_at(t)``: exact true pose(s) ``[x y z qw qx qy qz]`` at time(s) t in [t0, t_end];
* ``body_twist_at(t)``: the robot-frame twist ``(v_O, w_O)``, each (..., 3), of the interval
  ``(t_{k-1}, t_k]`` containing t. The motion is a constant body twist within each interval
  (integrated exactly, :mod:`roamfree.sim.maths`), so a velocity reading at ``t_k`` is the
  twist the estimator's order-1 residual sees between the poses at ``t_{k-1}`` and ``t_k``.

Noise
=====
Every sensor draws its random numbers from a sub-stream private to its ``name``,
``numpy.random.default_rng([seed, crc32(name)])`` (:meth:`Scenario.rng`; standard normals from
:meth:`Scenario.noise`): asking for one sensor never changes another's noise, two sensors with
different names get independent noise, calling a generator twice gives identical data, and the
draws do not depend on the standard deviations, so ``noisy - noise_free`` is exactly
``std * N(0, 1)``.

Reading times of a rate-based sensor are ``t0 + j / rate``, j >= 1, up to the last tick; when
the rate divides the tick rate they are bitwise equal to tick times.
"""

from __future__ import annotations

import functools
import math
import zlib
from typing import ClassVar

import numpy as np

from . import checks
from .feature_sensors import FeatureSensors
from .motion_sensors import MotionSensors
from .readings import GroundTruth, Readings


class Scenario(MotionSensors, FeatureSensors):
    """A true motion on a tick grid with its sensors (see the module docstring)."""

    #: Fields that must be positive numbers (coerced to float), checked by ``__post_init__``.
    positive_fields: ClassVar[tuple[str, ...]] = ("duration",)

    def __post_init__(self):
        for name in self.positive_fields:
            object.__setattr__(self, name, checks.positive(name, getattr(self, name)))
        object.__setattr__(self, "t0", checks.finite("t0", self.t0))
        object.__setattr__(self, "seed", checks.seed(self.seed))
        if self.n_intervals < 1:
            raise ValueError(
                f"duration must cover at least one tick (1/{self.tick_rate_name} = {1 / self.tick_rate:g} s), "
                f"got {self.duration!r}"
            )

    # ---- what a subclass provides ------------------------------------------------------

    #: Name of the field that holds the tick rate (for error messages).
    tick_rate_name: ClassVar[str] = "rate"

    @property
    def tick_rate(self) -> float:
        """Rate of the tick grid (Hz)."""
        return getattr(self, self.tick_rate_name)

    def pose_at(self, t) -> np.ndarray:
        raise NotImplementedError

    def body_twist_at(self, t):
        raise NotImplementedError

    # ---- timing ----------------------------------------------------------------------

    @property
    def n_intervals(self) -> int:
        """Number K of tick intervals."""
        # The small tolerance keeps e.g. 60 s * 50 Hz at 3000 despite rounding.
        return int(math.floor(self.duration * self.tick_rate + checks.TICK_TOL))

    @property
    def dt(self) -> float:
        """Tick period [s]."""
        return 1.0 / self.tick_rate

    @functools.cached_property
    def tick_times(self) -> np.ndarray:
        """t_0 .. t_K, as t0 + k / rate (not a running sum, so they carry no accumulated error)."""
        return self.t0 + np.arange(self.n_intervals + 1) / self.tick_rate

    @property
    def t_end(self) -> float:
        """Time of the last tick."""
        return float(self.tick_times[-1])

    def interval_index(self, t) -> np.ndarray:
        """Index k >= 1 of the interval (t_{k-1}, t_k] containing t.

        t = t0 maps to interval 1. Times within a relative 1e-9 tick of t_k are
        treated as t_k. Raises ValueError if t is outside [t0, t_end].
        """
        t = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(t)):
            raise ValueError("t must be finite")
        ticks = (t - self.t0) * self.tick_rate
        K = self.n_intervals
        tol = checks.TICK_TOL * np.maximum(1.0, np.abs(ticks))
        if np.any(ticks < -tol) or np.any(ticks > K + tol):
            raise ValueError(f"t must lie in [t0, t_end] = [{self.t0}, {self.t_end}]")
        nearest = np.round(ticks)
        k = np.where(np.abs(ticks - nearest) <= tol, nearest, np.ceil(ticks))
        return np.clip(k, 1, K).astype(int)

    def reading_times(self, rate, require_ticks: bool = False, argname: str = "rate") -> np.ndarray:
        """Times t0 + j / rate, j >= 1, up to t_end.

        If rate divides the tick rate the times are taken from the tick grid, so they are
        bitwise equal to tick times; with ``require_ticks`` any other rate raises ValueError.
        """
        rate = checks.positive(argname, rate)
        ratio = self.tick_rate / rate  # ticks per reading
        step = round(ratio)
        on_grid = step >= 1 and abs(ratio - step) <= checks.TICK_TOL * max(1.0, ratio)
        if on_grid:
            return self.tick_times[step::step].copy()
        if require_ticks:
            raise ValueError(
                f"{argname} must divide the tick rate ({self.tick_rate_name} = {self.tick_rate:g} Hz) "
                f"so readings fall on ticks, got {rate!r}"
            )
        n = int(math.floor(self.n_intervals * rate / self.tick_rate + checks.TICK_TOL))
        return self.t0 + np.arange(1, n + 1) / rate

    # ---- truth and noise --------------------------------------------------------------

    def ground_truth(self) -> GroundTruth:
        """True poses at all ticks t_0..t_K (t0 included). Unpacks as (t, poses)."""
        return GroundTruth(self.tick_times.copy(), self.pose_at(self.tick_times))

    def rng(self, name: str) -> np.random.Generator:
        """A fresh generator of the sub-stream private to sensor ``name``."""
        # crc32 is stable across runs and platforms, unlike hash().
        return np.random.default_rng([self.seed, zlib.crc32(name.encode("utf-8"))])

    def noise(self, name: str, shape) -> np.ndarray:
        """Standard normal draws from the sub-stream private to sensor ``name``."""
        return self.rng(name).standard_normal(shape)

    def tick_readings(self, name: str, truth, std) -> Readings:
        """Readings at t_1..t_K, one per interval: truth (K, d) + std (d,) * N(0, 1), with the
        covariance diag(std^2)."""
        name = checks.sensor_name(name)
        std = np.broadcast_to(np.asarray(std, dtype=float), np.shape(truth)[-1:])
        z = truth + std * self.noise(name, np.shape(truth))
        return Readings(self.tick_times[1:].copy(), z, np.diag(std**2), None, name)
