"""Standard ROS messages → roamfree readings (``z`` and its covariance), one conversion per
(message type, sensor type).

The conversions read messages by attribute name only, so the same code serves the messages
of a bag (``rosbags``) and those of a live node (``rclpy``). What each message becomes, in
which frame, and what the configuration must set (docs/io.md has the full table):

* ``nav_msgs/Odometry``: the twist (REP 105: in ``child_frame_id``, the body) as
  ``GENERIC_ODOMETER`` ``[vx vy vz ωx ωy ωz]``, or its parts ``LINEAR_VELOCITY`` /
  ``ANGULAR_VELOCITY``; the pose of ``child_frame_id`` in ``header.frame_id`` as
  ``ABSOLUTE_POSE`` ``[x y z qw qx qy qz]``, or its parts ``ABSOLUTE_POSITION`` /
  ``ABSOLUTE_ORIENTATION``. The sensor frame S is ``child_frame_id``; the world W is
  ``header.frame_id``.
* ``geometry_msgs/TwistWithCovarianceStamped`` / ``TwistStamped``: as Odometry's twist, in
  ``header.frame_id``; ``PoseWithCovarianceStamped`` / ``PoseStamped``: as Odometry's pose, of
  the sensor in ``header.frame_id``.
* ``sensor_msgs/Imu`` (REP 145: in ``header.frame_id``, acceleration with gravity, +g up at
  rest): ``ANGULAR_VELOCITY`` (gyroscope), ``LINEAR_ACCELERATION`` (accelerometer),
  ``ABSOLUTE_ORIENTATION`` (the IMU's own filter, of S in its world frame).
* ``sensor_msgs/NavSatFix``: ``ABSOLUTE_POSITION`` in local ENU (:mod:`roamfree.io.geodesy`);
  fixes with ``status.status < 0`` (no fix) or a NaN coordinate are skipped and counted.
* ``sensor_msgs/MagneticField``: ``VECTOR_FIELD`` (T, in ``header.frame_id``).
* ``sensor_msgs/JointState``: ``DIFF_DRIVE_KINEMATIC`` / ``SKID_STEER_KINEMATIC`` /
  ``OMNIDIRECTIONAL_KINEMATIC`` wheel speeds (rad/s) from ``velocity``, in the order the
  configuration names the joints (times an optional sign per joint, for mirrored axes).

Quaternions: ROS writes (x, y, z, w); readings are (w, x, y, z). Covariances: each conversion
returns the message's covariance, or ``None`` with the reason when the message has none: ROS
marks one as not given with ``covariance[0] = −1`` and as unknown with all zeros, and
``NavSatFix`` by ``position_covariance_type`` 0. What is used then (the configured covariance,
or an error saying it is missing) is :mod:`roamfree.io.ros_topics`' policy. The orientation
block of a ROS covariance is over roll, pitch, yaw and is converted here to roamfree's
body-axis rotation vector (:func:`roamfree.io.rotations.rpy_covariance_to_body`); a configured
covariance is in roamfree's convention already.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..api import SensorType
from .errors import ReadError
from .rotations import quat_from_xyzw, rpy_covariance_to_body, rpy_from_quat, rpy_rate_matrix

#: roamfree's name of each message type (ROS 1 types, ``pkg/Name``, are read as ``pkg/msg/Name``)
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST_COV = "geometry_msgs/msg/TwistWithCovarianceStamped"
TWIST = "geometry_msgs/msg/TwistStamped"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE = "geometry_msgs/msg/PoseStamped"
IMU = "sensor_msgs/msg/Imu"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
MAGNETIC_FIELD = "sensor_msgs/msg/MagneticField"
JOINT_STATE = "sensor_msgs/msg/JointState"

# A quaternion whose norm is this far from 1 is an error; closer, it is normalized.
_QUAT_NORM_TOL = 1e-2


class Unavailable(Exception):
    """A message that carries no reading (no GNSS fix, a NaN): skipped and counted, with this reason."""


def stamp_seconds(stamp) -> float:
    """Seconds of a ROS time (``sec`` + ``nanosec``; rosbags reads ROS 1 times the same way)."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _vec3(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


