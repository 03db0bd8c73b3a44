"""Simulated kinematic vehicles: any planar body twist integrated exactly, and the readings an
Ackermann car, a skid-steer robot and a mecanum / three-wheel omni base make of it.

Part of :mod:`roamfree.sim` (import it from there); numpy only, conventions as in
:mod:`roamfree.sim`: world W z up, robot O x forward / y left / z up, poses
``[x, y, z, qw, qx, qy, qz]`` with (w, x, y, z) quaternions, SI units, radians.

Truth
=====
:class:`PlanarTwistScenario` drives a body twist ``(v_x, v_y, omega_z)(t)`` (robot frame). The
kinematic readings tick at ``t_k = t0 + k / rate``; over each interval ``(t_{k-1}, t_k]`` the
twist is held at its value at the interval midpoint and integrated exactly: the body velocity
``b = (v_x, v_y)`` turns with the heading, so from heading theta after tau seconds::

    theta(tau) = theta + w tau
    p(tau)     = p + |b| tau sinc(w tau / 2) [cos(theta + beta + w tau/2), sin(...)],  beta = atan2(v_y, v_x)

The motion is planar (z = 0, roll = pitch = 0) and starts at ``[0, 0, 0, 1, 0, 0, 0]``. Each
vehicle's readings are the *inverse* kinematics of that held twist with the vehicle's true
parameters, so noise-free readings and truth agree exactly (the estimator's forward model,
applied to them, reproduces the truth).

Vehicles (true parameters are fields of each scenario)
======================================================
* :class:`AckermannScenario`, ``ACKERMANN_KINEMATIC``: the rear-axle centre drives at speed v
  with front-wheel angle delta, ``omega = v tan(delta) / wheelbase``; it reads
  ``z = [v / kv, (delta - delta0) / ks]`` (speed, steering).
* :class:`SkidSteerScenario`, ``SKID_STEER_KINEMATIC``: ``z = [w_l, w_r]`` with
  ``w_{r,l} = (v / slip +- omega B / 2) / r``.
* :class:`OmniScenario`, ``OMNIDIRECTIONAL_KINEMATIC``: ``layout='mecanum'`` reads
  ``[w_fl, w_fr, w_rl, w_rr]`` with ``w = (v_x -+ v_y -+ g omega) / r`` (g = lx + ly, see the core
  docs for the signs), ``layout='omni3'`` reads three wheels at 90, 210, 330 degrees a distance
  ``g = R`` out, each the rim speed of its contact point along its tangential drive direction.

Noise
=====
Zero-mean Gaussian, independent per component, drawn as in :mod:`roamfree.sim` from a
sub-stream private to the sensor ``name`` (``default_rng([seed, crc32(name)])``): the same
call gives the same data, different names independent noise, ``noisy - noise_free`` is exactly
``std * N(0, 1)``. Defaults: steering 0.003 rad and speed 0.05 m/s (Ackermann), 0.05 rad/s per
wheel (skid-steer, omni), GPS 0.02 m per axis. Each :class:`Readings` carries the diagonal
covariance of its noise.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import zlib
from typing import Callable

import numpy as np

from .sim import (
    _TICK_TOL,
    GroundTruth,
    Readings,
    _arc,
    _finite,
    _non_negative,
    _planar_to_pose,
    _positive,
    _sensor_name,
    _vector,
    quat_to_rot,
)

__all__ = ["PlanarTwistScenario", "AckermannScenario", "SkidSteerScenario", "OmniScenario"]

Twist = Callable[[np.ndarray], tuple]


def _cosine_ramp(t, ramp):
    """0 at t = 0 rising smoothly to 1 at t = ramp (a start from rest), 1 after."""
    s = np.clip(np.asarray(t, dtype=float) / ramp, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * s))


@dataclasses.dataclass(frozen=True)
class PlanarTwistScenario:
    """A planar robot driven by the body twist ``twist(t) -> (v_x, v_y, omega_z)`` (arrays in,
    arrays out; m/s, rad/s), integrated exactly at constant twist over each reading interval.

    duration : simulated time after t0 [s], truncated to whole intervals
    rate     : kinematic reading rate [Hz] (the interval grid)
    seed     : non-negative int, root of the noise sub-streams
    t0       : start time [s]; the pose at t0 is [0, 0, 0, 1, 0, 0, 0]
    """

    twist: Twist | None = None
    duration: float = 30.0
    rate: float = 50.0
    seed: int = 0
    t0: float = 0.0

    def __post_init__(self):
        for name in ("duration", "rate"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        object.__setattr__(self, "t0", _finite("t0", self.t0))
        if not isinstance(self.seed, numbers.Integral) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.n_intervals < 1:
            raise ValueError(f"duration must cover at least one interval (1/rate = {1 / self.rate:g} s)")

    # ---- the twist (vehicles override) ----------------------------------------------------

    def body_twist(self, t):
        """(v_x, v_y, omega_z) at time(s) t, before holding it per interval."""
        if self.twist is None:
            raise ValueError("PlanarTwistScenario needs twist=callable(t) -> (v_x, v_y, omega_z)")
        vx, vy, w = self.twist(np.asarray(t, dtype=float))
        shape = np.shape(t)
        return tuple(np.broadcast_to(np.asarray(c, dtype=float), shape).copy() for c in (vx, vy, w))

    # ---- timing -------------------------------------------------------------------------

    @property
    def n_intervals(self) -> int:
        return int(math.floor(self.duration * self.rate + _TICK_TOL))

    @property
    def dt(self) -> float:
        return 1.0 / self.rate

    @functools.cached_property
    def tick_times(self) -> np.ndarray:
        """t_0 .. t_K (t0 + k / rate, no running sum)."""
        return self.t0 + np.arange(self.n_intervals + 1) / self.rate

    @property
    def t_end(self) -> float:
        return float(self.tick_times[-1])

    def interval_index(self, t) -> np.ndarray:
        """k >= 1 of the interval (t_{k-1}, t_k] holding t (t0 -> 1; within 1e-9 tick of t_k -> k)."""
        t = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(t)):
            raise ValueError("t must be finite")
        ticks = (t - self.t0) * self.rate
        tol = _TICK_TOL * np.maximum(1.0, np.abs(ticks))
        if np.any(ticks < -tol) or np.any(ticks > self.n_intervals + tol):
            raise ValueError(f"t must lie in [t0, t_end] = [{self.t0}, {self.t_end}]")
        nearest = np.round(ticks)
        k = np.where(np.abs(ticks - nearest) <= tol, nearest, np.ceil(ticks))
        return np.clip(k, 1, self.n_intervals).astype(int)

    # ---- truth --------------------------------------------------------------------------

    @functools.cached_property
    def interval_twist(self) -> np.ndarray:
        """(K, 3) [v_x, v_y, omega_z] held over intervals 1..K (the twist at their midpoints)."""
        mid = self.t0 + (np.arange(1, self.n_intervals + 1) - 0.5) / self.rate
        return np.stack(self.body_twist(mid), axis=-1)

    @staticmethod
    def _advance(state, twist, tau):
        """Planar states (..., 3) after holding twists (..., 3) for tau."""
        vx, vy, w = np.moveaxis(np.asarray(twist), -1, 0)
        dx, dy = _arc(np.hypot(vx, vy), w, state[..., 2] + np.arctan2(vy, vx), tau)
        return np.stack([state[..., 0] + dx, state[..., 1] + dy, state[..., 2] + w * tau], axis=-1)

    @functools.cached_property
    def _tick_states(self) -> np.ndarray:
        states = np.zeros((self.n_intervals + 1, 3))
        for k in range(1, self.n_intervals + 1):
            states[k] = self._advance(states[k - 1], self.interval_twist[k - 1], self.dt)
        return states

    def pose_at(self, t) -> np.ndarray:
        """Exact true pose(s) [x, y, z, qw, qx, qy, qz] at time(s) t in [t0, t_end]."""
        t = np.asarray(t, dtype=float)
        k = self.interval_index(t)
        tau = t - self.tick_times[k - 1]
        return _planar_to_pose(self._advance(self._tick_states[k - 1], self.interval_twist[k - 1], tau))

    def twist_at(self, t) -> np.ndarray:
        """True held twist(s) [v_x, v_y, omega_z] of the interval holding t."""
        return self.interval_twist[self.interval_index(t) - 1]

    def ground_truth(self) -> GroundTruth:
        """True poses at t_0 .. t_K."""
        return GroundTruth(self.tick_times.copy(), _planar_to_pose(self._tick_states))

    # ---- readings -----------------------------------------------------------------------

    def _noise(self, name: str, shape) -> np.ndarray:
        rng = np.random.default_rng([self.seed, zlib.crc32(name.encode("utf-8"))])
        return rng.standard_normal(shape)

    def _noisy(self, name, truth, std) -> Readings:
        """Readings at t_1..t_K: truth (K, d) + std (d,) * N(0, 1), cov diag(std^2)."""
        name = _sensor_name(name)
        std = np.asarray(std, dtype=float)
        z = truth + std * self._noise(name, truth.shape)
        return Readings(self.tick_times[1:].copy(), z, np.diag(std**2), None, name)

    def gps(self, rate=5.0, displacement=(0.3, 0.0, 0.0), std=0.02, name: str = "gps") -> Readings:
        """Antenna world position p + R(q) S + noise at t0 + j / rate, j >= 1; rate must divide
        the reading rate (so fixes fall on pose times). cov = std^2 I_3 [m^2]."""
        S = _vector("displacement", displacement, 3)
        std = _non_negative("std", std)
        rate = _positive("rate", rate)
        step = self.rate / rate
        if abs(step - round(step)) > _TICK_TOL * max(1.0, step) or round(step) < 1:
            raise ValueError(f"rate must divide the reading rate ({self.rate:g} Hz), got {rate!r}")
        t = self.tick_times[int(round(step)) :: int(round(step))].copy()
        poses = self.pose_at(t)
        truth = poses[:, :3] + quat_to_rot(poses[:, 3:]) @ S
        z = truth + std * self._noise(_sensor_name(name), truth.shape)
        return Readings(t, z, std**2 * np.eye(3), None, name)


def _sum_of_sines(t, terms):
    """sum_i a_i sin(2 pi t / T_i + phase_i) for terms (a_i, T_i, phase_i)."""
    t = np.asarray(t, dtype=float)
    return sum(a * np.sin(2.0 * np.pi * t / period + phase) for a, period, phase in terms)


@dataclasses.dataclass(frozen=True)
class AckermannScenario(PlanarTwistScenario):
    """A car starting from rest (cosine ramp over ``ramp`` s) to a varying cruise speed around
    ``speed`` m/s, steering in a two-tone slalom of up to about ``steer_amplitude`` rad.

    ``stop = (t_stop, hold)``: brake to rest over ``ramp`` s ending at ``t_stop`` (after t0), stand
    still for ``hold`` s while the steering keeps moving, then drive off again over ``ramp`` s.

    True parameters: speed gain ``kv``, steering gain ``ks``, offset ``delta0`` (rad),
    ``wheelbase`` (m), as in ``ACKERMANN_KINEMATIC``.
    """

    rate: float = 20.0
    kv: float = 1.04
    ks: float = 0.92
    delta0: float = 0.015
    wheelbase: float = 2.6
    speed: float = 3.0
    steer_amplitude: float = 0.4
    ramp: float = 3.0
    stop: tuple[float, float] | None = None

    def _speed_factor(self, t):
        """0..1 multiplier of the cruise speed: the start from rest and the optional stop."""
        factor = _cosine_ramp(t, self.ramp)
        if self.stop is not None:
            t_stop, hold = self.stop
            braking = 1.0 - _cosine_ramp(t - (t_stop - self.ramp), self.ramp)
            driving_off = _cosine_ramp(t - (t_stop + hold), self.ramp)
            factor = factor * np.where(t < t_stop + hold, braking, driving_off)
        return factor

    def wheel_angle(self, t):
        """True front-wheel angle delta (rad) at time(s) t after t0."""
        a = self.steer_amplitude
        return _sum_of_sines(t, [(0.7 * a, 11.0, 0.0), (0.3 * a, 4.3, 1.0)])

    def body_twist(self, t):
        t = np.asarray(t, dtype=float) - self.t0
        v = self._speed_factor(t) * (self.speed + _sum_of_sines(t, [(0.4 * self.speed, 17.0, 0.5)]))
        return v, np.zeros_like(v), v * np.tan(self.wheel_angle(t)) / self.wheelbase

    def true_readings(self) -> np.ndarray:
        """(K, 2) noise-free [speed, steer] of intervals 1..K: the held speed read through kv and
        the wheel angle at the interval midpoint (the one the held twist was made with) through
        ks and delta0. At rest the steering still reads the wheels' angle."""
        v = self.interval_twist[:, 0]
        mid = (np.arange(1, self.n_intervals + 1) - 0.5) / self.rate
        delta = self.wheel_angle(mid)
        return np.stack([v / self.kv, (delta - self.delta0) / self.ks], axis=-1)

    def readings(self, std_speed=0.05, std_steer=0.003, name: str = "ackermann") -> Readings:
        """z_k = [speed, steer] of interval (t_{k-1}, t_k] + noise at t_1..t_K."""
        std = [_non_negative("std_speed", std_speed), _non_negative("std_steer", std_steer)]
        return self._noisy(name, self.true_readings(), std)


