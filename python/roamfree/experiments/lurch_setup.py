"""The LURCH fusion problem as the paper's listings 1-4 configure it, and the simulated readings
fed to it in time order, as the ROS callbacks of its listing 5 would.

Sensors (names as in the paper)
===============================
* ``Odo``: DIFF_DRIVE_KINEMATIC master at the odometric centre, parameters ``Odo_r``, ``Odo_L``.
* ``Hokuyo_left``, ``Hokuyo_right``: GENERIC_ODOMETER at the front corners, displacement known
  (fixed), misalignment ``Hokuyo_<side>_misalignment`` estimated in calibration. The paper
  calibrates only its z component: a scan matcher reports no v_z, w_x, w_y (they get a variance
  of 1, :mod:`roamfree.sim.lurch`), so the scanner's roll and pitch are all but unobservable;
  left free they drift (to ~10 deg from the paper's guesses), part of the scanner's motion goes
  into the unmeasured components, and Levenberg-Marquardt no longer finds the minimum (r ends
  2 cm off; docs/lurch.md). A prior holds roll and pitch at the mount's (level) values,
  sigma 1e-4 rad, and leaves the yaw free (sigma 100 rad). The prior is exact for any yaw: the tangent error of a yaw-only
  rotation relative to a yaw-only prior has no roll or pitch part.
* ``Camera``: a FIXED_FEATURE_POSITION sensor that never reads, owner of the camera's geometry
  (displacement fixed, misalignment ``Camera_misalignment`` estimated in calibration).
* ``FM_<id>``: one FIXED_FEATURE_POSITION sensor per marker (M1..M14 are ``FM_1``..``FM_14``),
  created at its first sighting with its ``FM_<id>_Fposition`` initialised at the robot's
  position in the current pose estimate (listing 4's ``pose``), sharing the camera's geometry.

Readings enter in time order; at equal times encoders first (a reading attaches to the poses
the master's readings create).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ..api import FusionProblem, ParameterType, SensorType, SolverMethod, rpy_degrees_to_quaternion
from ..sim import LurchScenario, Readings
from ..sim import lurch as truth
from . import paper

SIDES = ("left", "right")
#: Parameters of each calibration group, in the paper's order of calibration.
GROUPS = {
    "camera": ("Camera_misalignment",),
    "kinematics": ("Odo_r", "Odo_L"),
    "lasers": ("Hokuyo_left_misalignment", "Hokuyo_right_misalignment"),
}
#: Standard deviations of the prior on the scanners' misalignment: roll, pitch (rad), yaw.
LASER_LEVEL_STD, LASER_YAW_STD = 1e-4, 100.0


@dataclasses.dataclass(frozen=True)
class LurchParameters:
    """Values of the calibration parameters. Quaternions (w, x, y, z), misalignments q_OS."""

    r: float
    L: float
    laser_left: tuple[float, float, float, float]
    laser_right: tuple[float, float, float, float]
    camera: tuple[float, float, float, float]

    @classmethod
    def initial_guess(cls) -> LurchParameters:
        """Table 2's guesses: r = 0.150 m, L = 0.500 m, scanners at yaw +-90 deg (listing 3),
        camera (0, 0, 0, 1)."""
        left, right = (tuple(rpy_degrees_to_quaternion(0.0, 0.0, yaw)) for yaw in (90.0, -90.0))
        return cls(paper.TABLE2_R[1], paper.TABLE2_L[1], left, right, paper.TABLE2_CAMERA[1])

    @classmethod
    def truth(cls) -> LurchParameters:
        """The simulation's true values (the paper's Table 2 estimates)."""
        lasers = truth.LASER_MISALIGNMENTS
        return cls(truth.WHEEL_RADIUS, truth.BASELINE, lasers["left"], lasers["right"], truth.CAMERA_MISALIGNMENT)

    def laser(self, side: str) -> tuple[float, float, float, float]:
        return self.laser_left if side == "left" else self.laser_right

    @staticmethod
    def yaw_degrees(q) -> float:
        """The yaw of a quaternion turning about z only (degrees)."""
        return math.degrees(2.0 * math.atan2(q[3], q[0]))


def make_problem(
    scenario: LurchScenario,
    parameters: LurchParameters,
    free=(),
    fixed_lag_length: float | None = None,
    solver: SolverMethod = SolverMethod.LEVENBERG_MARQUARDT,
    keep_history: bool = True,
) -> FusionProblem:
    """Listings 1-3 and the camera: the problem anchored at the scenario's true start pose, the
    parameters at ``parameters``, those of the groups in ``free`` (:data:`GROUPS`) estimated."""
    free = set(free)
    RF = FusionProblem(
        fixed_lag_length=fixed_lag_length,
        t0=scenario.t0,
        x0=scenario.start_pose,
        solver=solver,
        keep_history=keep_history,
    )
    RF.add_sensor("Odo", type=SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.set_sensor_displacement("Odo", [0.0, 0.0, 0.0], fixed=True)
    RF.set_sensor_misalignment("Odo", [0.0, 0.0, 0.0], fixed=True)
    RF.add_parameter(ParameterType.EUCLIDEAN_1D, "Odo_r", [parameters.r], fixed="kinematics" not in free)
    RF.add_parameter(ParameterType.EUCLIDEAN_1D, "Odo_L", [parameters.L], fixed="kinematics" not in free)
    for side in SIDES:
        name = f"Hokuyo_{side}"
        RF.add_sensor(name, type=SensorType.GENERIC_ODOMETER)
        RF.set_sensor_displacement(name, truth.LASER_DISPLACEMENTS[side], fixed=True)
        RF.set_sensor_misalignment(name, parameters.laser(side), fixed="lasers" not in free)
        if "lasers" in free:
            variances = [LASER_LEVEL_STD**2, LASER_LEVEL_STD**2, LASER_YAW_STD**2]
            RF.add_prior(f"{name}_misalignment", parameters.laser(side), variances)
    RF.add_sensor("Camera", type=SensorType.FIXED_FEATURE_POSITION)
    RF.set_sensor_displacement("Camera", truth.CAMERA_DISPLACEMENT, fixed=True)
    RF.set_sensor_misalignment("Camera", parameters.camera, fixed="camera" not in free)
    return RF


def set_free(RF: FusionProblem, free) -> None:
    """Estimate the parameters of the groups in ``free``, hold the others."""
    for group, names in GROUPS.items():
        for name in names:
            RF.set_parameter_fixed(name, group not in free)


def parameters_of(RF: FusionProblem) -> LurchParameters:
    """The problem's current calibration parameter values."""
    value = RF.get_parameter
    return LurchParameters(
        float(value("Odo_r")[0]),
        float(value("Odo_L")[0]),
        tuple(value("Hokuyo_left_misalignment")),
        tuple(value("Hokuyo_right_misalignment")),
        tuple(value("Camera_misalignment")),
    )


