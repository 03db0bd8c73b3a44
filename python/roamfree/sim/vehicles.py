"""Simulated wheeled vehicles: the readings a differential-drive robot, an Ackermann car, a
skid-steer robot and a mecanum / three-wheel omni base make of their motion.

Each vehicle's readings are the *inverse* kinematics of the twist it holds over each tick
interval, with its true parameters (fields of the scenario), and the truth moves with that
twist, so noise-free readings and truth agree exactly: the estimator's forward model, applied
to them, reproduces the truth.

* :class:`DiffDriveScenario`, ``DIFF_DRIVE_KINEMATIC``, wheel radius r, baseline L::

      v   = r/2 (w_r + w_l)          w_r = (v + w_z L/2) / r
      w_z = r/L (w_r - w_l)          w_l = (v - w_z L/2) / r

  It drives the Gerono eight (:class:`roamfree.sim.trajectories.GeronoEight`): over interval
  ``(t_{k-1}, t_k]`` the wheel speeds are constant, the inverse kinematics of the commanded
  twist at the interval midpoint; the truth integrates the twist those speeds give back by
  forward kinematics (a circular arc per interval). It deviates slightly (sub-millimetre at
  default settings) from the reference path, but it is exactly consistent with the encoders.
* :class:`AckermannScenario`, ``ACKERMANN_KINEMATIC``: the rear-axle centre drives at speed v
  with front-wheel angle delta, ``omega = v tan(delta) / wheelbase``; it reads
  ``z = [v / kv, (delta - delta0) / ks]`` (speed, steering).
* :class:`SkidSteerScenario`, ``SKID_STEER_KINEMATIC``: ``z = [w_l, w_r]`` with
  ``w_{r,l} = (v / slip +- omega B / 2) / r``.
* :class:`OmniScenario`, ``OMNIDIRECTIONAL_KINEMATIC``: ``layout='mecanum'`` reads
  ``[w_fl, w_fr, w_rl, w_rr]`` with ``w = (v_x -+ v_y -+ g omega) / r`` (g = lx + ly, see the core
  docs for the signs), ``layout='omni3'`` reads three wheels at 90, 210, 330 degrees a distance
  ``g = R`` out, each the rim speed of its contact point along its tangential drive direction.

Noise (:meth:`roamfree.sim.Scenario.noise`): zero-mean Gaussian per component. Defaults: 0.05
rad/s per wheel, steering 0.003 rad and speed 0.05 m/s (Ackermann). Each :class:`Readings`
carries the diagonal covariance of its noise.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import ClassVar

import numpy as np

from . import checks
from .maths import advance_planar, integrate_planar, planar_to_pose
from .readings import GroundTruth, Readings
from .scenario import Scenario
from .trajectories import GeronoEight, PlanarTwistScenario


@dataclasses.dataclass(frozen=True)
class DiffDriveScenario(Scenario):
    """A differential-drive robot repeatedly driving a lemniscate of Gerono.

    duration     : simulated time after t0 [s]; truncated to whole encoder ticks
    r, L         : true wheel radius and baseline [m]
    encoder_rate : encoder tick rate [Hz]
    seed         : non-negative int, root of all noise sub-streams
    t0           : start time [s]; the pose at t0 is [0, 0, 0, 1, 0, 0, 0]
    period       : time for one full eight [s]
    lobe_length  : a, extent of one lobe along the eight's long axis [m]
    lobe_width   : b, extent of one lobe across the long axis [m]

    The scenario is immutable; all derived data is computed lazily and cached.
    """

    duration: float = 60.0
    r: float = 0.159
    L: float = 0.545
    encoder_rate: float = 50.0
    seed: int = 0
    t0: float = 0.0
    period: float = 30.0
    lobe_length: float = 2.5
    lobe_width: float = 2.0

    positive_fields: ClassVar[tuple[str, ...]] = (
        "duration",
        "r",
        "L",
        "encoder_rate",
        "period",
        "lobe_length",
        "lobe_width",
    )
    tick_rate_name: ClassVar[str] = "encoder_rate"

    # ---- the path -------------------------------------------------------------------

    @functools.cached_property
    def path(self) -> GeronoEight:
        """The reference eight (subclasses place it elsewhere)."""
        return GeronoEight(self.period, self.lobe_length, self.lobe_width, t0=self.t0)

    @property
    def heading_offset(self) -> float:
        """psi0 = atan2(b, a): the world path is the Gerono curve rotated by -psi0."""
        return math.atan2(self.lobe_width, self.lobe_length)

    def reference_path(self, t) -> np.ndarray:
        """Ideal (commanded) planar path position(s) [x, y] at time(s) t."""
        return self.path.position(t)

    def commanded_twist(self, t):
        """Commanded forward speed v [m/s] and yaw rate w_z [rad/s] at time(s) t."""
        return self.path.commanded_twist(t)

    # ---- true motion ----------------------------------------------------------------

    @functools.cached_property
    def _wheel_speeds(self) -> np.ndarray:
        """(K, 2) true [w_left, w_right] of intervals 1..K."""
        mid = self.t0 + (np.arange(1, self.n_intervals + 1) - 0.5) / self.encoder_rate
        v, w = self.commanded_twist(mid)
        w_right = (v + 0.5 * self.L * w) / self.r
        w_left = (v - 0.5 * self.L * w) / self.r
        return np.stack([w_left, w_right], axis=-1)

    @functools.cached_property
    def _interval_twist(self) -> np.ndarray:
        """(K, 3) [v, 0, w] of intervals 1..K, by forward kinematics of the wheel speeds, so the
        integrated truth is consistent with the encoders by construction."""
        wl, wr = self._wheel_speeds.T
        v, w = 0.5 * self.r * (wr + wl), self.r / self.L * (wr - wl)
        return np.stack([v, np.zeros_like(v), w], axis=-1)

    @functools.cached_property
    def _tick_states(self) -> np.ndarray:
        """(K+1, 3) planar states [x, y, unwrapped heading] at the ticks."""
        return integrate_planar(self._interval_twist, self.dt, self.path.start_state)

    def true_wheel_speeds(self) -> Readings:
        """Noise-free encoder readings: true wheel speeds of intervals 1..K."""
        return Readings(self.tick_times[1:].copy(), self._wheel_speeds.copy(), np.zeros((2, 2)), None, "encoders")

    def pose_at(self, t) -> np.ndarray:
        """Exact true pose(s) [x, y, z, qw, qx, qy, qz] at time(s) t in [t0, t_end]."""
        t = np.asarray(t, dtype=float)
        k = self.interval_index(t)
        tau = t - self.tick_times[k - 1]
        return planar_to_pose(advance_planar(self._tick_states[k - 1], self._interval_twist[k - 1], tau))

    def twist_at(self, t):
        """True body twist (v [m/s], w_z [rad/s]) of the interval containing t."""
        twist = self._interval_twist[self.interval_index(t) - 1]
        return twist[..., 0], twist[..., 2]

    def body_twist_at(self, t):
        """True robot-frame twist of the interval containing t, as 3-vectors:
        v_O = [v, 0, 0] (m/s), w_O = [0, 0, w_z] (rad/s), each of shape (..., 3)."""
        v, w = self.twist_at(t)
        v, w = np.asarray(v, dtype=float), np.asarray(w, dtype=float)
        zeros = np.zeros_like(v)
        return np.stack([v, zeros, zeros], axis=-1), np.stack([zeros, zeros, w], axis=-1)

    def ground_truth(self) -> GroundTruth:
        """True poses at all encoder ticks t_0..t_K (t0 included)."""
        return GroundTruth(self.tick_times.copy(), planar_to_pose(self._tick_states))

    # ---- readings -------------------------------------------------------------------

    def encoders(self, std=0.05, name: str = "encoders") -> Readings:
        """Wheel encoders: z_k = [w_left, w_right] of interval (t_{k-1}, t_k] + noise.

        Times t_1..t_K; cov = std^2 I_2 [rad^2/s^2].
        """
        std = checks.non_negative("std", std)
        return self.tick_readings(checks.sensor_name(name), self._wheel_speeds, std)

    def default_feature_positions(self) -> np.ndarray:
        """(8, 3) world-fixed markers around the eight, on the ground (z = 0).

        In the eight's own frame: both lobe centres, a point beyond each lobe
        tip, and a point beside each lobe on either side; then rotated to W
        like the path.
        """
        a, b = self.lobe_length, self.lobe_width
        margin = 0.7
        local = np.array(
            [
                [a / 2, 0.0],
                [-a / 2, 0.0],
                [a + margin, 0.0],
                [-a - margin, 0.0],
                [a / 2, b / 2 + margin],
                [a / 2, -b / 2 - margin],
                [-a / 2, b / 2 + margin],
                [-a / 2, -b / 2 - margin],
            ]
        )
        c, s = math.cos(-self.heading_offset), math.sin(-self.heading_offset)
        xy = local @ np.array([[c, s], [-s, c]])  # rows rotated by Rz(-psi0)
        return np.column_stack([xy, np.zeros(len(xy))])


def _cosine_ramp(t, ramp):
    """0 at t = 0 rising smoothly to 1 at t = ramp (a start from rest), 1 after."""
    s = np.clip(np.asarray(t, dtype=float) / ramp, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * s))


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
        std = [checks.non_negative("std_speed", std_speed), checks.non_negative("std_steer", std_steer)]
        return self.tick_readings(name, self.true_readings(), std)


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
        std = checks.non_negative("std", std)
        return self.tick_readings(name, self.true_wheel_speeds(), [std, std])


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
            checks.positive(name, getattr(self, name))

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
        std = checks.non_negative("std", std)
        truth = self.true_wheel_speeds()
        return self.tick_readings(name, truth, [std] * truth.shape[1])
