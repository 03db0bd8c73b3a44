"""Publisher process of the ROS 2 integration test: replays the simulated log of
tests/ros2/diffdrive.py on real topics with real message types, in real time from T0.

* ``/wheels/joint_states`` (sensor_msgs/JointState): [ω_left, ω_right] at 50 Hz;
* ``/imu/data`` (sensor_msgs/Imu): angular velocity with its covariance at 50 Hz, no
  orientation or acceleration (``covariance[0] = -1``, REP 145);
* ``/gps/fix`` (sensor_msgs/NavSatFix): the antenna's ENU position as latitude, longitude,
  altitude at 5 Hz (diagonal covariance), each published ``GPS_LATENCY`` after its stamp, so
  it arrives after newer encoder and gyro messages (out of order). Besides: ``--stale`` fixes
  re-published ``STALE_AGE`` s after their stamp (older than the node's window: rejected by the
  smoother) and one fix without a fix (``status = -1``: skipped by the conversion).

Waits until the node's subscriptions match all three publishers, then until T0, and fails if
that is not before T0. Writes what it sent (per topic, and the stale and no-fix counts) as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import diffdrive as dd
import numpy as np
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from roamfree.io import GeodeticPoint, enu_to_geodetic
from roamfree.ros2.messages import set_stamp
from sensor_msgs.msg import Imu, JointState, NavSatFix


def events(start: float, stale: int):
    """(publish time, stamp, topic, kind, values) of the whole log, in publication order."""
    sc = dd.scenario(start)
    enc = sc.encoders(std=dd.ENCODER_STD)
    gyro = sc.gyroscope(rate=50.0, std=dd.GYRO_STD)
    gps = sc.gps(rate=dd.GPS_RATE, displacement=dd.GPS_LEVER_ARM, std=dd.GPS_STD)
    lla = enu_to_geodetic(gps.z, GeodeticPoint(*dd.ENU_ORIGIN))
    out = []
    for t, z in zip(enc.t, enc.z):
        out.append((t, t, dd.TOPIC_ENCODERS, "wheels", z))
    for t, z in zip(gyro.t, gyro.z):
        out.append((t, t, dd.TOPIC_IMU, "gyro", z))
    for t, p in zip(gps.t, lla):
        out.append((t + dd.GPS_LATENCY, t, dd.TOPIC_GPS, "fix", p))
    # stale fixes: spread over the second half of the run
    picks = np.linspace(len(gps.t) * 0.5, len(gps.t) - 1 - dd.STALE_AGE * dd.GPS_RATE, stale).astype(int)
    for i in picks:
        out.append((gps.t[i] + dd.STALE_AGE, gps.t[i], dd.TOPIC_GPS, "fix", lla[i]))
    # one message without a fix, a quarter in
    i = len(gps.t) // 4
    out.append((gps.t[i] + 0.01, gps.t[i] + 0.01, dd.TOPIC_GPS, "nofix", lla[i]))
    out.sort(key=lambda e: e[0])  # stable: at equal times the encoders (the master) come first
    return out, gyro.cov[0, 0]


def message(kind: str, stamp: float, values, gyro_var: float):
    if kind == "wheels":
        msg = JointState()
        msg.name = list(dd.JOINTS)
        msg.velocity = [float(v) for v in values]
        msg.header.frame_id = "base_link"
    elif kind == "gyro":
        msg = Imu()
        msg.header.frame_id = "base_link"
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = (float(v) for v in values)
        msg.angular_velocity_covariance = [gyro_var, 0.0, 0.0, 0.0, gyro_var, 0.0, 0.0, 0.0, gyro_var]
        msg.orientation_covariance[0] = -1.0
        msg.linear_acceleration_covariance[0] = -1.0
    else:
        msg = NavSatFix()
        msg.header.frame_id = "gps"
        msg.status.status = -1 if kind == "nofix" else 0
        msg.latitude, msg.longitude, msg.altitude = (float(v) for v in values)
        var = dd.GPS_STD**2
        msg.position_covariance = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, var]
        msg.position_covariance_type = NavSatFix.COVARIANCE_TYPE_DIAGONAL_KNOWN
    set_stamp(msg.header, stamp)
    return msg


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    parser.add_argument("--stale", type=int, default=3)
    parser.add_argument("--match-timeout", type=float, default=60.0)
    args = parser.parse_args()
    start = dd.t0()
    log, gyro_var = events(start, args.stale)
    rclpy.init()
    node = rclpy.create_node("replay")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    types = {dd.TOPIC_ENCODERS: JointState, dd.TOPIC_IMU: Imu, dd.TOPIC_GPS: NavSatFix}
    pubs = {topic: node.create_publisher(cls, topic, qos) for topic, cls in types.items()}
    deadline = time.time() + args.match_timeout
    while any(p.get_subscription_count() == 0 for p in pubs.values()):
        if time.time() > deadline:
            print("replay: the node's subscriptions did not match in time", file=sys.stderr)
            return 2
        time.sleep(0.05)
    late = time.time() - start
    if late > 0:
        print(f"replay: matched {late:.2f} s after T0: startup too slow for the test's allowance", file=sys.stderr)
        return 3
    time.sleep(max(0.0, start - time.time()))
    sent = {topic: 0 for topic in types}
    for when, stamp, topic, kind, values in log:
        delay = when - time.time()
        if delay > 0:
            time.sleep(delay)
        pubs[topic].publish(message(kind, stamp, values, gyro_var))
        sent[topic] += 1
    # let reliable delivery drain before the publishers go
    time.sleep(1.0)
    behind = max(0.0, time.time() - log[-1][0] - 1.0)
    with open(args.out, "w") as f:
        json.dump({"sent": sent, "stale": args.stale, "nofix": 1, "t0": start, "end_lag": behind}, f)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
