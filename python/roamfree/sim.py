"""Deterministic simulator of a differential-drive robot driving a planar eight.

The module depends only on numpy and the standard library, so it can be used
(and tested) without the compiled roamfree core.

Conventions
===========
* World frame W: ENU-like, z up (REP 103). Robot frame O (base_link):
  x forward, y left, z up. SI units, angles in radians.
* Pose = ``[x, y, z, qw, qx, qy, qz]``. Quaternions are Hamilton, ordered
  (w, x, y, z); the pose quaternion q rotates vectors from O to W:
  ``p_W = R(q) p_O + t``. Returned quaternions are canonicalised to qw >= 0.
* A sensor S is mounted at displacement ``S`` (position of S's origin in O)
  with misalignment quaternion ``q_OS`` (rotation taking S-frame vectors to
  O-frame vectors). Sensor world position ``p_S = p + R(q) S``, sensor world
  orientation ``q_WS = q (x) q_OS``.
* Differential drive, wheel radius r, baseline L (distance between wheels)::

      v   = r/2 (w_r + w_l)          w_r = (v + w_z L/2) / r
      w_z = r/L (w_r - w_l)          w_l = (v - w_z L/2) / r

  An encoder reading is ``z = [w_left, w_right]`` in rad/s.

Reference path (what the robot is *asked* to do)
================================================
A lemniscate of Gerono with lobe length ``a`` and lobe width ``b``::

    G(phi) = (a sin(phi), b sin(phi) cos(phi)),   phi = 2 pi (t - t0) / period

It passes through its crossing point at phi = 0, pi, 2pi, ... The right lobe
(x_G > 0) is driven clockwise, the left lobe counter-clockwise. At phi = 0 its
tangent points at psi0 = atan2(b, a), so the world path is G rotated about z by
-psi0: ``P(t) = Rz(-psi0) G(phi(t))``. The robot therefore starts exactly at
pose [0, 0, 0, 1, 0, 0, 0] heading +x. The commanded body velocities follow
from the curve (rotation does not change them)::

    v(t)   = phi_dot |G'|
    w_z(t) = phi_dot (x' y'' - y' x'') / |G'|^2,    phi_dot = 2 pi / period

|G'| never vanishes, so v > 0 everywhere.

Ground truth (what the robot *does*)
====================================
Encoder ticks are at ``t_k = t0 + k / encoder_rate``, k = 0..K. Over interval k,
``(t_{k-1}, t_k]``, the wheel speeds are constant: they are computed by inverse
kinematics (true r, L) from v, w_z evaluated at the interval midpoint. The body
twist (v_k, w_k) recovered from those wheel speeds by forward kinematics is
then integrated exactly: the robot moves on a circular arc (a straight line if
w_k = 0). For elapsed time tau inside the interval, with heading theta at the
interval start::

    theta(tau) = theta + w_k tau
    p(tau)     = p + v_k tau sinc(w_k tau / 2) [cos(theta + w_k tau/2),
                                                sin(theta + w_k tau/2)]

(sinc(x) = sin(x)/x, which is well defined at w_k = 0). The true trajectory
therefore deviates slightly (sub-millimetre at default settings) from the
reference path, but it is exactly consistent with the true wheel speeds.
All motion is planar: z = 0, roll = pitch = 0.

Readings and noise
==================
Every reading method returns a :class:`Readings` (times, measurements,
covariance to give the estimator). Noise is zero-mean Gaussian with the given
standard deviation, drawn from a sub-stream ``default_rng([seed, crc32(name)])``
private to the sensor ``name``; asking for one sensor never changes another
sensor's noise, two sensors with different names get independent noise, and
calling a method twice gives identical data. The standard normal draws do not
depend on the std, so ``noisy - noise_free`` is exactly ``std * N(0, 1)``.

* encoders (default sigma 0.05 rad/s per wheel): at t_k, k >= 1, the true wheel
  speeds of interval (t_{k-1}, t_k] plus noise.
* gps, ABSOLUTE_POSITION (default 1 Hz, S = [0.3, 0, 0], sigma 0.02 m): antenna
  world position ``p + R(q) S`` plus noise. The rate must divide the encoder
  rate, so reading times coincide exactly with encoder ticks.
* odometer, GENERIC_ODOMETER (default 10 Hz, sigma 0.02 m/s and 0.01 rad/s):
  ``z = [v_S, w_S]`` with ``w_S = R_OS^T w_O`` and
  ``v_S = R_OS^T (v_O + w_O x S)``, where v_O = [v_k, 0, 0], w_O = [0, 0, w_k]
  is the twist of the encoder interval containing the reading time (a reading
  exactly at t_k uses interval (t_{k-1}, t_k]).
* features, FIXED_FEATURE_POSITION (default 10 Hz, 4 m range, sigma 0.01 m):
  for each world feature F within ``max_range`` of the sensor,
  ``z = R_WS^T (F - p_S)``, with per-reading feature ids (row index into the
  feature array).

Reading times of the rate-based sensors are ``t0 + j / rate``, j >= 1, up to the
last encoder tick; when the rate divides the encoder rate they are bitwise
equal to encoder tick times.

The other logical sensors (absolute pose, orientation and velocity, linear
velocity, gyroscope, accelerometer, magnetometer, feature pose, range-bearing)
come from :class:`roamfree.sim_sensors.SensorReadings`, whose docstrings give
their models, noise and timing; :mod:`roamfree.sim_tumbling` has a body turning
in 3-D for the sensors a planar robot cannot calibrate.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import zlib
from typing import NamedTuple

import numpy as np

__all__ = [
    "DiffDriveScenario",
    "GroundTruth",
    "Readings",
    "quat_mul",
    "quat_conj",
    "quat_to_rot",
    "rot_to_quat",
    "yaw_to_quat",
    "quat_exp",
    "SensorReadings",
    "STANDARD_GRAVITY",
    "DEFAULT_MAGNETIC_FIELD",
]

from ._sim_common import (  # noqa: F401  (re-exported: sim.quat_mul, sim.Readings, ...)
    _QUAT_NORM_TOL,
    _TICK_TOL,
    Readings,
    _finite,
    _non_negative,
    _points,
    _positive,
    _sensor_name,
    _unit_quat,
    _vector,
    _wrap_angle,
    quat_conj,
    quat_mul,
    quat_to_rot,
    rot_to_quat,
    yaw_to_quat,
)
from .sim_sensors import DEFAULT_MAGNETIC_FIELD, STANDARD_GRAVITY, SensorReadings, quat_exp  # noqa: F401


class GroundTruth(NamedTuple):
    """True poses at the encoder ticks (t0 included). Unpacks as (t, poses)."""

    t: np.ndarray  # (N,)
    poses: np.ndarray  # (N, 7) [x, y, z, qw, qx, qy, qz]


# --------------------------------------------------------------------------
# The scenario
# --------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DiffDriveScenario(SensorReadings):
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

    def __post_init__(self):
        for name in ("duration", "r", "L", "encoder_rate", "period", "lobe_length", "lobe_width"):
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        object.__setattr__(self, "t0", _finite("t0", self.t0))
        seed = self.seed
        if not isinstance(seed, numbers.Integral) or isinstance(seed, bool) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        object.__setattr__(self, "seed", int(seed))
        if self.n_intervals < 1:
            raise ValueError(
                f"duration must cover at least one encoder period "
                f"(1/encoder_rate = {1 / self.encoder_rate:g} s), got {self.duration!r}"
            )

    # ---- timing ---------------------------------------------------------

    @property
    def n_intervals(self) -> int:
        """Number K of encoder intervals (= number of encoder readings)."""
        # The small tolerance keeps e.g. 60 s * 50 Hz at 3000 despite rounding.
        return int(math.floor(self.duration * self.encoder_rate + _TICK_TOL))

    @property
    def dt(self) -> float:
        """Encoder period [s]."""
        return 1.0 / self.encoder_rate

    @property
    def t_end(self) -> float:
        """Time of the last encoder tick."""
        return self._tick_times[-1]

    @property
    def heading_offset(self) -> float:
        """psi0 = atan2(b, a): the world path is the Gerono curve rotated by -psi0."""
        return math.atan2(self.lobe_width, self.lobe_length)

    @functools.cached_property
    def _tick_times(self) -> np.ndarray:
        # t0 + k / rate (not a running sum) so tick times carry no accumulated error.
        k = np.arange(self.n_intervals + 1)
        return self.t0 + k / self.encoder_rate

    # ---- reference path -------------------------------------------------

    def _curve(self, t):
        """Phase rate, and G, G', G'' (derivatives w.r.t. phi) at times t."""
        a, b = self.lobe_length, self.lobe_width
        phi_dot = 2.0 * np.pi / self.period
        phi = phi_dot * (np.asarray(t, dtype=float) - self.t0)
        s, c = np.sin(phi), np.cos(phi)
        s2, c2 = np.sin(2 * phi), np.cos(2 * phi)
        g = (a * s, 0.5 * b * s2)
        dg = (a * c, b * c2)
        ddg = (-a * s, -2.0 * b * s2)
        return phi_dot, g, dg, ddg

    def reference_path(self, t) -> np.ndarray:
        """Ideal (commanded) planar path position(s) [x, y] at time(s) t."""
        _, (gx, gy), _, _ = self._curve(t)
        c, s = math.cos(-self.heading_offset), math.sin(-self.heading_offset)
        return np.stack([c * gx - s * gy, s * gx + c * gy], axis=-1)

    def commanded_twist(self, t):
        """Commanded forward speed v [m/s] and yaw rate w_z [rad/s] at time(s) t."""
        phi_dot, _, (dx, dy), (ddx, ddy) = self._curve(t)
        speed2 = dx * dx + dy * dy
        v = phi_dot * np.sqrt(speed2)
        w = phi_dot * (dx * ddy - dy * ddx) / speed2
        return v, w

    # ---- true motion ----------------------------------------------------

    @functools.cached_property
    def _wheel_speeds(self) -> np.ndarray:
        """(K, 2) true [w_left, w_right] of intervals 1..K."""
        mid = self.t0 + (np.arange(1, self.n_intervals + 1) - 0.5) / self.encoder_rate
        v, w = self.commanded_twist(mid)
        w_right = (v + 0.5 * self.L * w) / self.r
        w_left = (v - 0.5 * self.L * w) / self.r
        return np.stack([w_left, w_right], axis=-1)

    @functools.cached_property
    def _interval_twist(self):
        """(v_k, w_k) of intervals 1..K, by forward kinematics of the wheel speeds,
        so the integrated truth is consistent with the encoders by construction."""
        wl, wr = self._wheel_speeds.T
        return 0.5 * self.r * (wr + wl), self.r / self.L * (wr - wl)

    @functools.cached_property
    def _tick_states(self) -> np.ndarray:
        """(K+1, 3) planar states [x, y, unwrapped heading] at the ticks."""
        v, w = self._interval_twist
        dt = self.dt
        theta = np.concatenate([[0.0], np.cumsum(w * dt)])
        dx, dy = _arc(v, w, theta[:-1], dt)
        x = np.concatenate([[0.0], np.cumsum(dx)])
        y = np.concatenate([[0.0], np.cumsum(dy)])
        return np.stack([x, y, theta], axis=-1)

    def true_wheel_speeds(self) -> Readings:
        """Noise-free encoder readings: true wheel speeds of intervals 1..K."""
        return Readings(self._tick_times[1:].copy(), self._wheel_speeds.copy(), np.zeros((2, 2)), None, "encoders")

    def interval_index(self, t) -> np.ndarray:
        """Index k >= 1 of the encoder interval (t_{k-1}, t_k] containing t.

        t = t0 maps to interval 1. Times within a relative 1e-9 tick of t_k are
        treated as t_k. Raises ValueError if t is outside [t0, t_end].
        """
        t = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(t)):
            raise ValueError("t must be finite")
        ticks = (t - self.t0) * self.encoder_rate
        K = self.n_intervals
        tol = _TICK_TOL * np.maximum(1.0, np.abs(ticks))
        if np.any(ticks < -tol) or np.any(ticks > K + tol):
            raise ValueError(f"t must lie in [t0, t_end] = [{self.t0}, {self.t_end}]")
        nearest = np.round(ticks)
        k = np.where(np.abs(ticks - nearest) <= tol, nearest, np.ceil(ticks))
        return np.clip(k, 1, K).astype(int)

    def _planar_state_at(self, t):
        """Exact [x, y, unwrapped heading] and interval index at time(s) t."""
        t = np.asarray(t, dtype=float)
        k = self.interval_index(t)
        start = self._tick_states[k - 1]
        tau = t - self._tick_times[k - 1]
        v, w = self._interval_twist
        vk, wk = v[k - 1], w[k - 1]
        dx, dy = _arc(vk, wk, start[..., 2], tau)
        state = np.stack([start[..., 0] + dx, start[..., 1] + dy, start[..., 2] + wk * tau], axis=-1)
        return state, k

    def pose_at(self, t) -> np.ndarray:
        """Exact true pose(s) [x, y, z, qw, qx, qy, qz] at time(s) t in [t0, t_end]."""
        state, _ = self._planar_state_at(t)
        return _planar_to_pose(state)

    def twist_at(self, t):
        """True body twist (v [m/s], w_z [rad/s]) of the interval containing t."""
        k = self.interval_index(t)
        v, w = self._interval_twist
        return v[k - 1], w[k - 1]

    def body_twist_at(self, t):
        """True robot-frame twist of the interval containing t, as 3-vectors:
        v_O = [v, 0, 0] (m/s), w_O = [0, 0, w_z] (rad/s), each of shape (..., 3)."""
        v, w = self.twist_at(t)
        v, w = np.asarray(v, dtype=float), np.asarray(w, dtype=float)
        zeros = np.zeros_like(v)
        return np.stack([v, zeros, zeros], axis=-1), np.stack([zeros, zeros, w], axis=-1)

    def ground_truth(self) -> GroundTruth:
        """True poses at all encoder ticks t_0..t_K (t0 included)."""
        return GroundTruth(self._tick_times.copy(), _planar_to_pose(self._tick_states))

    # ---- sensors ----------------------------------------------------------

    def _noise(self, name: str, shape) -> np.ndarray:
        """Standard normal draws from the sub-stream private to sensor ``name``."""
        # crc32 is stable across runs and platforms, unlike hash().
        rng = np.random.default_rng([self.seed, zlib.crc32(name.encode("utf-8"))])
        return rng.standard_normal(shape)

    def reading_times(self, rate, require_ticks: bool = False, argname: str = "rate") -> np.ndarray:
        """Times t0 + j / rate, j >= 1, up to t_end.

        If rate divides encoder_rate the times are taken from the tick grid, so
        they are bitwise equal to encoder times; with ``require_ticks`` any
        other rate raises ValueError.
        """
        rate = _positive(argname, rate)
        ratio = self.encoder_rate / rate  # encoder ticks per reading
        step = round(ratio)
        on_grid = step >= 1 and abs(ratio - step) <= _TICK_TOL * max(1.0, ratio)
        if on_grid:
            return self._tick_times[step::step].copy()
        if require_ticks:
            raise ValueError(
                f"{argname} must divide encoder_rate ({self.encoder_rate:g} Hz) "
                f"so readings fall on encoder ticks, got {rate!r}"
            )
        n = int(math.floor(self.n_intervals * rate / self.encoder_rate + _TICK_TOL))
        return self.t0 + np.arange(1, n + 1) / rate

    def encoders(self, std=0.05, name: str = "encoders") -> Readings:
        """Wheel encoders: z_k = [w_left, w_right] of interval (t_{k-1}, t_k] + noise.

        Times t_1..t_K; cov = std^2 I_2 [rad^2/s^2].
        """
        std = _non_negative("std", std)
        name = _sensor_name(name)
        truth = self._wheel_speeds
        z = truth + std * self._noise(name, truth.shape)
        return Readings(self._tick_times[1:].copy(), z, std**2 * np.eye(2), None, name)

    def gps(self, rate=1.0, displacement=(0.3, 0.0, 0.0), std=0.02, name: str = "gps") -> Readings:
        """Absolute position of an antenna at ``displacement`` (in O): p + R(q) S + noise.

        rate must divide encoder_rate. cov = std^2 I_3 [m^2].
        """
        S = _vector("displacement", displacement, 3)
        std = _non_negative("std", std)
        name = _sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        poses = self.pose_at(t)
        truth = poses[:, :3] + quat_to_rot(poses[:, 3:]) @ S
        z = truth + std * self._noise(name, truth.shape)
        return Readings(t, z, std**2 * np.eye(3), None, name)

    def odometer(
        self,
        rate=10.0,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        std_v=0.02,
        std_w=0.01,
        name: str = "odometer",
    ) -> Readings:
        """Generic odometer: z = [v_S, w_S] (6,), sensor-frame twist of the sensor.

        w_S = R_OS^T w_O, v_S = R_OS^T (v_O + w_O x S), with the twist of the
        encoder interval containing each reading time.
        cov = diag(std_v^2 I_3, std_w^2 I_3).
        """
        S = _vector("displacement", displacement, 3)
        q_os = _unit_quat("misalignment", misalignment)
        std_v = _non_negative("std_v", std_v)
        std_w = _non_negative("std_w", std_w)
        name = _sensor_name(name)
        t = self.reading_times(rate)
        v, w = self.twist_at(t)
        zeros = np.zeros_like(v)
        v_o = np.stack([v, zeros, zeros], axis=-1)
        w_o = np.stack([zeros, zeros, w], axis=-1)
        R_os = quat_to_rot(q_os)
        # Row-vector form: (R^T x)^T = x^T R.
        v_s = (v_o + np.cross(w_o, S)) @ R_os
        w_s = w_o @ R_os
        truth = np.concatenate([v_s, w_s], axis=-1)
        z = truth + np.concatenate([np.full(3, std_v), np.full(3, std_w)]) * self._noise(name, truth.shape)
        cov = np.diag(np.concatenate([np.full(3, std_v**2), np.full(3, std_w**2)]))
        return Readings(t, z, cov, None, name)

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

    def features(
        self,
        positions=None,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        rate=10.0,
        max_range=4.0,
        std=0.01,
        name: str = "features",
    ) -> Readings:
        """Fixed-feature observations z = R_WS^T (F - p_S) (3,) for every feature
        within ``max_range`` of the sensor (Euclidean, true positions).

        positions: (M, 3) world feature positions, default
        :meth:`default_feature_positions`. Readings are ordered by time, then
        id; ``ids`` are row indices into ``positions``. cov = std^2 I_3 [m^2].
        """
        F = self.default_feature_positions() if positions is None else _points("positions", positions)
        S = _vector("displacement", displacement, 3)
        q_os = _unit_quat("misalignment", misalignment)
        max_range = _positive("max_range", max_range)
        std = _non_negative("std", std)
        name = _sensor_name(name)
        times = self.reading_times(rate)
        poses = self.pose_at(times)
        R_wo = quat_to_rot(poses[:, 3:])
        p_s = poses[:, :3] + R_wo @ S  # (T, 3)
        R_ws = R_wo @ quat_to_rot(q_os)  # (T, 3, 3)
        rel = F[None, :, :] - p_s[:, None, :]  # (T, M, 3) in W
        ti, fi = np.nonzero(np.linalg.norm(rel, axis=-1) <= max_range)  # time-major order
        # z = R_WS^T rel, one matrix per reading.
        truth = np.einsum("nji,nj->ni", R_ws[ti], rel[ti, fi])
        z = truth + std * self._noise(name, truth.shape)
        return Readings(times[ti], z, std**2 * np.eye(3), fi.astype(int), name)


