"""The ROS 2 node's parts that need no ROS: the tracker (messages → readings, counts, estimates),
the twist and covariance conversions of the published messages, and that importing roamfree
does not import rclpy. Messages are plain namespaces with the ROS field names (the conversions
read attributes only)."""

from __future__ import annotations

import math
import subprocess
import sys
from types import SimpleNamespace as NS

import numpy as np
import pytest
import roamfree as rf
from roamfree.io import TopicSpec
from roamfree.io.ros_messages import POSE_COV, _pose_parts
from roamfree.ros2 import LiveTracker, NodeSpec
from roamfree.ros2.messages import pose_covariance_to_ros, stamp_parts
from roamfree.ros2.tracker import body_twist

T0 = 1000.0


def _stamp(t):
    sec, ns = stamp_parts(t)
    return NS(sec=sec, nanosec=ns)


def _joint_state(t, wl, wr):
    return NS(header=NS(stamp=_stamp(t), frame_id="base_link"), name=["l", "r"], velocity=[wl, wr])


def _fix_enu(t, enu, status=0):
    return NS(header=NS(stamp=_stamp(t), frame_id="gps"), p=enu, status=NS(status=status))


def _spec(**kw):
    def make(t0):
        RF = rf.FusionProblem(fixed_lag_length=2.0, t0=t0, keep_history=False)
        RF.add_sensor("Odo", rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
        RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.1], fixed=True)
        RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.5], fixed=True)
        RF.add_sensor("Pose", rf.SensorType.ABSOLUTE_POSE)
        return RF

    topics = [
        TopicSpec("/joints", "Odo", "DIFF_DRIVE_KINEMATIC", covariance=[1e-4, 1e-4], joints=("l", "r")),
        TopicSpec("/pose", "Pose", "ABSOLUTE_POSE"),
    ]
    return NodeSpec(make_problem=make, topics=topics, **kw)