def _quat(q, what: str) -> np.ndarray:
    """(w, x, y, z) of a ROS quaternion, normalized; an error if it is not nearly unit."""
    wxyz = quat_from_xyzw([q.x, q.y, q.z, q.w])
    norm = float(np.linalg.norm(wxyz))
    if not abs(norm - 1.0) < _QUAT_NORM_TOL:
        raise ReadError(
            f"{what}: orientation (x y z w) {[q.x, q.y, q.z, q.w]} is not a unit quaternion (norm {norm:.3g})"
        )
    return wxyz / norm


def _ros_covariance(values, n: int) -> tuple[np.ndarray | None, str]:
    """(matrix, '') or (None, why it is not given) for a ROS row-major n×n covariance."""
    c = np.asarray(values, dtype=float).reshape(n, n)
    if c[0, 0] == -1.0:
        return None, "is not provided (covariance[0] = -1)"
    if not np.any(c):
        return None, "is unknown (all zeros)"
    return c, ""


# --- the conversions: message → (z, message covariance or None, why None) ------------------------
#
# A ROS covariance whose orientation block is over roll, pitch, yaw is converted here, so that
# every covariance returned is in roamfree's convention.


def _pose_parts(msg, msgtype: str, what: str):
    if msgtype == POSE:
        pose, cov, why = msg.pose, None, "is not in the message (PoseStamped has none)"
    else:  # Odometry, PoseWithCovarianceStamped
        pose = msg.pose.pose
        cov, why = _ros_covariance(msg.pose.covariance, 6)
    q = _quat(pose.orientation, what)
    if cov is not None:
        # [δp, δθ] = J [δp, δ(rpy)] with δθ = E δ(rpy): J Σ Jᵀ converts the rotation block and
        # the position-rotation cross terms alike
        J = np.eye(6)
        roll, pitch, _ = rpy_from_quat(q)
        J[3:, 3:] = rpy_rate_matrix(roll, pitch)
        cov = J @ cov @ J.T
    return _vec3(pose.position), q, cov, why


def _twist_parts(msg, msgtype: str):
    if msgtype == TWIST:
        return msg.twist, None, "is not in the message (TwistStamped has none)"
    cov, why = _ros_covariance(msg.twist.covariance, 6)
    return msg.twist.twist, cov, why


def _pose_conversion(part: str) -> Callable:
    def convert(msg, msgtype, spec, enu, what):
        p, q, cov, why = _pose_parts(msg, msgtype, what)
        if part == "pose":
            return np.concatenate([p, q]), cov, f"pose covariance {why}"
        if part == "position":
            return p, None if cov is None else cov[:3, :3], f"pose covariance {why}"
        return q, None if cov is None else cov[3:, 3:], f"pose covariance {why}"

    return convert


def _twist_conversion(part: str) -> Callable:
    def convert(msg, msgtype, spec, enu, what):
        twist, cov, why = _twist_parts(msg, msgtype)
        v, w = _vec3(twist.linear), _vec3(twist.angular)
        if part == "twist":
            return np.concatenate([v, w]), cov, f"twist covariance {why}"
        if part == "linear":
            return v, None if cov is None else cov[:3, :3], f"twist covariance {why}"
        return w, None if cov is None else cov[3:, 3:], f"twist covariance {why}"

    return convert


def _imu_gyro(msg, msgtype, spec, enu, what):
    cov, why = _ros_covariance(msg.angular_velocity_covariance, 3)
    return _vec3(msg.angular_velocity), cov, f"angular_velocity_covariance {why}"


def _imu_accel(msg, msgtype, spec, enu, what):
    cov, why = _ros_covariance(msg.linear_acceleration_covariance, 3)
    return _vec3(msg.linear_acceleration), cov, f"linear_acceleration_covariance {why}"


def _imu_orientation(msg, msgtype, spec, enu, what):
    cov, why = _ros_covariance(msg.orientation_covariance, 3)
    o = msg.orientation
    if cov is None and not np.any([o.x, o.y, o.z, o.w]):
        raise ReadError(f"{what}: the IMU gives no orientation (orientation_covariance {why[3:]}, zero quaternion)")
    q = _quat(o, what)
    if cov is not None:
        cov = rpy_covariance_to_body(cov, q)
    return q, cov, f"orientation_covariance {why}"