# --------------------------------------------------------------------------
# Planar kinematics helpers
# --------------------------------------------------------------------------


def _arc(v, w, theta, tau):
    """Displacement (dx, dy) after moving for tau at constant v, w from heading theta.

    Chord length is v tau sinc(w tau / 2), along the mean heading theta + w tau/2;
    np.sinc(x) = sin(pi x)/(pi x), hence the division by pi. This is exact for
    arcs and reduces smoothly to a straight line at w = 0.
    """
    half = 0.5 * w * tau
    chord = v * tau * np.sinc(half / np.pi)
    mean_heading = theta + half
    return chord * np.cos(mean_heading), chord * np.sin(mean_heading)


def _planar_to_pose(state) -> np.ndarray:
    """[x, y, heading] (..., 3) -> [x, y, 0, qw, 0, 0, qz] (..., 7)."""
    state = np.asarray(state, dtype=float)
    q = yaw_to_quat(state[..., 2])
    return np.concatenate([state[..., :2], np.zeros(state.shape[:-1] + (1,)), q], axis=-1)


# Kinematic vehicles (Ackermann, skid-steer, mecanum / omni) and the generic planar-twist
# scenario live in their own module; they are part of roamfree.sim.
from .sim_vehicles import AckermannScenario, OmniScenario, PlanarTwistScenario, SkidSteerScenario  # noqa: E402

__all__ += ["PlanarTwistScenario", "AckermannScenario", "SkidSteerScenario", "OmniScenario"]
