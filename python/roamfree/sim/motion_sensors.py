"""Simulated readings of the sensors that see the robot's own motion: absolute position, pose,
orientation and velocity, the generic odometer and displacement, linear velocity, gyroscope,
accelerometer and magnetometer.

:class:`MotionSensors` is one of the two halves of :class:`roamfree.sim.Scenario`'s sensor
generators; it reads the truth only through the scenario's public interface (``pose_at``,
``body_twist_at``, ``tick_times``, ``reading_times``, ``noise``).

Conventions are the simulator's (:mod:`roamfree.sim.maths`): world z up, quaternions
(w, x, y, z) with w >= 0, a sensor at displacement ``S`` with misalignment ``q_OS``.

Noise
=====
Zero-mean Gaussian: standard normal draws from the sub-stream private to the sensor ``name``
(:meth:`roamfree.sim.Scenario.noise`), scaled by the given standard deviations; ``cov`` is what
to give the estimator. Orientations are perturbed on the right: ``z_q = q (x) exp(eta)`` with
``eta ~ N(0, std^2 I_3)`` a rotation vector, which is the tangent the estimator's orientation
errors ``log(z_q^-1 (x) q)`` and their 3x3 covariance live in.

Timing
======
Order-0 readings (positions, poses, orientations, fields) and world-frame velocities are taken
on the ticks (the rate must divide the tick rate), where the estimator has a pose node;
sensor-frame rates and velocities may have any rate, since the twist is constant over an
interval. Accelerometer readings are on the ticks t_1 .. t_{K-1}: see :meth:`accelerometer`.
"""

from __future__ import annotations

import numpy as np

from . import checks
from .maths import canonical_quat, quat_conj, quat_exp, quat_mul, quat_to_rot, sensor_frame, sensor_twist
from .readings import Readings

#: Standard gravity (m/s^2), the estimator's nominal ``gravity``.
STANDARD_GRAVITY = 9.80665
#: An Earth-like magnetic field in ENU (east, north, up), microtesla: 21 uT horizontal,
#: pointing north with 4 degrees of declination, 42 uT down (northern mid-latitudes).
DEFAULT_MAGNETIC_FIELD = (1.5, 21.0, -42.0)


