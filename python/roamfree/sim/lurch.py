"""The LURCH autonomous wheelchair of the ROAMFREE paper's section 6, simulated with the paper's
numbers: a differential-drive base with low-resolution wheel encoders, two laser scanners at
the front corners whose scan matching gives velocities, and a rear-facing camera that tracks
14 fiducial markers on the floor.

Truth (the paper's Tables 1 and 2 are taken as the true values)
===============================================================
* r = 0.159 m, L = 0.545 m (Table 2).
* Laser scanners (Hokuyo URG-04LX) at displacement [0.75, +-0.25, 0] m, turned about z only:
  q_OS = (sqrt(1 - qz^2), 0, 0, qz) with qz = +0.5966 (left, +73.25 deg) and -0.6659 (right,
  -83.50 deg), Table 2.
* Camera (Prosilica GC1020) misalignment q_OS = (0.3641, -0.5837, -0.5940, 0.4108), Table 2,
  normalised (the printed four decimals have norm 0.9974). In the camera's optical frame (z
  along the optical axis, x right, y down in the image) this is a camera looking backward
  (optical axis [-0.92, -0.06, -0.39] in O: 23 deg below the horizon, 4 deg off the centre
  line). The paper does not give its displacement; we put it behind the seat back at head
  height, on the centre line: S = [-0.35, 0, 1.05] m (chosen, see :data:`CAMERA_DISPLACEMENT`).
* Markers: Table 1's 14 ground-truth positions, z = 0.

Motion
======
The wheelchair drives eights (:class:`roamfree.sim.trajectories.GeronoEight`) centred in the
marker ring at (0.9, 0.3) m, lobes 1.5 m long and 1.5 m wide (a 3 m x 1.5 m eight), one eight
per 30 s, at 0.15-0.44 m/s and up to 0.77 rad/s; the eight precesses by half a turn every
60 s, so any 60 s of the run sweeps every direction (the eight is symmetric under a half
turn) and the camera, looking backward, sees every marker. 240 s by default, as in the paper.

Sensors
=======
* :meth:`LurchScenario.quantized_encoders`, 50 Hz: incremental encoders on the wheel axles of
  ``counts_per_revolution`` = 2000 counts (a 500-line quadrature encoder read in 4x mode). A
  reading is the count difference over the tick period times 2 pi / (2000 dt): steps of
  0.157 rad/s, about 12 counts per period at cruise speed, so a reading is quantized by ~8 %.
* :meth:`LurchScenario.laser_odometry`, 10 Hz, GENERIC_ODOMETER: the scan matcher's planar
  twist [v_x, v_y, w_z] of the scanner frame, noise 0.01 m/s and 0.01 rad/s (1 mm and 0.06
  deg per pair of scans, in a room full of walls); as the paper's listing 5 does, v_z = w_x =
  w_y = 0 is put in the other three components, with a variance of 1 (m/s)^2, (rad/s)^2, i.e.
  no information (100 times the measured components' standard deviation, over twice the
  fastest speed the chair reaches).
* :meth:`LurchScenario.marker_sightings`, 10 Hz, FIXED_FEATURE_POSITION: every marker in the
  camera's 60 x 45 deg field of view and within 3.5 m, with noise 0.005 m (d / 1 m)^2 per axis
  (the paper assumes it grows with the square of the distance; 1.1 cm at 1.5 m, 6 cm at 3.5 m).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from . import checks
from .readings import Readings
from .trajectories import GeronoEight
from .vehicles import DiffDriveScenario

#: Table 1: the 14 markers' ground truth in the world frame (m), M1..M14.
MARKER_POSITIONS = np.array(
    [
        [3.400, -0.238, 0.0],
        [2.553, -1.089, 0.0],
        [1.707, -1.931, 0.0],
        [0.741, -1.860, 0.0],
        [0.110, -1.225, 0.0],
        [-0.946, -1.012, 0.0],
        [-1.582, -0.370, 0.0],
        [-1.728, 1.066, 0.0],
        [-1.266, 2.015, 0.0],
        [-0.265, 2.263, 0.0],
        [0.801, 2.531, 0.0],
        [1.724, 2.365, 0.0],
        [2.610, 1.560, 0.0],
        [3.473, 0.725, 0.0],
    ]
)


def _yaw_quaternion(qz: float) -> tuple[float, float, float, float]:
    return (math.sqrt(1.0 - qz * qz), 0.0, 0.0, qz)


#: Table 2: the true wheel radius and baseline (m).
WHEEL_RADIUS, BASELINE = 0.159, 0.545
#: Table 2: the camera misalignment as printed (w, x, y, z), and normalised (the truth).
CAMERA_MISALIGNMENT_PRINTED = (0.3641, -0.5837, -0.5940, 0.4108)
CAMERA_MISALIGNMENT = tuple(np.array(CAMERA_MISALIGNMENT_PRINTED) / np.linalg.norm(CAMERA_MISALIGNMENT_PRINTED))
#: Behind the seat back, at head height, on the centre line (m); not in the paper, chosen.
CAMERA_DISPLACEMENT = (-0.35, 0.0, 1.05)
#: The front corners (the paper's listing 3), and Table 2's yaw-only misalignments.
LASER_DISPLACEMENTS = {"left": (0.75, 0.25, 0.0), "right": (0.75, -0.25, 0.0)}
LASER_MISALIGNMENTS = {"left": _yaw_quaternion(0.5966), "right": _yaw_quaternion(-0.6659)}

ENCODER_COUNTS = 2000
LASER_STD_V, LASER_STD_W = 0.01, 0.01
#: Variance given to the components a planar scan matcher does not measure.
UNOBSERVED_VARIANCE = 1.0
MARKER_STD_AT_1M = 0.005
CAMERA_RANGE = 3.5
CAMERA_FIELD_OF_VIEW = (60.0, 45.0)


@dataclasses.dataclass(frozen=True)
class LurchScenario(DiffDriveScenario):
    """The LURCH wheelchair driving precessing eights among the paper's markers (see the module
    docstring). The fields of :class:`DiffDriveScenario`, with LURCH's defaults, and:

    centre      : centre of the eight in the world (marker) frame [m]
    orientation : direction of the eight's long axis at t0 [rad]
    precession  : turn rate of the eight [rad/s]

    The start pose is the eight's crossing point, heading along the path.
    """

    duration: float = 240.0
    r: float = WHEEL_RADIUS
    L: float = BASELINE
    encoder_rate: float = 50.0
    seed: int = 0
    t0: float = 0.0
    period: float = 30.0
    lobe_length: float = 1.5
    lobe_width: float = 1.5
    centre: tuple[float, float] = (0.9, 0.3)
    orientation: float = 0.0
    precession: float = math.pi / 60.0

    def __post_init__(self):
        centre = checks.vector("centre", self.centre, 2)
        object.__setattr__(self, "centre", (float(centre[0]), float(centre[1])))
        object.__setattr__(self, "orientation", checks.finite("orientation", self.orientation))
        object.__setattr__(self, "precession", checks.finite("precession", self.precession))
        super().__post_init__()

    @functools.cached_property
    def path(self) -> GeronoEight:
        return GeronoEight(
            self.period, self.lobe_length, self.lobe_width, self.centre, self.orientation, self.precession, self.t0
        )

    @property
    def start_pose(self) -> np.ndarray:
        """The true pose at t0 [x y z qw qx qy qz] (what the estimator is anchored to)."""
        return self.ground_truth().poses[0]

    def default_feature_positions(self) -> np.ndarray:
        """Table 1's markers, (14, 3)."""
        return MARKER_POSITIONS.copy()

    # ---- the sensors ------------------------------------------------------------------

    def quantized_encoders(self, counts_per_revolution: int = ENCODER_COUNTS, name: str = "encoders") -> Readings:
        """Incremental wheel encoders, z_k = [w_left, w_right] (rad/s) at t_1..t_K.

        Each wheel's angle at t_k is the exact sum of its speeds over the intervals; the encoder
        counts ``c_k = floor(angle_k / delta + phase)``, delta = 2 pi / counts_per_revolution,
        with the phase of the first count edge uniform in [0, 1) (from the sensor's stream), and
        reads ``z_k = (c_k - c_{k-1}) delta / dt``. The error of a reading is the difference of
        two quantization errors: zero-mean, variance delta^2 / (6 dt^2) (two independent
        uniforms of variance 1/12 counts^2), which is ``cov``. (Consecutive errors are in fact
        anti-correlated, -1/2: the counts never lose a tick, so dead reckoning is better than
        this white-noise model says.)
        """
        if isinstance(counts_per_revolution, bool) or not isinstance(counts_per_revolution, (int, np.integer)):
            raise ValueError(f"counts_per_revolution must be a whole number, got {counts_per_revolution!r}")
        if counts_per_revolution < 1:
            raise ValueError(f"counts_per_revolution must be at least 1, got {counts_per_revolution!r}")
        name = checks.sensor_name(name)
        delta = 2.0 * math.pi / counts_per_revolution
        angle = np.vstack([np.zeros((1, 2)), np.cumsum(self._wheel_speeds * self.dt, axis=0)])
        phase = self.rng(name).uniform(size=2)
        counts = np.floor(angle / delta + phase)
        z = np.diff(counts, axis=0) * (delta / self.dt)
        variance = (delta / self.dt) ** 2 / 6.0
        return Readings(self.tick_times[1:].copy(), z, variance * np.eye(2), None, name)

    def laser_odometry(
        self,
        side: str,
        rate=10.0,
        std_v=LASER_STD_V,
        std_w=LASER_STD_W,
        unobserved_variance=UNOBSERVED_VARIANCE,
        name: str | None = None,
    ) -> Readings:
        """GENERIC_ODOMETER readings of the ``side`` ('left' or 'right') scanner's scan matcher:
        z = [v_x, v_y, 0, 0, 0, w_z] (6,) of the scanner frame at its true displacement and
        misalignment (:data:`LASER_DISPLACEMENTS`, :data:`LASER_MISALIGNMENTS`), the twist of
        the encoder interval ending at each reading, plus noise on the three measured
        components. cov = diag(std_v^2, std_v^2, u, u, u, std_w^2), u = ``unobserved_variance``.
        Default name ``Hokuyo_<side>``."""
        if side not in LASER_DISPLACEMENTS:
            raise ValueError(f"side must be 'left' or 'right', got {side!r}")
        std_v = checks.non_negative("std_v", std_v)
        std_w = checks.non_negative("std_w", std_w)
        unobserved = checks.positive("unobserved_variance", unobserved_variance)
        name = f"Hokuyo_{side}" if name is None else name
        odo = self.odometer(rate, LASER_DISPLACEMENTS[side], LASER_MISALIGNMENTS[side], std_v, std_w, name)
        z = odo.z.copy()
        z[:, 2:5] = 0.0
        cov = np.diag([std_v**2, std_v**2, unobserved, unobserved, unobserved, std_w**2])
        return Readings(odo.t, z, cov, None, odo.name)

    def marker_sightings(
        self,
        rate=10.0,
        std_at_1m=MARKER_STD_AT_1M,
        max_range=CAMERA_RANGE,
        field_of_view=CAMERA_FIELD_OF_VIEW,
        name: str = "Camera",
    ) -> Readings:
        """FIXED_FEATURE_POSITION readings of Table 1's markers by the rear camera
        (:meth:`roamfree.sim.FeatureSensors.camera_features` at :data:`CAMERA_DISPLACEMENT`,
        :data:`CAMERA_MISALIGNMENT`); ``ids`` 0..13 are markers M1..M14. One covariance per
        reading (it grows with the distance)."""
        return self.camera_features(
            MARKER_POSITIONS,
            CAMERA_DISPLACEMENT,
            CAMERA_MISALIGNMENT,
            rate,
            max_range,
            field_of_view,
            std_at_1m,
            name,
        )
