"""roamfree's estimates → the ROS 2 messages the node publishes.

* the transform W → O: ``geometry_msgs/TransformStamped`` (``header.frame_id`` = world,
  ``child_frame_id`` = base_link; translation = p, rotation = q), sent on ``/tf`` in a
  ``tf2_msgs/TFMessage``;
* ``nav_msgs/Odometry``: the same pose, its covariance, and the body twist (in
  ``child_frame_id``, REP 105);
* the calibrated parameters and the per-topic counts: ``diagnostic_msgs/DiagnosticArray``, one
  ``DiagnosticStatus`` per parameter (or per topic and sensor) whose ``values`` are key/value
  strings. Numbers are written in Python's shortest round-trip form (``repr``), so that a
  reader gets the same float64 back; the message type is in the standard ``diagnostic_msgs``
  package (a wheel on the package index, and part of every ROS 2 installation), which
  diagnostic tools (``rqt_robot_monitor``, aggregators) display as they are.

Quaternions: roamfree's (w, x, y, z) become ROS's (x, y, z, w) here. Covariances: roamfree's
pose covariance is over ``[δp (W), δθ (O)]`` of ``[p + δp, q ⊗ exp(δθ)]``; ROS's
``PoseWithCovariance`` is over x, y, z and the fixed-axis roll, pitch, yaw (the convention
:mod:`roamfree.io.ros_messages` reads), so the rotation rows and columns are mapped back with
``δ(rpy) = E⁻¹ δθ`` (:func:`roamfree.io.rotations.rpy_rate_matrix`; singular at pitch = ±90°,
where the covariance is marked as not provided, ``covariance[0] = −1``). The twist's
covariance is not estimated and is marked as not provided the same way.

Stamps: seconds as float64 ↔ ``builtin_interfaces/Time`` (``sec``, ``nanosec``), rounded to the
nearest nanosecond.
"""

from __future__ import annotations

import math

import numpy as np

from ..io.rotations import rpy_from_quat, rpy_rate_matrix
from .tracker import Estimate, TopicTally


def stamp_parts(t: float) -> tuple[int, int]:
    """(sec, nanosec) of a time in seconds, rounded to the nearest nanosecond."""
    sec = math.floor(t)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return int(sec), nanosec


def set_stamp(header, t: float) -> None:
    header.stamp.sec, header.stamp.nanosec = stamp_parts(t)


def pose_covariance_to_ros(cov: np.ndarray, q: np.ndarray) -> np.ndarray | None:
    """roamfree's 6×6 ``[δp, δθ]`` covariance at orientation ``q`` (w, x, y, z) as ROS's 6×6 over
    (x, y, z, roll, pitch, yaw); ``None`` at gimbal lock (module comment)."""
    roll, pitch, _ = rpy_from_quat(q)
    if abs(math.cos(pitch)) < 1e-6:
        return None
    J = np.eye(6)
    J[3:, 3:] = np.linalg.inv(rpy_rate_matrix(roll, pitch))
    out = J @ cov @ J.T
    return 0.5 * (out + out.T)


def transform_stamped(estimate: Estimate, world: str, base: str):
    """``geometry_msgs/TransformStamped`` of W → O at the estimate's time."""
    from geometry_msgs.msg import TransformStamped

    msg = TransformStamped()
    set_stamp(msg.header, estimate.t)
    msg.header.frame_id = world
    msg.child_frame_id = base
    p, q = estimate.pose[:3], estimate.pose[3:]
    tr, rot = msg.transform.translation, msg.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in p)
    rot.w, rot.x, rot.y, rot.z = (float(v) for v in q)
    return msg