class MotionSensors:
    """GPS, ABSOLUTE_POSE, DISPLACEMENT, ABSOLUTE_ORIENTATION, ABSOLUTE_VELOCITY,
    GENERIC_ODOMETER, LINEAR_VELOCITY, ANGULAR_VELOCITY, LINEAR_ACCELERATION and VECTOR_FIELD
    readings of a scenario's true motion."""

    # ---- the sensor frame -------------------------------------------------

    def _frame(self, t, displacement, misalignment):
        """World position (N, 3), orientation q_WS (N, 4) and R_WS (N, 3, 3) of the sensor."""
        S = checks.vector("displacement", displacement, 3)
        q_os = checks.unit_quat("misalignment", misalignment)
        return sensor_frame(self.pose_at(t), S, q_os)

    def _twist(self, t, displacement, misalignment):
        """Sensor-frame twist (v_S, w_S), each (N, 3), of the interval containing each t."""
        S = checks.vector("displacement", displacement, 3)
        q_os = checks.unit_quat("misalignment", misalignment)
        v_o, w_o = self.body_twist_at(t)
        return sensor_twist(v_o, w_o, S, q_os)

    @staticmethod
    def _gain_bias(gain, bias):
        return checks.vector("gain", gain, 3), checks.vector("bias", bias, 3)

    # ---- absolute position, pose, orientation, velocity --------------------

    def gps(self, rate=1.0, displacement=(0.3, 0.0, 0.0), std=0.02, name: str = "gps") -> Readings:
        """ABSOLUTE_POSITION of an antenna at ``displacement`` (in O): p + R(q) S + noise.

        On ticks (rate must divide the tick rate). cov = std^2 I_3 [m^2].
        """
        S = checks.vector("displacement", displacement, 3)
        std = checks.non_negative("std", std)
        name = checks.sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        poses = self.pose_at(t)
        truth = poses[:, :3] + quat_to_rot(poses[:, 3:]) @ S
        z = truth + std * self.noise(name, truth.shape)
        return Readings(t, z, std**2 * np.eye(3), None, name)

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

        On ticks. cov = diag(std_position^2 I_3 [m^2], std_orientation^2 I_3 [rad^2]), 6x6 in
        the error's tangent.
        """
        std_p = checks.non_negative("std_position", std_position)
        std_q = checks.non_negative("std_orientation", std_orientation)
        name = checks.sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        p_s, q_ws, _ = self._frame(t, displacement, misalignment)
        n = self.noise(name, (len(t), 6))
        q = canonical_quat(quat_mul(q_ws, quat_exp(std_q * n[:, 3:])))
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
        std_p = checks.non_negative("std_position", std_position)
        std_q = checks.non_negative("std_orientation", std_orientation)
        name = checks.sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        p_s, q_ws, R_ws = self._frame(t, displacement, misalignment)
        n = self.noise(name, (len(t), 6))
        dp = np.einsum("nji,nj->ni", R_ws[:-1], p_s[1:] - p_s[:-1]) + std_p * n[1:, :3]
        dq = quat_mul(quat_mul(quat_conj(q_ws[:-1]), q_ws[1:]), quat_exp(std_q * n[1:, 3:]))
        z = np.concatenate([np.zeros((1, 7)), np.concatenate([dp, canonical_quat(dq)], axis=-1)])
        z[0, 3] = 1.0
        cov = np.diag([std_p**2] * 3 + [std_q**2] * 3)
        return Readings(t, z, cov, None, name)

    def absolute_orientation(
        self, rate=10.0, misalignment=(1.0, 0.0, 0.0, 0.0), std=0.005, name: str = "absolute_orientation"
    ) -> Readings:
        """ABSOLUTE_ORIENTATION (e.g. an AHRS): z = q_WS (x) exp(eta) (4,), q_WS = q (x) q_OS.

        On ticks. cov = std^2 I_3 [rad^2].
        """
        std = checks.non_negative("std", std)
        name = checks.sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        _, q_ws, _ = self._frame(t, (0.0, 0.0, 0.0), misalignment)
        z = canonical_quat(quat_mul(q_ws, quat_exp(std * self.noise(name, (len(t), 3)))))
        return Readings(t, z, std**2 * np.eye(3), None, name)

    def absolute_velocity(
        self, rate=5.0, displacement=(0.0, 0.0, 0.0), std=0.02, name: str = "absolute_velocity"
    ) -> Readings:
        """ABSOLUTE_VELOCITY (e.g. GNSS Doppler): world velocity of the antenna at t,
        z = R(q(t)) (v_O + w_O x S) + noise (3,).

        On ticks, where it is the velocity at the end of the interval the estimator compares
        it with. cov = std^2 I_3 [m^2/s^2].
        """
        S = checks.vector("displacement", displacement, 3)
        std = checks.non_negative("std", std)
        name = checks.sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        R_wo = quat_to_rot(self.pose_at(t)[:, 3:])
        v_o, w_o = self.body_twist_at(t)
        truth = np.einsum("nij,nj->ni", R_wo, v_o + np.cross(w_o, S))
        z = truth + std * self.noise(name, truth.shape)
        return Readings(t, z, std**2 * np.eye(3), None, name)

    # ---- sensor-frame rates -------------------------------------------------

    def odometer(
        self,
        rate=10.0,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        std_v=0.02,
        std_w=0.01,
        name: str = "odometer",
    ) -> Readings:
        """GENERIC_ODOMETER: z = [v_S, w_S] (6,), the sensor-frame twist of the sensor,
        w_S = R_OS^T w_O, v_S = R_OS^T (v_O + w_O x S), with the twist of the interval
        containing each reading time (a reading exactly at t_k uses (t_{k-1}, t_k]).

        Any rate. cov = diag(std_v^2 I_3, std_w^2 I_3).
        """
        checks.vector("displacement", displacement, 3)
        checks.unit_quat("misalignment", misalignment)
        std_v = checks.non_negative("std_v", std_v)
        std_w = checks.non_negative("std_w", std_w)
        name = checks.sensor_name(name)
        t = self.reading_times(rate)
        v_s, w_s = self._twist(t, displacement, misalignment)
        truth = np.concatenate([v_s, w_s], axis=-1)
        stds = np.concatenate([np.full(3, std_v), np.full(3, std_w)])
        z = truth + stds * self.noise(name, truth.shape)
        return Readings(t, z, np.diag(stds**2), None, name)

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
        std = checks.non_negative("std", std)
        name = checks.sensor_name(name)
        t = self.reading_times(rate)
        v_s, _ = self._twist(t, displacement, misalignment)
        z = gain * v_s + bias + std * self.noise(name, v_s.shape)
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
        std = checks.non_negative("std", std)
        name = checks.sensor_name(name)
        t = self.reading_times(rate)
        _, w_s = self._twist(t, (0.0, 0.0, 0.0), misalignment)
        z = gain * w_s + bias + std * self.noise(name, w_s.shape)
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
        S = checks.vector("displacement", displacement, 3)
        R_os = quat_to_rot(checks.unit_quat("misalignment", misalignment))
        gain, bias = self._gain_bias(gain, bias)
        g = checks.finite("gravity", gravity)
        std = checks.non_negative("std", std)
        name = checks.sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        ticks = self.tick_times
        t = t[t < ticks[-1]]
        dt = ticks[1] - ticks[0]
        v_before, w_before = self.body_twist_at(t)
        v_after, w_after = self.body_twist_at(t + 0.5 * dt)
        u_before, u_after = v_before + np.cross(w_before, S), v_after + np.cross(w_after, S)
        centripetal = 0.5 * (np.cross(w_before, u_before) + np.cross(w_after, u_after))
        R_wo = quat_to_rot(self.pose_at(t)[:, 3:])
        gravity_o = np.einsum("nji,j->ni", R_wo, np.array([0.0, 0.0, -g]))
        f_s = (centripetal + (u_after - u_before) / dt - gravity_o) @ R_os
        z = gain * f_s + bias + std * self.noise(name, f_s.shape)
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
        A = checks.matrix3("A", A)
        b, h = checks.vector("b", b, 3), checks.vector("h", h, 3)
        std = checks.non_negative("std", std)
        name = checks.sensor_name(name)
        t = self.reading_times(rate, require_ticks=True)
        _, _, R_ws = self._frame(t, (0.0, 0.0, 0.0), misalignment)
        truth = np.einsum("ij,nkj,k->ni", A, R_ws, h) + b
        z = truth + std * self.noise(name, truth.shape)
        return Readings(t, z, std**2 * np.eye(3), None, name)
