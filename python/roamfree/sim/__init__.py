"""Deterministic simulators of robots and their sensors, with ground truth (numpy only, so they
can be used and tested without the compiled roamfree core).

Every scenario derives from :class:`Scenario`: the truth as a function of time on a tick grid
(``pose_at``, ``body_twist_at``, ``ground_truth``), the sensor generators built on it (one
method per logical sensor, returning :class:`Readings`), and noise that is deterministic per
seed and sensor name.

Modules, one job each:

* :mod:`~roamfree.sim.maths`: quaternions (w, x, y, z), constant-twist motion, sensor frames;
* :mod:`~roamfree.sim.scenario`: the :class:`Scenario` base (timing, noise, truth interface);
* :mod:`~roamfree.sim.motion_sensors`, :mod:`~roamfree.sim.feature_sensors`: the generators;
* :mod:`~roamfree.sim.trajectories`: the Gerono eight, any planar twist, a tumbling body;
* :mod:`~roamfree.sim.vehicles`: differential drive, Ackermann, skid-steer, omnidirectional;
* :mod:`~roamfree.sim.lurch`: the LURCH wheelchair of the ROAMFREE paper's section 6.

Conventions
===========
* World frame W: ENU-like, z up (REP 103). Robot frame O (base_link): x forward, y left, z up.
  SI units, angles in radians.
* Pose = ``[x, y, z, qw, qx, qy, qz]``. Quaternions are Hamilton, ordered (w, x, y, z); the
  pose quaternion q rotates vectors from O to W: ``p_W = R(q) p_O + t``. Returned quaternions
  are canonicalised to qw >= 0.
* A sensor S is mounted at displacement ``S`` (position of S's origin in O) with misalignment
  quaternion ``q_OS`` (rotation taking S-frame vectors to O-frame vectors). Sensor world
  position ``p_S = p + R(q) S``, sensor world orientation ``q_WS = q (x) q_OS``.
"""

from .feature_sensors import FeatureSensors
from .lurch import LurchScenario
from .maths import quat_conj, quat_exp, quat_mul, quat_to_rot, rot_to_quat, yaw_to_quat
from .motion_sensors import DEFAULT_MAGNETIC_FIELD, STANDARD_GRAVITY, MotionSensors
from .readings import GroundTruth, Readings
from .scenario import Scenario
from .trajectories import GeronoEight, PlanarTwistScenario, TumblingScenario
from .vehicles import AckermannScenario, DiffDriveScenario, OmniScenario, SkidSteerScenario

__all__ = [
    "Scenario",
    "MotionSensors",
    "FeatureSensors",
    "DiffDriveScenario",
    "PlanarTwistScenario",
    "AckermannScenario",
    "SkidSteerScenario",
    "OmniScenario",
    "TumblingScenario",
    "LurchScenario",
    "GeronoEight",
    "GroundTruth",
    "Readings",
    "quat_mul",
    "quat_conj",
    "quat_to_rot",
    "rot_to_quat",
    "yaw_to_quat",
    "quat_exp",
    "STANDARD_GRAVITY",
    "DEFAULT_MAGNETIC_FIELD",
]