def _navsat_position(msg, msgtype, spec, enu, what):
    if msg.status.status < 0:
        raise Unavailable("no fix (status < 0)")
    lla = np.array([msg.latitude, msg.longitude, msg.altitude], dtype=float)
    if not np.all(np.isfinite(lla)):
        raise Unavailable("NaN latitude, longitude or altitude")
    z = enu.to_enu(lla[0], lla[1], lla[2])
    kind = int(msg.position_covariance_type)
    c = np.asarray(msg.position_covariance, dtype=float).reshape(3, 3)
    if kind == 0:  # COVARIANCE_TYPE_UNKNOWN
        return z, None, "position_covariance_type is 0 (unknown)"
    if kind == 2:  # COVARIANCE_TYPE_DIAGONAL_KNOWN: only the diagonal is meaningful
        c = np.diag(np.diag(c))
    # 1 APPROXIMATED, 3 KNOWN: the full matrix (ENU at the fix: module geodesy's comment)
    return z, c, ""


def _magnetic_field(msg, msgtype, spec, enu, what):
    cov, why = _ros_covariance(msg.magnetic_field_covariance, 3)
    return _vec3(msg.magnetic_field), cov, f"magnetic_field_covariance {why}"


def _wheel_speeds(msg, msgtype, spec, enu, what):
    names = list(msg.name)
    index = {n: i for i, n in enumerate(names)}
    present = [j for j in spec.joints if j in index]
    if not present:
        raise Unavailable("none of the configured joints in the message")
    if len(present) != len(spec.joints):
        missing = next(j for j in spec.joints if j not in index)
        raise ReadError(f"{what}: no joint '{missing}' in the message (joints: {', '.join(names)})")
    velocity = np.asarray(msg.velocity, dtype=float)
    if velocity.shape[0] != len(names):
        raise ReadError(f"{what}: JointState has {len(names)} names but {velocity.shape[0]} velocities")
    z = velocity[[index[j] for j in spec.joints]]
    if spec.joint_signs is not None:
        z = z * np.asarray(spec.joint_signs, dtype=float)
    return z, None, "covariance is not in the message (JointState has none)"


_T = SensorType
_POSE_OUT = {
    _T.ABSOLUTE_POSE: _pose_conversion("pose"),
    _T.ABSOLUTE_POSITION: _pose_conversion("position"),
    _T.ABSOLUTE_ORIENTATION: _pose_conversion("orientation"),
}
_TWIST_OUT = {
    _T.GENERIC_ODOMETER: _twist_conversion("twist"),
    _T.LINEAR_VELOCITY: _twist_conversion("linear"),
    _T.ANGULAR_VELOCITY: _twist_conversion("angular"),
}
_WHEELS_OUT = {
    _T.DIFF_DRIVE_KINEMATIC: _wheel_speeds,
    _T.SKID_STEER_KINEMATIC: _wheel_speeds,
    _T.OMNIDIRECTIONAL_KINEMATIC: _wheel_speeds,
}

#: message type → {sensor type: conversion}
CONVERSIONS: dict[str, dict[SensorType, Callable]] = {
    ODOMETRY: {**_TWIST_OUT, **_POSE_OUT},
    TWIST_COV: dict(_TWIST_OUT),
    TWIST: dict(_TWIST_OUT),
    POSE_COV: dict(_POSE_OUT),
    POSE: dict(_POSE_OUT),
    IMU: {
        _T.ANGULAR_VELOCITY: _imu_gyro,
        _T.LINEAR_ACCELERATION: _imu_accel,
        _T.ABSOLUTE_ORIENTATION: _imu_orientation,
    },
    NAVSATFIX: {_T.ABSOLUTE_POSITION: _navsat_position},
    MAGNETIC_FIELD: {_T.VECTOR_FIELD: _magnetic_field},
    JOINT_STATE: dict(_WHEELS_OUT),
}

# Dimension of the covariance of each sensor type's reading (None: the number of joints).
COV_DIM = {
    _T.GENERIC_ODOMETER: 6,
    _T.LINEAR_VELOCITY: 3,
    _T.ANGULAR_VELOCITY: 3,
    _T.LINEAR_ACCELERATION: 3,
    _T.ABSOLUTE_POSE: 6,
    _T.ABSOLUTE_POSITION: 3,
    _T.ABSOLUTE_ORIENTATION: 3,
    _T.VECTOR_FIELD: 3,
    _T.DIFF_DRIVE_KINEMATIC: 2,
    _T.SKID_STEER_KINEMATIC: 2,
    _T.OMNIDIRECTIONAL_KINEMATIC: None,
}


def normalize_msgtype(msgtype: str) -> str:
    """``pkg/Name`` (ROS 1) → ``pkg/msg/Name``."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype
