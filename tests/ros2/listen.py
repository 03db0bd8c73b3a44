"""Subscriber process of the ROS 2 integration test: what a robot's other nodes would see.

Subscribes to ``/tf`` (tf2_msgs/TFMessage), the node's odometry (nav_msgs/Odometry), parameters
and counts (diagnostic_msgs/DiagnosticArray), recording each message with its receive time.
Through the node's parameter service it fixes ``Odo_r`` at ``--fix-at`` s after T0 (and checks
that a sensor that does not exist is refused), as ``ros2 param set`` would. On SIGINT it writes
everything as JSON (``--out``); it checks nothing itself: the test does.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

import diffdrive as dd
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.signals import SignalHandlerOptions
from tf2_msgs.msg import TFMessage


def seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def diagnostics(msg) -> dict:
    return {
        s.name: {"message": s.message, "level": int(s.level[0]), **{kv.key: kv.value for kv in s.values}}
        for s in msg.status
    }


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    parser.add_argument("--node", default="roamfree")
    parser.add_argument("--fix-at", type=float, default=25.0)
    args = parser.parse_args()
    start = dd.t0()
    # this process's own SIGINT handling writes the record; rclpy's would end the spin first
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("listener")
    record = {"tf": [], "odometry": [], "parameters": [], "counts": None, "set_parameters": []}
    lock = threading.Lock()

    def on_tf(msg):
        now = time.time()
        with lock:
            for tr in msg.transforms:
                t, r = tr.transform.translation, tr.transform.rotation
                record["tf"].append(
                    [
                        now,
                        seconds(tr.header.stamp),
                        tr.header.frame_id,
                        tr.child_frame_id,
                        t.x,
                        t.y,
                        t.z,
                        r.w,
                        r.x,
                        r.y,
                        r.z,
                    ]
                )

    def on_odometry(msg):
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        tw = msg.twist.twist
        with lock:
            record["odometry"].append(
                {
                    "received": time.time(),
                    "t": seconds(msg.header.stamp),
                    "frames": [msg.header.frame_id, msg.child_frame_id],
                    "pose": [p.x, p.y, p.z, o.w, o.x, o.y, o.z],
                    "covariance": list(msg.pose.covariance),
                    "twist": [tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z],
                }
            )

    def on_parameters(msg):
        with lock:
            record["parameters"].append({"received": time.time(), "t": seconds(msg.header.stamp), **diagnostics(msg)})

    def on_counts(msg):
        with lock:
            record["counts"] = {"received": time.time(), **diagnostics(msg)}

    ns = f"/{args.node}"
    node.create_subscription(TFMessage, "/tf", on_tf, 1000)
    node.create_subscription(Odometry, f"{ns}/odometry", on_odometry, 1000)
    node.create_subscription(DiagnosticArray, f"{ns}/parameters", on_parameters, 100)
    node.create_subscription(DiagnosticArray, f"{ns}/counts", on_counts, 100)
    client = node.create_client(SetParameters, f"{ns}/set_parameters")

    def set_bool(name: str, value: bool):
        request = SetParameters.Request()
        request.parameters = [
            Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value))
        ]
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
        result = future.result()
        entry = {"name": name, "value": value, "when": time.time() - start}
        if result is None:
            entry.update(successful=False, reason="no answer")
        else:
            entry.update(successful=result.results[0].successful, reason=result.results[0].reason)
        record["set_parameters"].append(entry)

    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    fixed = False
    while not stop.is_set():
        rclpy.spin_once(node, timeout_sec=0.05)
        if not fixed and time.time() > start + args.fix_at:
            fixed = True
            set_bool("parameters.Odo_r.fixed", True)
            set_bool("sensors.NoSuchSensor.enabled", False)
    with lock, open(args.out, "w") as f:
        json.dump(record, f)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