def _pose_msg(t, p, cov_diag):
    cov = np.zeros(36)
    cov[::7] = cov_diag
    return NS(
        header=NS(stamp=_stamp(t), frame_id="world"),
        pose=NS(
            pose=NS(position=NS(x=p[0], y=p[1], z=p[2]), orientation=NS(x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=cov,
        ),
    )


TYPES = {"/joints": "sensor_msgs/msg/JointState", "/pose": "geometry_msgs/msg/PoseWithCovarianceStamped"}


def test_every_message_is_accounted_for():
    tr = LiveTracker(_spec(), TYPES)
    assert tr.problem is None and tr.step() is None  # nothing before the first reading
    # straight ahead at 1 m/s (r = 0.1: 10 rad/s per wheel), 10 Hz, for 3 s
    for k in range(1, 31):
        tr.on_message("/joints", _joint_state(T0 + 0.1 * k, 10.0, 10.0))
        if k % 5 == 0:
            tr.on_message("/pose", _pose_msg(T0 + 0.1 * k, [0.1 * k, 0.0, 0.0], [1e-4] * 3 + [1e-4] * 3))
    assert tr.problem is not None  # made at the first reading, t0 = its stamp
    assert tr.step() is not None  # the window moves at an estimate
    tr.on_message("/pose", _pose_msg(T0 + 0.2, [0.2, 0, 0], [1e-4] * 6))  # older than the 2 s window
    tr.on_message("/joints", NS(header=NS(stamp=_stamp(T0 + 3.1)), name=["x"], velocity=[1.0]))  # other joints
    tr.on_message("/joints", _joint_state(T0 + 3.2, 10.0, float("nan")))  # refused by the problem
    tr.on_message("/pose", _pose_msg(T0 + 3.0, [3.0, 0, 0], [0.0] * 6))  # no covariance, none configured
    odo, pose = tr.tallies
    assert (odo.messages, odo.readings, sum(odo.skipped.values()), odo.errors) == (32, 30, 1, 1)
    # the first encoder reading is at t0 itself: a master reading must be newer than the newest pose
    assert odo.rejected == {"MASTER_NOT_NEWER": 1} and odo.attached + odo.waiting == 29
    assert "z" in odo.last_error or "finite" in odo.last_error
    assert (pose.messages, pose.readings, pose.errors) == (8, 7, 1)
    assert pose.rejected == {"OLDER_THAN_WINDOW": 1} and pose.attached == 6
    assert "covariance" in pose.last_error
    est = tr.step()
    assert est is not None and not est.predicted and est.t == pytest.approx(T0 + 3.0)
    # the poses say 1 m/s along x: the estimate agrees with them within their 1 cm σ
    assert np.allclose(est.pose[:3], [2.9, 0.0, 0.0], atol=0.03)
    assert est.twist is not None and est.twist[0] == pytest.approx(1.0, abs=0.05)
    assert est.covariance.shape == (6, 6)


def test_predict_to_now_and_runtime_switches():
    tr = LiveTracker(_spec(t0=T0, publish_at="now"), TYPES)
    tr.set_parameter_fixed("Odo_r", False)
    tr.set_sensor_enabled("Pose", False)
    assert tr.problem.is_parameter_fixed("Odo_r") is False
    for k in range(1, 11):
        tr.on_message("/joints", _joint_state(T0 + 0.1 * k, 10.0, 10.0))
    tr.set_parameter_fixed("Odo_r", True)
    est = tr.step(clock=lambda: T0 + 1.5)
    # 1 m/s from the newest pose at T0 + 1.0: 0.5 m further (kinematic prediction)
    assert est.predicted and est.t == T0 + 1.5 and est.newest_t == pytest.approx(T0 + 1.0)
    assert est.pose[0] == pytest.approx(1.5, abs=1e-6)
    assert tr.problem.is_parameter_fixed("Odo_r") and not tr.sensor_enabled("Pose")


def test_body_twist_of_a_constant_twist():
    v, w, dt = np.array([0.7, 0.1, 0.0]), np.array([0.0, 0.05, 0.4]), 0.02
    x0 = np.array([1.0, 2.0, 0.0, *rf.sim.quat_exp(np.array([0.1, -0.2, 0.3]))])
    # exact constant-twist motion to first order in dt: p1 = p0 + R0 v dt, q1 = q0 exp(w dt)
    R0 = rf.sim.quat_to_rot(x0[3:])
    x1 = np.concatenate([x0[:3] + R0 @ v * dt, rf.sim.quat_mul(x0[3:], rf.sim.quat_exp(w * dt))])
    assert np.allclose(body_twist(0.0, x0, dt, x1), np.concatenate([v, w]), atol=1e-12)


@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.3), (0.2, -0.4, 2.0), (-1.0, 1.2, -2.5)])
def test_pose_covariance_round_trips_through_the_bag_reader(rpy):
    """Our ROS covariance, read back by roamfree.io (which reads ROS's roll-pitch-yaw convention),
    is the covariance we started from: the two conversions are inverse."""
    rng = np.random.default_rng(1)
    A = rng.normal(size=(6, 6))
    cov = A @ A.T + 0.1 * np.eye(6)
    q = rf.rpy_degrees_to_quaternion(*(math.degrees(a) for a in rpy))
    ros = pose_covariance_to_ros(cov, q)
    msg = NS(
        pose=NS(
            pose=NS(position=NS(x=0.0, y=0.0, z=0.0), orientation=NS(w=q[0], x=q[1], y=q[2], z=q[3])),
            covariance=ros.reshape(36),
        )
    )
    _, _, back, _ = _pose_parts(msg, POSE_COV, "test")
    assert np.allclose(back, cov, atol=1e-12)


def test_stamp_parts():
    assert stamp_parts(1.5) == (1, 500_000_000)
    assert stamp_parts(1797314138.25) == (1797314138, 250_000_000)  # exact in binary at 1.8e9 s
    assert stamp_parts(2.9999999999) == (3, 0)
    assert stamp_parts(-0.25) == (-1, 750_000_000)


def test_node_spec_refuses_bad_options():
    with pytest.raises(ValueError, match="publish_at"):
        _spec(publish_at="later")
    with pytest.raises(ValueError, match="rate"):
        _spec(rate=0.0)
    with pytest.raises(ValueError, match="no topics"):
        NodeSpec(make_problem=lambda t0: None, topics=[])


def test_importing_roamfree_does_not_import_rclpy():
    code = "import sys, roamfree, roamfree.ros2, roamfree.ros2.node; assert 'rclpy' not in sys.modules"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