def marker_sensor(marker: int) -> str:
    """Sensor name of marker index ``marker`` (0 for M1)."""
    return f"FM_{marker + 1}"


class ReadingFeed:
    """Readings merged in time order, added to a problem up to a time.

    The encoders (``Odo``), both scanners' scan matching (``Hokuyo_left``, ``Hokuyo_right``) and
    the camera's marker sightings (ids 0..13). :meth:`feed_until` adds every reading not yet
    added with t <= until; a marker's first sighting first adds its sensor (listing 4).
    """

    def __init__(self, encoders: Readings, lasers: Sequence[Readings], camera: Readings):
        self.encoders, self.lasers, self.camera = encoders, list(lasers), camera
        sources = [self.encoders, *self.lasers, self.camera]
        times = np.concatenate([r.t for r in sources])
        source = np.concatenate([np.full(len(r), k) for k, r in enumerate(sources)])
        index = np.concatenate([np.arange(len(r)) for r in sources])
        order = np.lexsort((index, source, times))  # by time, then encoders first
        self.times, self._source, self._index = times[order], source[order], index[order]
        self._sources = sources
        self._names = ["Odo", *(f"Hokuyo_{side}" for side in SIDES)]
        self.next = 0
        self.markers_seen: list[int] = []
        self.calls = 0
        self.seconds_in_add = 0.0

    @classmethod
    def from_scenario(cls, scenario: LurchScenario) -> ReadingFeed:
        """The scenario's noisy readings, as :mod:`roamfree.sim.lurch` documents them."""
        lasers = [scenario.laser_odometry(side) for side in SIDES]
        return cls(scenario.quantized_encoders(), lasers, scenario.marker_sightings())

    def __len__(self) -> int:
        return len(self.times)

    def entries(self, start: int = 0, stop: int | None = None):
        """The readings in time order from position ``start`` to ``stop``: (sensor, readings,
        index) with sensor 'Odo', 'Hokuyo_left', 'Hokuyo_right' or, for the camera, the marker's
        sensor ``FM_<id>``."""
        camera = len(self._sources) - 1
        for k in range(start, len(self.times) if stop is None else stop):
            src, i = int(self._source[k]), int(self._index[k])
            readings = self._sources[src]
            yield (marker_sensor(int(readings.ids[i])) if src == camera else self._names[src]), readings, i

    def position_after(self, until: float) -> int:
        """Number of readings with t <= until (1e-9 s slack for tick times)."""
        return int(np.searchsorted(self.times, until + 1e-9, side="right"))

    def feed_until(self, RF: FusionProblem, until: float, clock=None) -> int:
        """Add the readings with t <= until not added yet; returns how many. ``clock``: e.g.
        ``time.perf_counter``, to add the time spent in ``add_measurement`` to
        :attr:`seconds_in_add`."""
        stop = self.position_after(until)
        for name, readings, i in self.entries(self.next, stop):
            if readings is self.camera and int(readings.ids[i]) not in self.markers_seen:
                self.add_marker(RF, int(readings.ids[i]))
            started = clock() if clock else 0.0
            RF.add_measurement(name, readings.t[i], readings.z[i], readings.covariance(i))
            if clock:
                self.seconds_in_add += clock() - started
        added, self.next = stop - self.next, stop
        self.calls += added
        return added

    def add_marker(self, RF: FusionProblem, marker: int) -> None:
        """Listing 4: a new marker sensor, its position initialised at the current pose."""
        name = marker_sensor(marker)
        RF.add_sensor(name, type=SensorType.FIXED_FEATURE_POSITION)
        _, pose = RF.get_newest_pose()
        RF.add_parameter(ParameterType.EUCLIDEAN_3D, f"{name}_Fposition", pose[:3], fixed=False)
        RF.share_geometric_parameters(name, "Camera")
        self.markers_seen.append(marker)


def marker_estimates(RF: FusionProblem, markers) -> dict[int, np.ndarray]:
    """{marker index: estimated world position} of the markers seen."""
    return {m: np.array(RF.get_parameter(f"{marker_sensor(m)}_Fposition")) for m in sorted(markers)}


def trajectory_errors(RF: FusionProblem, scenario: LurchScenario) -> tuple[np.ndarray, np.ndarray]:
    """Times (N,) and x-y position errors (N, 2) of the problem's trajectory against the truth."""
    t, poses = RF.get_trajectory()
    return t, poses[:, :2] - scenario.pose_at(t)[:, :2]
