"""Readings of the logical sensors of issue 3, simulated from a scenario's ground truth.

:class:`SensorReadings` is a mixin: a scenario that provides the true motion gets one method
per sensor type. It needs from its host

* ``pose_at(t)``: true poses (N, 7) ``[x y z qw qx qy qz]`` at times t;
* ``body_twist_at(t)``: the true robot-frame twist ``(v_O, w_O)``, each (N, 3), of the
  motion interval ``(t_{k-1}, t_k]`` containing t (constant within it: the robot moves by a
  constant body twist between ticks);
* ``reading_times(rate, require_ticks)``, ``_noise(name, shape)``, ``_tick_times`` and
  ``default_feature_positions()``, as :class:`roamfree.sim.DiffDriveScenario` has them.

Conventions are the simulator's (:mod:`roamfree.sim`): world z up, quaternions (w, x, y, z)
with w >= 0, a sensor at displacement ``S`` with misalignment ``q_OS``, so that
``p_S = p + R S``, ``q_WS = q (x) q_OS``, ``v_S = R_OS^T (v_O + w_O x S)``,
``w_S = R_OS^T w_O``.

Noise
=====
Zero-mean Gaussian, standard normal draws from the sub-stream private to the sensor ``name``
(as for every simulated sensor), scaled by the given standard deviations; ``cov`` is what
to give the estimator. Orientations are perturbed on the right: ``z_q = q (x) exp(eta)``
with ``eta ~ N(0, std^2 I_3)`` a rotation vector, which is the tangent the estimator's
orientation errors ``log(z_q^-1 (x) q)`` and their 3x3 covariance live in. Angles (bearing,
elevation) are wrapped to (-pi, pi] after the noise is added.

Timing
======
Order-0 readings (poses, orientations, fields, features) and world-frame velocities are
taken on the ticks (the rate must divide the tick rate), where the estimator has a pose
node; sensor-frame rates and velocities may have any rate, since the twist is constant over
an interval. Accelerometer readings are on the ticks t_1 .. t_{K-1}: see :meth:`accelerometer`.
"""

from __future__ import annotations

import numpy as np

from ._sim_common import (
    Readings,
    _finite,
    _non_negative,
    _points,
    _sensor_name,
    _unit_quat,
    _vector,
    _wrap_angle,
    quat_conj,
    quat_mul,
    quat_to_rot,
)

#: Standard gravity (m/s^2), the estimator's nominal ``gravity``.
STANDARD_GRAVITY = 9.80665
#: An Earth-like magnetic field in ENU (east, north, up), microtesla: 21 uT horizontal,
#: pointing north with 4 degrees of declination, 42 uT down (northern mid-latitudes).
DEFAULT_MAGNETIC_FIELD = (1.5, 21.0, -42.0)


def quat_exp(rotation_vector) -> np.ndarray:
    """Unit quaternion(s) (w, x, y, z) of rotation vector(s) (..., 3) (axis times angle)."""
    r = np.asarray(rotation_vector, dtype=float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    # sin(angle/2)/angle -> 1/2 as angle -> 0; np.sinc(x) = sin(pi x)/(pi x)
    scale = 0.5 * np.sinc(angle / (2.0 * np.pi))
    return np.concatenate([np.cos(angle / 2.0), r * scale], axis=-1)


def _canonical(q) -> np.ndarray:
    """q and -q are one rotation: return the one with w >= 0."""
    return np.where(q[..., :1] < 0, -q, q)


def _matrix(name: str, value) -> np.ndarray:
    try:
        m = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3x3 matrix of numbers, got {value!r}") from None
    if m.shape == (9,):
        m = m.reshape(3, 3)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"{name} must be a finite 3x3 matrix (or 9 values, row-major), got shape {m.shape}")
    return m