def odometry(estimate: Estimate, world: str, base: str):
    """``nav_msgs/Odometry`` of the estimate (module comment for its covariances)."""
    from nav_msgs.msg import Odometry

    msg = Odometry()
    set_stamp(msg.header, estimate.t)
    msg.header.frame_id = world
    msg.child_frame_id = base
    pose = msg.pose.pose
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in estimate.pose[:3])
    o = pose.orientation
    o.w, o.x, o.y, o.z = (float(v) for v in estimate.pose[3:])
    ros_cov = None if estimate.covariance is None else pose_covariance_to_ros(estimate.covariance, estimate.pose[3:])
    if ros_cov is None:
        not_provided = np.zeros(36)
        not_provided[0] = -1.0
        msg.pose.covariance = not_provided
    else:
        msg.pose.covariance = ros_cov.reshape(36)
    if estimate.twist is not None:
        tw = msg.twist.twist
        tw.linear.x, tw.linear.y, tw.linear.z = (float(v) for v in estimate.twist[:3])
        tw.angular.x, tw.angular.y, tw.angular.z = (float(v) for v in estimate.twist[3:])
    twist_cov = np.zeros(36)
    twist_cov[0] = -1.0
    msg.twist.covariance = twist_cov
    return msg


def _status(name: str, hardware_id: str, message: str, values: dict[str, str], level: int = 0):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    status = DiagnosticStatus()
    status.level = bytes([level]) if isinstance(DiagnosticStatus.OK, bytes) else level
    status.name, status.hardware_id, status.message = name, hardware_id, message
    status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    return status


def parameters_array(t: float, parameters, node_name: str):
    """``diagnostic_msgs/DiagnosticArray``: per parameter, ``name`` = the parameter's name,
    ``message`` = ``'fixed'`` or ``'estimated'``, values ``value[i]`` and (when known)
    ``sigma[i]``, the marginal standard deviation, for each component i."""
    from diagnostic_msgs.msg import DiagnosticArray

    msg = DiagnosticArray()
    set_stamp(msg.header, t)
    for name, value, fixed, sigma in parameters:
        values = {f"value[{i}]": repr(float(v)) for i, v in enumerate(value)}
        if sigma is not None:
            values.update({f"sigma[{i}]": repr(float(s)) for i, s in enumerate(sigma)})
        msg.status.append(_status(name, node_name, "fixed" if fixed else "estimated", values))
    return msg


def counts_array(t: float, tallies: list[TopicTally], core_counts: dict, enabled: dict, node_name: str):
    """``diagnostic_msgs/DiagnosticArray``: per configured topic and sensor (``name`` =
    ``sensor@topic``), the node's tally (``messages``, ``readings``, ``skipped``, ``errors``,
    ``attached``, ``waiting``, ``rejected``, ``rejected.<REASON>``, ``skipped.<reason>``) and the
    problem's totals for the sensor now (``problem.attached``, ``problem.waiting``,
    ``problem.rejected``: a reading that waited and was then attached moves from one to the
    other); ``message`` = ``'enabled'`` / ``'disabled'``; level WARN when there were errors."""
    from diagnostic_msgs.msg import DiagnosticArray

    msg = DiagnosticArray()
    set_stamp(msg.header, t)
    for tally in tallies:
        values = {
            "messages": str(tally.messages),
            "readings": str(tally.readings),
            "skipped": str(sum(tally.skipped.values())),
            "errors": str(tally.errors),
            "attached": str(tally.attached),
            "waiting": str(tally.waiting),
            "rejected": str(sum(tally.rejected.values())),
        }
        values.update({f"rejected.{r}": str(n) for r, n in sorted(tally.rejected.items())})
        values.update({f"skipped.{r}": str(n) for r, n in sorted(tally.skipped.items())})
        core = core_counts.get(tally.sensor)
        if core is not None:
            values["problem.attached"] = str(core["attached"])
            values["problem.waiting"] = str(core["waiting"])
            values["problem.rejected"] = str(core["rejected"])
        if tally.last_error:
            values["last_error"] = tally.last_error
        state = "enabled" if enabled.get(tally.sensor, True) else "disabled"
        msg.status.append(_status(f"{tally.sensor}@{tally.topic}", node_name, state, values, 1 if tally.errors else 0))
    return msg


def read_diagnostic_values(status) -> dict[str, str]:
    """The key/value pairs of a ``DiagnosticStatus`` as a dict (for listeners and tests)."""
    return {kv.key: kv.value for kv in status.values}
