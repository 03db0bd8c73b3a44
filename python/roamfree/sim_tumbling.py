"""A sensor head tumbling in 3-D: the calibration motion a planar robot cannot make.

Calibrating a magnetometer's soft and hard iron (A, b) needs the field seen from many
directions: a robot that only turns about the vertical sees ``R_WS^T h`` sweep a single
cone, which leaves 3 of the 12 unknowns of (A, b) undetermined. This scenario turns a body
about all three axes while it drifts slowly, like a hand waving a sensor through a
figure-eight. Its timing, noise streams, conventions and every sensor generator are those of
:class:`roamfree.sim.DiffDriveScenario` (see :mod:`roamfree.sim` and
:mod:`roamfree.sim_sensors`).

Motion
======
Ticks at ``t_k = t0 + k / rate``. Over interval ``(t_{k-1}, t_k]`` the robot-frame twist is
constant, the smooth commanded twist taken at the interval midpoint tau (seconds from t0)::

    w_O = spin  [sin(2 pi tau / 7), sin(2 pi tau / 11 + 1), cos(2 pi tau / 13)]      (rad/s)
    v_O = speed [1 + 0.3 sin(2 pi tau / 5), 0.3 cos(2 pi tau / 9), 0.2 sin(2 pi tau / 6)]  (m/s)

and it is integrated exactly (rigid-body motion with constant body twist): over a time s,
``q(s) = q (x) exp(w s)`` and ``p(s) = p + R J(w s) v s``, with J the left Jacobian of SO(3).
The pose at t0 is the identity.

Its master sensor is a GENERIC_ODOMETER (:meth:`TumblingScenario.odometer`): the body twist
read at every tick, e.g. a visual-inertial odometry front end.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers

import numpy as np

from ._sim_common import (
    Readings,
    _finite,
    _non_negative,
    _positive,
    _sensor_name,
    _unit_quat,
    _vector,
    quat_mul,
    quat_to_rot,
)
from .sim import DiffDriveScenario, GroundTruth
from .sim_sensors import SensorReadings, _canonical, quat_exp


def _hat(w):
    """Cross-product matrices (..., 3, 3) of vectors (..., 3)."""
    x, y, z = np.moveaxis(np.asarray(w, dtype=float), -1, 0)
    o = np.zeros_like(x)
    return np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)


def _left_jacobian(theta):
    """J(theta) = I + (1 - cos t)/t^2 [theta]x + (t - sin t)/t^3 [theta]x^2, t = |theta|; (..., 3, 3)."""
    theta = np.asarray(theta, dtype=float)
    t2 = np.sum(theta * theta, axis=-1)[..., None, None]
    t = np.sqrt(t2)
    small = t2 < 1e-8
    safe = np.where(small, 1.0, t)
    a = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    b = np.where(small, 1.0 / 6.0 - t2 / 120.0, (safe - np.sin(safe)) / safe**3)
    K = _hat(theta)
    return np.eye(3) + a * K + b * (K @ K)


@dataclasses.dataclass(frozen=True)
class TumblingScenario(SensorReadings):
    """A body tumbling about all three axes (see the module docstring).

    duration : simulated time after t0 [s], truncated to whole ticks
    rate     : tick rate [Hz] of the motion intervals and of the master odometer
    spin     : amplitude of each angular-rate component [rad/s]
    speed    : mean forward speed [m/s]
    seed     : root of the noise sub-streams; t0 : start time [s]
    """

    duration: float = 30.0
    rate: float = 50.0
    spin: float = 1.5
    speed: float = 0.3
    seed: int = 0
    t0: float = 0.0

    def __post_init__(self):
        for name in ("duration", "rate"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        object.__setattr__(self, "spin", _finite("spin", self.spin))
        object.__setattr__(self, "speed", _finite("speed", self.speed))
        object.__setattr__(self, "t0", _finite("t0", self.t0))
        if not isinstance(self.seed, numbers.Integral) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.n_intervals < 1:
            raise ValueError(f"duration must cover at least one tick (1/rate = {1 / self.rate:g} s)")

    # ---- timing, shared with DiffDriveScenario (same tick rules, same noise streams) ----

    @property
    def encoder_rate(self) -> float:
        """The tick rate, under the name DiffDriveScenario's timing methods use."""
        return self.rate

    @property
    def n_intervals(self) -> int:
        return int(math.floor(self.duration * self.rate + 1e-9))

    @property
    def dt(self) -> float:
        return 1.0 / self.rate

    @property
    def t_end(self) -> float:
        return self._tick_times[-1]

    @functools.cached_property
    def _tick_times(self) -> np.ndarray:
        return self.t0 + np.arange(self.n_intervals + 1) / self.rate

    interval_index = DiffDriveScenario.interval_index
    reading_times = DiffDriveScenario.reading_times
    _noise = DiffDriveScenario._noise

    # ---- motion ---------------------------------------------------------------

    def commanded_twist(self, t):
        """The smooth twist (v_O, w_O), each (..., 3), at time(s) t."""
        tau = np.asarray(t, dtype=float) - self.t0
        two_pi = 2.0 * np.pi
        w = self.spin * np.stack(
            [np.sin(two_pi * tau / 7.0), np.sin(two_pi * tau / 11.0 + 1.0), np.cos(two_pi * tau / 13.0)], axis=-1
        )
        v = self.speed * np.stack(
            [
                1.0 + 0.3 * np.sin(two_pi * tau / 5.0),
                0.3 * np.cos(two_pi * tau / 9.0),
                0.2 * np.sin(two_pi * tau / 6.0),
            ],
            axis=-1,
        )
        return v, w

    @functools.cached_property
    def _interval_twists(self):
        """(v, w), each (K, 3): the constant twist of intervals 1..K."""
        return self.commanded_twist(self._tick_times[1:] - 0.5 * self.dt)

    @staticmethod
    def _step(p, q, v, w, s):
        """Pose reached from (p, q) by the constant body twist (v, w) in time s (broadcasts)."""
        s = np.asarray(s, dtype=float)[..., None]
        travel = np.einsum("...ij,...j->...i", _left_jacobian(w * s), v * s)
        p_next = p + np.einsum("...ij,...j->...i", quat_to_rot(q), travel)
        q_next = quat_mul(q, quat_exp(w * s))
        return p_next, q_next / np.linalg.norm(q_next, axis=-1, keepdims=True)

    @functools.cached_property
    def _tick_poses(self):
        """(K+1, 3) positions and (K+1, 4) orientations at the ticks."""
        v, w = self._interval_twists
        p, q = [np.zeros(3)], [np.array([1.0, 0.0, 0.0, 0.0])]
        for k in range(self.n_intervals):
            pk, qk = self._step(p[-1], q[-1], v[k], w[k], self.dt)
            p.append(pk)
            q.append(qk)
        return np.array(p), np.array(q)

    def pose_at(self, t) -> np.ndarray:
        """Exact true pose(s) (N, 7) at time(s) t in [t0, t_end]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = self.interval_index(t)
        p0, q0 = self._tick_poses[0][k - 1], self._tick_poses[1][k - 1]
        v, w = self._interval_twists[0][k - 1], self._interval_twists[1][k - 1]
        p, q = self._step(p0, q0, v, w, t - self._tick_times[k - 1])
        return np.concatenate([p, _canonical(q)], axis=-1)

    def body_twist_at(self, t):
        """True robot-frame twist (v_O, w_O), each (N, 3), of the interval containing t."""
        k = self.interval_index(np.atleast_1d(np.asarray(t, dtype=float)))
        return self._interval_twists[0][k - 1], self._interval_twists[1][k - 1]

    def ground_truth(self) -> GroundTruth:
        """True poses at all ticks t_0..t_K (t0 included). Unpacks as (t, poses)."""
        return GroundTruth(self._tick_times.copy(), self.pose_at(self._tick_times))

    def default_feature_positions(self) -> np.ndarray:
        """(6, 3) points around the start, 1.5 m away along each axis."""
        return 1.5 * np.vstack([np.eye(3), -np.eye(3)])

    # ---- the master -----------------------------------------------------------

    def odometer(
        self,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        std_v=0.02,
        std_w=0.01,
        name: str = "odometer",
    ) -> Readings:
        """GENERIC_ODOMETER at every tick t_1..t_K: z = [v_S, w_S] (6,) of the interval ending
        there, plus noise. cov = diag(std_v^2 I_3, std_w^2 I_3)."""
        _vector("displacement", displacement, 3)
        _unit_quat("misalignment", misalignment)
        std_v, std_w = _non_negative("std_v", std_v), _non_negative("std_w", std_w)
        name = _sensor_name(name)
        t = self._tick_times[1:].copy()
        v_s, w_s = self._sensor_twist(t, displacement, misalignment)
        stds = np.array([std_v] * 3 + [std_w] * 3)
        truth = np.concatenate([v_s, w_s], axis=-1)
        z = truth + stds * self._noise(name, truth.shape)
        return Readings(t, z, np.diag(stds**2), None, name)