class SensorReadings:
    """Simulated readings of ABSOLUTE_POSE, ABSOLUTE_ORIENTATION, ABSOLUTE_VELOCITY,
    LINEAR_VELOCITY, ANGULAR_VELOCITY, LINEAR_ACCELERATION, VECTOR_FIELD, FIXED_FEATURE_POSE
    and FIXED_FEATURE_RANGE_BEARING (see the module docstring for what the host provides)."""

    # ---- the sensor frame -------------------------------------------------

    def _sensor_frame(self, t, displacement, misalignment):
        """World position (N, 3), orientation q_WS (N, 4) and R_WS (N, 3, 3) of the sensor."""
        S = _vector("displacement", displacement, 3)
        q_os = _unit_quat("misalignment", misalignment)
        poses = self.pose_at(t)
        R_wo = quat_to_rot(poses[:, 3:])
        q_ws = _canonical(quat_mul(poses[:, 3:], q_os))
        return poses[:, :3] + R_wo @ S, q_ws, quat_to_rot(q_ws)

    def _sensor_twist(self, t, displacement, misalignment):
        """Sensor-frame twist (v_S, w_S), each (N, 3), of the interval containing each t."""
        S = _vector("displacement", displacement, 3)
        R_os = quat_to_rot(_unit_quat("misalignment", misalignment))
        v_o, w_o = self.body_twist_at(t)
        # row-vector form: (R^T x)^T = x^T R
        return (v_o + np.cross(w_o, S)) @ R_os, w_o @ R_os

    @staticmethod
    def _gain_bias(gain, bias):
        return _vector("gain", gain, 3), _vector("bias", bias, 3)

    # ---- absolute pose, orientation, velocity ------------------------------

    def absolute_pose(
        self,
        rate=10.0,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        std_position=0.01,
        std_orientation=0.005,
        name: str = "absolute_pose",
    ) -> Readings:
        """ABSOLUTE_POSE (e.g. motion capture): z = [p_S + n_p, q_WS (x) exp(eta)] (7,).

        On ticks (rate must divide the tick rate). cov = diag(std_position^2 I_3 [m^2],
        std_orientation^2 I_3 [rad^2]), 6x6 in the error's tangent.
        """
        std_p, std_q = _non_negative("std_position", std_position), _non_negative("std_orientation", std_orientation)
        name = _sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        p_s, q_ws, _ = self._sensor_frame(t, displacement, misalignment)
        n = self._noise(name, (len(t), 6))
        q = _canonical(quat_mul(q_ws, quat_exp(std_q * n[:, 3:])))
        z = np.concatenate([p_s + std_p * n[:, :3], q], axis=-1)
        cov = np.diag([std_p**2] * 3 + [std_q**2] * 3)
        return Readings(t, z, cov, None, name)

    def displacement(
        self,
        rate=10.0,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        std_position=0.002,
        std_orientation=0.002,
        name: str = "displacement",
    ) -> Readings:
        """DISPLACEMENT (visual / LiDAR odometry increments): at each frame after the first,
        z = [R_WS(t_prev)^T (p_S(t) - p_S(t_prev)) + n_p, (q_WS(t_prev)^-1 (x) q_WS(t)) (x) exp(eta)]
        (7,); the first frame's reading is the identity (the reference). On ticks.
        cov = diag(std_position^2 I_3 [m^2], std_orientation^2 I_3 [rad^2]), 6x6.
        """
        std_p, std_q = _non_negative("std_position", std_position), _non_negative("std_orientation", std_orientation)
        name = _sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        p_s, q_ws, R_ws = self._sensor_frame(t, displacement, misalignment)
        n = self._noise(name, (len(t), 6))
        dp = np.einsum("nji,nj->ni", R_ws[:-1], p_s[1:] - p_s[:-1]) + std_p * n[1:, :3]
        dq = quat_mul(quat_mul(quat_conj(q_ws[:-1]), q_ws[1:]), quat_exp(std_q * n[1:, 3:]))
        z = np.concatenate([np.zeros((1, 7)), np.concatenate([dp, _canonical(dq)], axis=-1)])
        z[0, 3] = 1.0
        cov = np.diag([std_p**2] * 3 + [std_q**2] * 3)
        return Readings(t, z, cov, None, name)

    def absolute_orientation(
        self, rate=10.0, misalignment=(1.0, 0.0, 0.0, 0.0), std=0.005, name: str = "absolute_orientation"
    ) -> Readings:
        """ABSOLUTE_ORIENTATION (e.g. an AHRS): z = q_WS (x) exp(eta) (4,), q_WS = q (x) q_OS.

        On ticks. cov = std^2 I_3 [rad^2].
        """
        std = _non_negative("std", std)
        name = _sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        _, q_ws, _ = self._sensor_frame(t, (0.0, 0.0, 0.0), misalignment)
        z = _canonical(quat_mul(q_ws, quat_exp(std * self._noise(name, (len(t), 3)))))
        return Readings(t, z, std**2 * np.eye(3), None, name)

    def absolute_velocity(
        self, rate=5.0, displacement=(0.0, 0.0, 0.0), std=0.02, name: str = "absolute_velocity"
    ) -> Readings:
        """ABSOLUTE_VELOCITY (e.g. GNSS Doppler): world velocity of the antenna at t,
        z = R(q(t)) (v_O + w_O x S) + noise (3,).

        On ticks, where it is the velocity at the end of the interval the estimator compares
        it with. cov = std^2 I_3 [m^2/s^2].
        """
        S = _vector("displacement", displacement, 3)
        std = _non_negative("std", std)
        name = _sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        R_wo = quat_to_rot(self.pose_at(t)[:, 3:])
        v_o, w_o = self.body_twist_at(t)
        truth = np.einsum("nij,nj->ni", R_wo, v_o + np.cross(w_o, S))
        z = truth + std * self._noise(name, truth.shape)
        return Readings(t, z, std**2 * np.eye(3), None, name)

    # ---- sensor-frame rates -------------------------------------------------

    def linear_velocity(
        self,
        rate=10.0,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        gain=(1.0, 1.0, 1.0),
        bias=(0.0, 0.0, 0.0),
        std=0.02,
        name: str = "linear_velocity",
    ) -> Readings:
        """LINEAR_VELOCITY: z = gain * v_S + bias + noise (3,), v_S = R_OS^T (v_O + w_O x S).

        Any rate (the twist is constant over an interval). cov = std^2 I_3 [m^2/s^2].
        """
        gain, bias = self._gain_bias(gain, bias)
        std = _non_negative("std", std)
        name = _sensor_name(name)
        t = self.reading_times(rate)
        v_s, _ = self._sensor_twist(t, displacement, misalignment)
        z = gain * v_s + bias + std * self._noise(name, v_s.shape)
        return Readings(t, z, std**2 * np.eye(3), None, name)

    def gyroscope(
        self,
        rate=50.0,
        misalignment=(1.0, 0.0, 0.0, 0.0),
        gain=(1.0, 1.0, 1.0),
        bias=(0.0, 0.0, 0.0),
        std=0.005,
        name: str = "gyroscope",
    ) -> Readings:
        """ANGULAR_VELOCITY: z = gain * w_S + bias + noise (3,), w_S = R_OS^T w_O.

        Any rate. cov = std^2 I_3 [rad^2/s^2].
        """
        gain, bias = self._gain_bias(gain, bias)
        std = _non_negative("std", std)
        name = _sensor_name(name)
        t = self.reading_times(rate)
        _, w_s = self._sensor_twist(t, (0.0, 0.0, 0.0), misalignment)
        z = gain * w_s + bias + std * self._noise(name, w_s.shape)
        return Readings(t, z, std**2 * np.eye(3), None, name)

    def accelerometer(
        self,
        rate=50.0,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        gain=(1.0, 1.0, 1.0),
        bias=(0.0, 0.0, 0.0),
        gravity=STANDARD_GRAVITY,
        std=0.05,
        name: str = "accelerometer",
    ) -> Readings:
        """LINEAR_ACCELERATION: z = gain * f_S + bias + noise (3,), with f_S the specific force
        (acceleration minus gravity g_W = [0, 0, -gravity], so +gravity up at rest) averaged
        over the sample period centred on a tick.

        Why an average: the motion is piecewise constant-twist, so the true acceleration is
        centripetal within an interval and an impulse at each tick, where the speed steps. A
        real accelerometer integrates over its sample period; the estimator sees the central
        difference of the poses around the tick. Over the window (t_k - dt/2, t_k + dt/2], in
        robot axes, with u_j = v_j + w_j x S the point's velocity in interval j:

            f_O = (w_k x u_k + w_{k+1} x u_{k+1}) / 2  +  (u_{k+1} - u_k) / dt  -  R(t_k)^T g_W

        (the centripetal accelerations of the two half-periods, plus the velocity step spread
        over the period), then f_S = R_OS^T f_O. This agrees with the central difference to
        second order in the per-tick change of the twist (far below the noise). The gravity
        term is taken at the tick (exact when the robot turns about the vertical only).

        On ticks t_1 .. t_{K-1} (each needs the interval after it). cov = std^2 I_3 [m^2/s^4].
        """
        S = _vector("displacement", displacement, 3)
        R_os = quat_to_rot(_unit_quat("misalignment", misalignment))
        gain, bias = self._gain_bias(gain, bias)
        g = _finite("gravity", gravity)
        std = _non_negative("std", std)
        name = _sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        t = t[t < self._tick_times[-1]]
        dt = self._tick_times[1] - self._tick_times[0]
        v_before, w_before = self.body_twist_at(t)
        v_after, w_after = self.body_twist_at(t + 0.5 * dt)
        u_before, u_after = v_before + np.cross(w_before, S), v_after + np.cross(w_after, S)
        centripetal = 0.5 * (np.cross(w_before, u_before) + np.cross(w_after, u_after))
        R_wo = quat_to_rot(self.pose_at(t)[:, 3:])
        gravity_o = np.einsum("nji,j->ni", R_wo, np.array([0.0, 0.0, -g]))
        f_s = (centripetal + (u_after - u_before) / dt - gravity_o) @ R_os
        z = gain * f_s + bias + std * self._noise(name, f_s.shape)
        return Readings(t, z, std**2 * np.eye(3), None, name)

    # ---- vector field ---------------------------------------------------------

    def magnetometer(
        self,
        rate=10.0,
        misalignment=(1.0, 0.0, 0.0, 0.0),
        A=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        b=(0.0, 0.0, 0.0),
        h=DEFAULT_MAGNETIC_FIELD,
        std=0.3,
        name: str = "magnetometer",
    ) -> Readings:
        """VECTOR_FIELD (the paper's equation 2): z = A R_WS^T h + b + noise (3,).

        A: 3x3 (or 9 values row-major) soft-iron distortion; b: hard-iron bias; h: the world
        field, default :data:`DEFAULT_MAGNETIC_FIELD` (uT). On ticks. cov = std^2 I_3.
        """
        A = _matrix("A", A)
        b, h = _vector("b", b, 3), _vector("h", h, 3)
        std = _non_negative("std", std)
        name = _sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        _, _, R_ws = self._sensor_frame(t, (0.0, 0.0, 0.0), misalignment)
        truth = np.einsum("ij,nkj,k->ni", A, R_ws, h) + b
        z = truth + std * self._noise(name, truth.shape)
        return Readings(t, z, std**2 * np.eye(3), None, name)

    # ---- world-fixed features -------------------------------------------------

    def default_feature_orientations(self) -> np.ndarray:
        """(M, 4) orientations of the default features: marker i turned 0.7 i rad about z and
        tilted 0.3 rad about its own x (so no two share an orientation)."""
        n = len(self.default_feature_positions())
        yaw = 0.7 * np.arange(n)
        q_yaw = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=-1)
        tilt = np.array([np.cos(0.15), np.sin(0.15), 0.0, 0.0])
        return _canonical(quat_mul(q_yaw, tilt))

    def _visible_features(self, positions, rate, displacement, misalignment, max_range):
        """Times, ids, F - p_S (world axes), R_WS and q_WS of every sighting within range,
        ordered by time, then id."""
        F = self.default_feature_positions() if positions is None else _points("positions", positions)
        max_range = _finite("max_range", max_range)
        if max_range <= 0:
            raise ValueError(f"max_range must be positive, got {max_range!r}")
        times = self.reading_times(rate, require_ticks=True)
        p_s, q_ws, R_ws = self._sensor_frame(times, displacement, misalignment)
        rel = F[None, :, :] - p_s[:, None, :]
        ti, fi = np.nonzero(np.linalg.norm(rel, axis=-1) <= max_range)
        return times[ti], fi.astype(int), rel[ti, fi], R_ws[ti], q_ws[ti]

    def feature_pose(
        self,
        positions=None,
        orientations=None,
        rate=10.0,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        max_range=4.0,
        std_position=0.01,
        std_orientation=0.01,
        name: str = "feature_pose",
    ) -> Readings:
        """FIXED_FEATURE_POSE: for every feature within ``max_range`` of the sensor,
        z = [R_WS^T (F - p_S) + n_p, (q_WS^-1 (x) q_F) (x) exp(eta)] (7,).

        positions (M, 3) and orientations (M, 4) of the features in W, default
        :meth:`default_feature_positions` and :meth:`default_feature_orientations` (for
        positions given without orientations: the identity). On ticks;
        ``ids`` are row indices. cov = diag(std_position^2 I_3, std_orientation^2 I_3), 6x6.
        """
        F = self.default_feature_positions() if positions is None else _points("positions", positions)
        if orientations is None:
            Q = self.default_feature_orientations() if positions is None else np.tile([1.0, 0, 0, 0], (len(F), 1))
        else:
            Q = np.array([_unit_quat(f"orientations[{i}]", q) for i, q in enumerate(orientations)]).reshape(-1, 4)
        if len(Q) != len(F):
            raise ValueError(f"orientations must have one row per position ({len(F)}), got {len(Q)}")
        std_p, std_q = _non_negative("std_position", std_position), _non_negative("std_orientation", std_orientation)
        name = _sensor_name(name)
        t, ids, rel, R_ws, q_ws = self._visible_features(F, rate, displacement, misalignment, max_range)
        in_sensor = np.einsum("nji,nj->ni", R_ws, rel)
        n = self._noise(name, (len(t), 6))
        q_sf = quat_mul(quat_mul(quat_conj(q_ws), Q[ids]), quat_exp(std_q * n[:, 3:]))
        z = np.concatenate([in_sensor + std_p * n[:, :3], _canonical(q_sf)], axis=-1)
        return Readings(t, z, np.diag([std_p**2] * 3 + [std_q**2] * 3), ids, name)

    def range_bearing(
        self,
        positions=None,
        with_elevation=False,
        rate=10.0,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        max_range=4.0,
        std_range=0.02,
        std_bearing=0.01,
        std_elevation=0.01,
        name: str = "range_bearing",
    ) -> Readings:
        """FIXED_FEATURE_RANGE_BEARING of every feature within ``max_range`` (3-D distance).

        ``with_elevation``: spherical coordinates of the feature in the sensor frame,
        [x, y, z] = R_WS^T (F - p_S): z = [|F_S|, atan2(y, x), atan2(z, sqrt(x^2 + y^2))] (3,).
        Planar (default): a scanner sweeping its x-y plane sees the feature as a vertical pole,
        at the point X = [F_x, F_y, h] of the pole in its plane (the estimator's model): z =
        [|X_S|, atan2(X_S,y, X_S,x)] (2,), X_S = R_WS^T (X - p_S). For the level robot of the
        eight, X is F at the sensor's height. Noise is added per component, angles wrapped to
        (-pi, pi]. On ticks; ``ids`` as for :meth:`feature_pose`. cov = diag(std_range^2 [m^2],
        std_bearing^2 [rad^2] (, std_elevation^2 [rad^2])).
        """
        stds = [_non_negative("std_range", std_range), _non_negative("std_bearing", std_bearing)]
        if with_elevation:
            stds.append(_non_negative("std_elevation", std_elevation))
        name = _sensor_name(name)
        t, ids, rel, R_ws, _ = self._visible_features(positions, rate, displacement, misalignment, max_range)
        if with_elevation:
            f = np.einsum("nji,nj->ni", R_ws, rel)
            across = np.hypot(f[:, 0], f[:, 1])
            truth = np.stack(
                [np.linalg.norm(f, axis=-1), np.arctan2(f[:, 1], f[:, 0]), np.arctan2(f[:, 2], across)], axis=-1
            )
        else:
            # the pole's point in the scan plane: n . (X - p_S) = 0, n = R_WS e_z
            n = R_ws[:, :, 2]
            height = -(n[:, 0] * rel[:, 0] + n[:, 1] * rel[:, 1]) / n[:, 2]
            hit = np.einsum("nji,nj->ni", R_ws, np.column_stack([rel[:, 0], rel[:, 1], height]))
            truth = np.stack([np.hypot(hit[:, 0], hit[:, 1]), np.arctan2(hit[:, 1], hit[:, 0])], axis=-1)
        z = truth + np.array(stds) * self._noise(name, truth.shape)
        z[:, 1:] = _wrap_angle(z[:, 1:])
        return Readings(t, z, np.diag(np.square(stds)), ids, name)
