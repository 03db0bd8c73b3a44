"""The live node's NodeSpec from a configuration file (``roamfree-ros2 --config``): the topics,
solver and node options it takes from the file, the refusals, and the Husky configuration run
through the node's rclpy-free tracker on the first minute of the real bag's messages (the bag
read with rosbags, each message handed over as the node's callback would), the tracked pose
against the GPS fixes.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from roamfree.config import ConfigError, node_spec_from_config
from roamfree.config.session import T0_LEAD
from roamfree.io import LocalEnu
from roamfree.ros2 import LiveTracker

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
HUSKY_BAG = Path("robot_localization_bags") / "husky_test1" / "test1.bag"


def _husky_bag() -> Path:
    candidates = [Path(os.environ["ROAMFREE_DATA"])] if os.environ.get("ROAMFREE_DATA") else []
    candidates += [p / "shared" / "data" for p in Path(__file__).resolve().parents[1].parents]
    for c in candidates:
        if (c / HUSKY_BAG).is_file():
            return c / HUSKY_BAG
    pytest.skip(f"{HUSKY_BAG} not found (looked in {', '.join(str(c) for c in candidates)}); set ROAMFREE_DATA")


def test_the_husky_configuration_gives_the_node_its_topics_solver_and_options(tmp_path):
    text = (EXAMPLES / "husky.yaml").read_text()
    config = tmp_path / "husky.yaml"
    config.write_text(text + "\nnode: {publish_at: newest, world_frame: map, qos_depth: 50}\n")
    spec = node_spec_from_config(config)
    assert [(t.topic, t.sensor) for t in spec.topics] == [
        ("/husky_velocity_controller/odom", "Odo"),
        ("/imu/data", "Gyro"),
        ("/imu/data", "Acc"),
        ("/fix", "GPS"),
    ]
    assert spec.message_types["/fix"] == "sensor_msgs/msg/NavSatFix"
    assert (spec.rate, spec.iterations) == (10.0, 5)  # the track: section
    assert (spec.publish_at, spec.world_frame, spec.qos_depth) == ("newest", "map", 50)
    assert spec.base_frame == "base_link"  # not given: the node's default
    problem = spec.make_problem(100.0)
    t0, _ = problem.get_newest_pose()
    assert t0 == pytest.approx(100.0 - T0_LEAD, abs=1e-9)  # so that a master reading at 100 s has a pose
    assert problem.get_parameter("Acc_misalignment") is not None  # placed as the Gyro (same_placement_as)
    assert not problem.is_parameter_fixed("Gyro_misalignment")


def test_a_csv_source_is_refused_in_one_line():
    with pytest.raises(ConfigError) as e:
        node_spec_from_config(EXAMPLES / "woods.yaml")
    msg = str(e.value)
    assert "sensors.Odo" in msg and "odometry.csv" in msg and "live node reads topics" in msg
    assert "\n" not in msg


def _first_course_deg(bag: Path, distance: float = 5.0) -> float:
    """The GPS course (°, ENU) once the fixes have moved ``distance`` m from the first one."""
    from rosbags.highlevel import AnyReader

    enu = LocalEnu(None)
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/fix"]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            p = enu.to_enu(msg.latitude, msg.longitude, msg.altitude)
            if np.hypot(p[0], p[1]) >= distance:
                return float(np.degrees(np.arctan2(p[1], p[0])))
    raise AssertionError("the fixes never move 5 m")


def test_the_husky_configuration_tracks_the_bag_through_the_node(tmp_path):
    """The first 60 s of test1.bag (a shortened segment, to keep the suite fast) through the
    tracker, one estimate per second of bag time, the pose tracked against the GPS fixes (the
    receiver's horizontal σ is 0.8-1.7 m).

    A live node starts from what it is told: the configuration as a calibration would leave it
    (the IMU mount at the README's roll +90°, yaw −90°) and the start heading given
    (``heading_deg``, here the first 5 m of GPS course), as a live node cannot look ahead in the
    log for the course over ground the way a replay does (docs/configuration.md)."""
    from rosbags.highlevel import AnyReader

    bag = _husky_bag()
    text = (EXAMPLES / "husky.yaml").read_text()
    text = text.replace("misalignment: {rpy_deg: [0.0, 0.0, 0.0], fixed: false, tolerance_deg: 2.0}",
                        "misalignment: [90.0, 0.0, -90.0]")  # fmt: skip
    text = text.replace("course_distance: 5.0", f"heading_deg: {_first_course_deg(bag):.1f}")
    config = tmp_path / "husky_live.yaml"
    config.write_text(text)
    spec = node_spec_from_config(config)
    tracker = LiveTracker(spec, dict(spec.message_types))
    enu = LocalEnu(None)  # the fixes in the same local frame as the node's (origin: the first fix)
    fixes, poses = [], []
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic in spec.message_types]
        t_start = next_step = None
        for connection, receive_ns, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            tracker.on_message(connection.topic, msg, receive_ns)
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            t_start = t if t_start is None else t_start
            next_step = t_start + 1.0 if next_step is None else next_step
            if connection.topic == "/fix":
                fixes.append((t, enu.to_enu(msg.latitude, msg.longitude, msg.altitude)))
            if t >= next_step:
                estimate = tracker.step()
                if estimate is not None:
                    poses.append((estimate.t, np.asarray(estimate.pose)[:3]))
                next_step += 1.0
            if t > t_start + 60.0:
                break
    for tally in tracker.tallies:  # every message became a reading (none skipped or refused)
        assert tally.messages == tally.readings > 0 and tally.errors == 0, tally
    assert len(poses) > 50
    fix_t = np.array([f[0] for f in fixes])
    fix_p = np.array([f[1] for f in fixes])
    # no lever arm configured for the antenna: pose position vs the fix nearest in time
    errors = [np.linalg.norm(p[:2] - fix_p[np.argmin(np.abs(fix_t - t)), :2]) for t, p in poses]
    rms = float(np.sqrt(np.mean(np.square(errors))))
    assert rms < 3.0, rms  # about 2σ of the receiver's horizontal noise