@dataclasses.dataclass(frozen=True)
class SkidSteerScenario(PlanarTwistScenario):
    """A tracked / skid-steer robot: forward speed around ``speed`` m/s, turning both ways (up to
    about ``turn_amplitude`` rad/s), starting from rest.

    True parameters: wheel radius ``r``, effective baseline ``B`` (m), slip factor ``slip``.
    """

    rate: float = 20.0
    r: float = 0.12
    B: float = 0.82
    slip: float = 0.93
    speed: float = 0.8
    turn_amplitude: float = 0.8
    ramp: float = 2.0

    def body_twist(self, t):
        t = np.asarray(t, dtype=float) - self.t0
        ramp = _cosine_ramp(t, self.ramp)
        v = ramp * (self.speed + _sum_of_sines(t, [(0.3 * self.speed, 13.0, 0.0)]))
        a = self.turn_amplitude
        w = ramp * _sum_of_sines(t, [(0.75 * a, 9.0, 0.3), (0.25 * a, 3.7, 0.0)])
        return v, np.zeros_like(v), w

    def true_wheel_speeds(self) -> np.ndarray:
        """(K, 2) [w_left, w_right] of intervals 1..K."""
        v, _, w = self.interval_twist.T
        rolling = v / self.slip
        return np.stack([(rolling - 0.5 * self.B * w) / self.r, (rolling + 0.5 * self.B * w) / self.r], axis=-1)

    def encoders(self, std=0.05, name: str = "encoders") -> Readings:
        """z_k = [w_left, w_right] (rad/s) + noise; cov std^2 I_2."""
        std = _non_negative("std", std)
        return self._noisy(name, self.true_wheel_speeds(), [std, std])


