"""Simulated readings of world-fixed features: positions (FIXED_FEATURE_POSITION, from any
sensor or from a camera with a field of view and distance-dependent noise), poses
(FIXED_FEATURE_POSE) and range-bearing (FIXED_FEATURE_RANGE_BEARING).

:class:`FeatureSensors` is the other half of :class:`roamfree.sim.Scenario`'s sensor
generators; it reads the truth through ``pose_at``, ``reading_times`` and ``noise``, and the
features from the arguments or the scenario's ``default_feature_positions()``.

Every generator returns the sightings ordered by time, then feature id (the row index into the
positions), with the ids in ``Readings.ids``. Noise as in :mod:`roamfree.sim.motion_sensors`:
per component, from the sensor's own stream, angles wrapped to (-pi, pi] after it is added,
orientations perturbed on the right.
"""

from __future__ import annotations

import math

import numpy as np

from . import checks
from .maths import canonical_quat, quat_conj, quat_exp, quat_mul, quat_to_rot, sensor_frame, wrap_angle
from .readings import Readings


class FeatureSensors:
    """FIXED_FEATURE_POSITION, FIXED_FEATURE_POSE and FIXED_FEATURE_RANGE_BEARING readings."""

    def default_feature_positions(self) -> np.ndarray:
        """(M, 3) world features used when none are given; scenarios that have some override it."""
        raise ValueError(f"{type(self).__name__} has no default features: give positions")

    def default_feature_orientations(self) -> np.ndarray:
        """(M, 4) orientations of the default features: marker i turned 0.7 i rad about z and
        tilted 0.3 rad about its own x (so no two share an orientation)."""
        n = len(self.default_feature_positions())
        yaw = 0.7 * np.arange(n)
        q_yaw = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=-1)
        tilt = np.array([np.cos(0.15), np.sin(0.15), 0.0, 0.0])
        return canonical_quat(quat_mul(q_yaw, tilt))

    def _positions(self, positions) -> np.ndarray:
        return self.default_feature_positions() if positions is None else checks.points("positions", positions)

    def _sightings(self, positions, rate, displacement, misalignment, max_range):
        """Times, ids, F - p_S (world axes), R_WS and q_WS of every sighting within range, on
        ticks, ordered by time, then id."""
        F = self._positions(positions)
        max_range = checks.finite("max_range", max_range)
        if max_range <= 0:
            raise ValueError(f"max_range must be positive, got {max_range!r}")
        S = checks.vector("displacement", displacement, 3)
        q_os = checks.unit_quat("misalignment", misalignment)
        times = self.reading_times(rate, require_ticks=True)
        p_s, q_ws, R_ws = sensor_frame(self.pose_at(times), S, q_os)
        rel = F[None, :, :] - p_s[:, None, :]
        ti, fi = np.nonzero(np.linalg.norm(rel, axis=-1) <= max_range)
        return times[ti], fi.astype(int), rel[ti, fi], R_ws[ti], q_ws[ti]

    # ---- positions --------------------------------------------------------------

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
        """FIXED_FEATURE_POSITION: z = R_WS^T (F - p_S) + noise (3,) for every feature within
        ``max_range`` of the sensor (Euclidean, true positions).

        positions: (M, 3) world feature positions, default :meth:`default_feature_positions`.
        Any rate. cov = std^2 I_3 [m^2].
        """
        F = self._positions(positions)
        S = checks.vector("displacement", displacement, 3)
        q_os = checks.unit_quat("misalignment", misalignment)
        max_range = checks.positive("max_range", max_range)
        std = checks.non_negative("std", std)
        name = checks.sensor_name(name)
        times = self.reading_times(rate)
        poses = self.pose_at(times)
        R_wo = quat_to_rot(poses[:, 3:])
        p_s = poses[:, :3] + R_wo @ S  # (T, 3)
        R_ws = R_wo @ quat_to_rot(q_os)  # (T, 3, 3)
        rel = F[None, :, :] - p_s[:, None, :]  # (T, M, 3) in W
        ti, fi = np.nonzero(np.linalg.norm(rel, axis=-1) <= max_range)  # time-major order
        # z = R_WS^T rel, one matrix per reading.
        truth = np.einsum("nji,nj->ni", R_ws[ti], rel[ti, fi])
        z = truth + std * self.noise(name, truth.shape)
        return Readings(times[ti], z, std**2 * np.eye(3), fi.astype(int), name)

    def camera_features(
        self,
        positions=None,
        displacement=(0.0, 0.0, 0.0),
        misalignment=(1.0, 0.0, 0.0, 0.0),
        rate=10.0,
        max_range=3.5,
        field_of_view=(60.0, 45.0),
        std_at_1m=0.005,
        name: str = "camera",
    ) -> Readings:
        """FIXED_FEATURE_POSITION from a camera tracking fiducial markers: z = F_S + noise (3,),
        F_S = R_WS^T (F - p_S), in the camera's optical frame (z along the optical axis, x right,
        y down in the image).

        A feature is seen when it is in front of the camera (F_S,z > 0), within ``max_range``
        (m) of it and inside the ``field_of_view`` (horizontal, vertical; full angles in
        degrees): |atan2(x, z)| <= h/2 and |atan2(y, z)| <= v/2. The noise grows with the square
        of the distance d = |F_S| (a marker's apparent size shrinks as 1/d, and depth from size
        goes as d^2): sigma = std_at_1m (d / 1 m)^2 per axis. On ticks. ``cov`` is one 3x3 per
        reading, sigma^2 I_3 at the *measured* distance |z| (what the tracker knows).
        """
        std_at_1m = checks.non_negative("std_at_1m", std_at_1m)
        fov = checks.vector("field_of_view", field_of_view, 2)
        if np.any(fov <= 0) or np.any(fov >= 180):
            raise ValueError(f"field_of_view must be two angles in (0, 180) degrees, got {field_of_view!r}")
        name = checks.sensor_name(name)
        t, ids, rel, R_ws, _ = self._sightings(positions, rate, displacement, misalignment, max_range)
        f_s = np.einsum("nji,nj->ni", R_ws, rel)
        half_h, half_v = (math.radians(a) / 2 for a in fov)
        in_view = (
            (f_s[:, 2] > 0)
            & (np.abs(np.arctan2(f_s[:, 0], f_s[:, 2])) <= half_h)
            & (np.abs(np.arctan2(f_s[:, 1], f_s[:, 2])) <= half_v)
        )
        t, ids, f_s = t[in_view], ids[in_view], f_s[in_view]
        sigma = std_at_1m * np.sum(f_s * f_s, axis=-1)
        z = f_s + sigma[:, None] * self.noise(name, f_s.shape)
        measured = std_at_1m * np.sum(z * z, axis=-1)
        return Readings(t, z, measured[:, None, None] ** 2 * np.eye(3), ids, name)

    # ---- poses and range-bearing -------------------------------------------------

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
        positions given without orientations: the identity). On ticks.
        cov = diag(std_position^2 I_3, std_orientation^2 I_3), 6x6.
        """
        F = self._positions(positions)
        if orientations is None:
            Q = self.default_feature_orientations() if positions is None else np.tile([1.0, 0, 0, 0], (len(F), 1))
        else:
            Q = np.array([checks.unit_quat(f"orientations[{i}]", q) for i, q in enumerate(orientations)])
            Q = Q.reshape(-1, 4)
        if len(Q) != len(F):
            raise ValueError(f"orientations must have one row per position ({len(F)}), got {len(Q)}")
        std_p = checks.non_negative("std_position", std_position)
        std_q = checks.non_negative("std_orientation", std_orientation)
        name = checks.sensor_name(name)
        t, ids, rel, R_ws, q_ws = self._sightings(F, rate, displacement, misalignment, max_range)
        in_sensor = np.einsum("nji,nj->ni", R_ws, rel)
        n = self.noise(name, (len(t), 6))
        q_sf = quat_mul(quat_mul(quat_conj(q_ws), Q[ids]), quat_exp(std_q * n[:, 3:]))
        z = np.concatenate([in_sensor + std_p * n[:, :3], canonical_quat(q_sf)], axis=-1)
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
        [|X_S|, atan2(X_S,y, X_S,x)] (2,), X_S = R_WS^T (X - p_S). For a level robot, X is F
        at the sensor's height. On ticks. cov = diag(std_range^2 [m^2], std_bearing^2 [rad^2]
        (, std_elevation^2 [rad^2])).
        """
        stds = [checks.non_negative("std_range", std_range), checks.non_negative("std_bearing", std_bearing)]
        if with_elevation:
            stds.append(checks.non_negative("std_elevation", std_elevation))
        name = checks.sensor_name(name)
        t, ids, rel, R_ws, _ = self._sightings(positions, rate, displacement, misalignment, max_range)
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
        z = truth + np.array(stds) * self.noise(name, truth.shape)
        z[:, 1:] = wrap_angle(z[:, 1:])
        return Readings(t, z, np.diag(np.square(stds)), ids, name)