@dataclasses.dataclass(frozen=True)
class OmniScenario(PlanarTwistScenario):
    """A holonomic base moving forwards, sideways and turning independently (three unrelated
    sinusoid mixes), starting from rest.

    layout   : 'mecanum' (4 wheels) or 'omni3' (3 wheels at 90, 210, 330 degrees)
    r        : true wheel radius (m)
    geometry : true lx + ly (mecanum) or base radius R (omni3), m
    """

    rate: float = 20.0
    layout: str = "mecanum"
    r: float = 0.05
    geometry: float = 0.45
    speed: float = 0.5
    turn_amplitude: float = 0.6
    ramp: float = 2.0

    def __post_init__(self):
        super().__post_init__()
        if self.layout not in ("mecanum", "omni3"):
            raise ValueError(f"layout must be 'mecanum' or 'omni3', got {self.layout!r}")
        for name in ("r", "geometry"):
            _positive(name, getattr(self, name))

    def body_twist(self, t):
        t = np.asarray(t, dtype=float) - self.t0
        ramp = _cosine_ramp(t, self.ramp)
        s, a = self.speed, self.turn_amplitude
        vx = ramp * _sum_of_sines(t, [(s, 14.0, 0.2), (0.3 * s, 5.1, 0.0)])
        vy = ramp * _sum_of_sines(t, [(0.8 * s, 9.3, 1.1), (0.2 * s, 3.3, 0.4)])
        w = ramp * _sum_of_sines(t, [(0.7 * a, 7.7, 2.0), (0.3 * a, 2.9, 0.0)])
        return vx, vy, w

    def true_wheel_speeds(self) -> np.ndarray:
        """(K, n) wheel speeds of intervals 1..K: [fl, fr, rl, rr] or the three omni wheels."""
        vx, vy, w = self.interval_twist.T
        g, r = self.geometry, self.r
        if self.layout == "mecanum":
            return np.stack([vx - vy - g * w, vx + vy + g * w, vx + vy - g * w, vx - vy + g * w], axis=-1) / r
        # rim speed of each wheel's contact point p_i = R (cos th, sin th), v + w x p_i, along its
        # drive direction (-sin th, cos th)
        wheels = []
        for th in np.radians([90.0, 210.0, 330.0]):
            rim_x, rim_y = vx - w * g * np.sin(th), vy + w * g * np.cos(th)
            wheels.append(-np.sin(th) * rim_x + np.cos(th) * rim_y)
        return np.stack(wheels, axis=-1) / r

    def encoders(self, std=0.05, name: str = "encoders") -> Readings:
        """z_k = wheel speeds (rad/s) + noise; cov std^2 I_n."""
        std = _non_negative("std", std)
        truth = self.true_wheel_speeds()
        return self._noisy(name, truth, [std] * truth.shape[1])
