"""ROS bag readers: small bags of every format written with rosbags' own writers (real files,
real message types), read back through roamfree.io.BagReader, and the conversions checked
against values computed by hand from the messages written.

Formats: ROS 1 ``.bag``, ROS 2 sqlite3 (``.db3``) and MCAP, each read as a bare storage file and
the ROS 2 ones also as a bag directory (with metadata.yaml).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from roamfree.io import BagReader, LocalEnu, ReadError, TopicSpec, bag_topics

rosbags = pytest.importorskip("rosbags", reason="rosbags is a runtime dependency: pip install rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin  # noqa: E402
from rosbags.rosbag2 import Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3


class Messages:
    """Builds standard messages with the right type store (ROS 1 headers have a ``seq``)."""

    def __init__(self, ros1: bool):
        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)

    def T(self, name: str):
        return self.store.types[name]

    def header(self, t: float, frame: str):
        Time = self.T("builtin_interfaces/msg/Time")
        sec = math.floor(t)
        stamp = Time(sec=sec, nanosec=round((t - sec) * 1e9))
        H = self.T("std_msgs/msg/Header")
        return H(seq=0, stamp=stamp, frame_id=frame) if self.ros1 else H(stamp=stamp, frame_id=frame)

    def vec3(self, v):
        return self.T("geometry_msgs/msg/Vector3")(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quat_xyzw(self, q):
        return self.T("geometry_msgs/msg/Quaternion")(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def pose(self, p, q_xyzw):
        point = self.T("geometry_msgs/msg/Point")(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        return self.T("geometry_msgs/msg/Pose")(position=point, orientation=self.quat_xyzw(q_xyzw))

    def twist(self, v, w):
        return self.T("geometry_msgs/msg/Twist")(linear=self.vec3(v), angular=self.vec3(w))

    def odometry(self, t, p, q_xyzw, pose_cov, v, w, twist_cov, frame="odom", child="base_link"):
        PoseC = self.T("geometry_msgs/msg/PoseWithCovariance")
        TwistC = self.T("geometry_msgs/msg/TwistWithCovariance")
        return self.T("nav_msgs/msg/Odometry")(
            header=self.header(t, frame),
            child_frame_id=child,
            pose=PoseC(pose=self.pose(p, q_xyzw), covariance=np.asarray(pose_cov, float).ravel()),
            twist=TwistC(twist=self.twist(v, w), covariance=np.asarray(twist_cov, float).ravel()),
        )

    def imu(self, t, q_xyzw, q_cov, w, w_cov, a, a_cov, frame="imu_link"):
        return self.T("sensor_msgs/msg/Imu")(
            header=self.header(t, frame),
            orientation=self.quat_xyzw(q_xyzw),
            orientation_covariance=np.asarray(q_cov, float).ravel(),
            angular_velocity=self.vec3(w),
            angular_velocity_covariance=np.asarray(w_cov, float).ravel(),
            linear_acceleration=self.vec3(a),
            linear_acceleration_covariance=np.asarray(a_cov, float).ravel(),
        )

    def navsat(self, t, status, lat, lon, alt, cov, cov_type, frame="gps"):
        Status = self.T("sensor_msgs/msg/NavSatStatus")
        return self.T("sensor_msgs/msg/NavSatFix")(
            header=self.header(t, frame),
            status=Status(status=status, service=1),
            latitude=lat,
            longitude=lon,
            altitude=alt,
            position_covariance=np.asarray(cov, float).ravel(),
            position_covariance_type=cov_type,
        )

    def twist_stamped_cov(self, t, v, w, cov, frame="base_link"):
        TwistC = self.T("geometry_msgs/msg/TwistWithCovariance")
        return self.T("geometry_msgs/msg/TwistWithCovarianceStamped")(
            header=self.header(t, frame),
            twist=TwistC(twist=self.twist(v, w), covariance=np.asarray(cov, float).ravel()),
        )

    def pose_stamped_cov(self, t, p, q_xyzw, cov, frame="map"):
        PoseC = self.T("geometry_msgs/msg/PoseWithCovariance")
        return self.T("geometry_msgs/msg/PoseWithCovarianceStamped")(
            header=self.header(t, frame),
            pose=PoseC(pose=self.pose(p, q_xyzw), covariance=np.asarray(cov, float).ravel()),
        )

    def magnetic(self, t, b, cov, frame="mag"):
        return self.T("sensor_msgs/msg/MagneticField")(
            header=self.header(t, frame),
            magnetic_field=self.vec3(b),
            magnetic_field_covariance=np.asarray(cov, float).ravel(),
        )

    def joints(self, t, names, velocity):
        return self.T("sensor_msgs/msg/JointState")(
            header=self.header(t, ""),
            name=list(names),
            position=np.zeros(len(names)),
            velocity=np.asarray(velocity, float),
            effort=np.zeros(0),
        )


FORMATS = ["ros1", "db3", "mcap", "db3-dir", "mcap-dir"]


def write_bag(tmp_path: Path, fmt: str, messages: list[tuple[str, str, float, object]]) -> Path:
    """Write ``(topic, msgtype, receive time s, message)`` in the given order; returns the path
    to give the reader (the .bag, the storage file, or the ROS 2 directory)."""
    ros1 = fmt == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        path = tmp_path / "test.bag"
        writer = Writer1(path)
    else:
        path = tmp_path / "bag2"
        plugin = StoragePlugin.MCAP if fmt.startswith("mcap") else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    connections: dict[str, object] = {}
    with writer:
        for topic, msgtype, t_receive, msg in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            raw = store.serialize_ros1(msg, msgtype) if ros1 else store.serialize_cdr(msg, msgtype)
            writer.write(connections[topic], int(round(t_receive * 1e9)), raw)
    if ros1 or fmt.endswith("-dir"):
        return path
    files = sorted(path.glob("*.mcap" if fmt.startswith("mcap") else "*.db3"))
    assert len(files) == 1, f"expected one storage file in {path}, found {files}"
    return files[0]


def spd(n: int, seed: int) -> np.ndarray:
    """A symmetric positive definite n×n matrix with distinct, non-zero off-diagonal terms."""
    A = np.random.default_rng(seed).normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def read_all(path, specs, **kw):
    reader = BagReader(path, specs, **kw)
    return reader, list(reader.readings())


# --- nav_msgs/Odometry ------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_odometry_twist_and_pose(tmp_path, fmt):
    M = Messages(fmt == "ros1")
    yaw = 0.5
    q_xyzw = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]
    pose_cov, twist_cov = spd(6, 1), spd(6, 2)
    msgs = [
        (
            "/odom",
            "nav_msgs/msg/Odometry",
            10.05 + 0.1 * k,
            M.odometry(
                10.0 + 0.1 * k, [1.0 + k, 2.0, 0.0], q_xyzw, pose_cov, [0.5, 0.0, 0.0], [0.0, 0.0, 0.3], twist_cov
            ),
        )
        for k in range(3)
    ]
    path = write_bag(tmp_path, fmt, msgs)
    reader, readings = read_all(
        path, [TopicSpec("/odom", "Odo", "GENERIC_ODOMETER"), TopicSpec("/odom", "Pose", "ABSOLUTE_POSE")]
    )
    odo = [r for r in readings if r.sensor == "Odo"]
    pose = [r for r in readings if r.sensor == "Pose"]
    assert [r.t for r in odo] == pytest.approx([10.0, 10.1, 10.2], abs=1e-9)  # header stamps, not receive times
    np.testing.assert_array_equal(odo[0].z, [0.5, 0, 0, 0, 0, 0.3])
    np.testing.assert_allclose(odo[0].cov, twist_cov, rtol=1e-15)  # same order x y z rotX rotY rotZ
    # ROS (x y z w) -> roamfree (w x y z)
    np.testing.assert_allclose(pose[2].z, [3.0, 2.0, 0.0, math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)], atol=1e-15)
    # level attitude: the roll/pitch/yaw covariance is the body rotation vector's (E = I)
    np.testing.assert_allclose(pose[0].cov, pose_cov, atol=1e-12)
    assert reader.counts["Odo"].messages == 3 and reader.counts["Odo"].readings == 3
    assert reader.counts["Odo"].frames == {"frame_id": "odom", "child_frame_id": "base_link"}
    # equal stamps: the order of the topic list (Odo before Pose)
    assert [r.sensor for r in readings] == ["Odo", "Pose"] * 3


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_pose_covariance_of_a_rolled_body(tmp_path, fmt):
    """Roll 90°: a yaw (world z) uncertainty is about the body's y axis. With E(roll=90°) =
    [[1,0,0],[0,0,1],[0,-1,0]], Σ_rpy = diag(a, b, c) becomes diag(a, c, b); position terms
    stay, and a position-yaw cross term moves to position-body-y."""
    M = Messages(fmt == "ros1")
    s = math.sqrt(0.5)
    q_xyzw = [s, 0.0, 0.0, s]  # roll +90°
    cov = np.diag([1.0, 2.0, 3.0, 0.01, 0.02, 0.03])
    cov[0, 5] = cov[5, 0] = 0.05  # x with yaw
    path = write_bag(
        tmp_path,
        fmt,
        [
            (
                "/pose",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                1.0,
                M.pose_stamped_cov(1.0, [1, 2, 3], q_xyzw, cov),
            )
        ],
    )
    _, (r,) = read_all(path, [TopicSpec("/pose", "P", "ABSOLUTE_POSE")])
    expected = np.diag([1.0, 2.0, 3.0, 0.01, 0.03, 0.02])
    expected[0, 4] = expected[4, 0] = 0.05
    np.testing.assert_allclose(r.z, [1, 2, 3, s, s, 0, 0], atol=1e-15)
    np.testing.assert_allclose(r.cov, expected, atol=1e-12)


# --- sensor_msgs/Imu --------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_imu_gyro_accel_orientation(tmp_path, fmt):
    M = Messages(fmt == "ros1")
    q_xyzw = [0.0, 0.0, 0.0, 1.0]
    w_cov, a_cov, q_cov = spd(3, 3), spd(3, 4), spd(3, 5)
    msg = M.imu(5.0, q_xyzw, q_cov, [0.1, -0.2, 0.3], w_cov, [0.0, 0.1, 9.8], a_cov)
    path = write_bag(tmp_path, fmt, [("/imu", "sensor_msgs/msg/Imu", 5.01, msg)])
    _, readings = read_all(
        path,
        [
            TopicSpec("/imu", "Gyro", "ANGULAR_VELOCITY"),
            TopicSpec("/imu", "Acc", "LINEAR_ACCELERATION"),
            TopicSpec("/imu", "AHRS", "ABSOLUTE_ORIENTATION"),
        ],
    )
    by = {r.sensor: r for r in readings}
    np.testing.assert_array_equal(by["Gyro"].z, [0.1, -0.2, 0.3])
    np.testing.assert_allclose(by["Gyro"].cov, w_cov, rtol=1e-15)
    np.testing.assert_array_equal(by["Acc"].z, [0.0, 0.1, 9.8])  # specific force, +g up at rest
    np.testing.assert_allclose(by["Acc"].cov, a_cov, rtol=1e-15)
    np.testing.assert_array_equal(by["AHRS"].z, [1.0, 0, 0, 0])
    np.testing.assert_allclose(by["AHRS"].cov, q_cov, atol=1e-12)
    assert by["Gyro"].t == pytest.approx(5.0, abs=1e-9)


@pytest.mark.parametrize("fmt", ["ros1", "db3"])
def test_imu_covariance_not_provided_or_unknown_uses_the_configured_one(tmp_path, fmt):
    M = Messages(fmt == "ros1")
    not_provided = [-1.0] + [0.0] * 8
    msgs = [
        (
            "/imu",
            "sensor_msgs/msg/Imu",
            1.0,
            M.imu(1.0, [0, 0, 0, 1], not_provided, [0, 0, 1], not_provided, [0, 0, 9.8], np.zeros(9)),
        ),
    ]
    path = write_bag(tmp_path, fmt, msgs)
    configured = [1e-4, 2e-4, 3e-4]
    _, readings = read_all(
        path,
        [
            TopicSpec("/imu", "Gyro", "ANGULAR_VELOCITY", covariance=configured),  # -1: not provided
            TopicSpec("/imu", "Acc", "LINEAR_ACCELERATION", covariance=np.diag(configured)),  # zeros: unknown
        ],
    )
    for r in readings:
        np.testing.assert_array_equal(r.cov, np.diag(configured))
    # without a configured covariance: one line that says which field and which sensor
    with pytest.raises(
        ReadError,
        match=r"/imu \(sensor 'Acc'\) at t=1\.0: the linear_acceleration_covariance is unknown \(all zeros\), and no covariance is configured for sensor 'Acc'",
    ):
        list(BagReader(path, [TopicSpec("/imu", "Acc", "LINEAR_ACCELERATION")]).readings())
    with pytest.raises(ReadError, match=r"angular_velocity_covariance is not provided \(covariance\[0\] = -1\)"):
        list(BagReader(path, [TopicSpec("/imu", "Gyro", "ANGULAR_VELOCITY")]).readings())


def test_configured_covariance_can_override_the_message(tmp_path):
    M = Messages(False)
    msg = M.imu(1.0, [0, 0, 0, 1], np.eye(3).ravel(), [0, 0, 1], spd(3, 9), [0, 0, 9.8], spd(3, 8))
    path = write_bag(tmp_path, "mcap", [("/imu", "sensor_msgs/msg/Imu", 1.0, msg)])
    _, (r,) = read_all(
        path, [TopicSpec("/imu", "Gyro", "ANGULAR_VELOCITY", covariance=[4e-4] * 3, prefer_message_covariance=False)]
    )
    np.testing.assert_array_equal(r.cov, np.diag([4e-4] * 3))
    with pytest.raises(ReadError, match="prefer_message_covariance is off but no covariance is configured"):
        BagReader(path, [TopicSpec("/imu", "Gyro", "ANGULAR_VELOCITY", prefer_message_covariance=False)])
    with pytest.raises(ReadError, match=r"configured covariance must be 3 positive variances or a 3×3"):
        BagReader(path, [TopicSpec("/imu", "Gyro", "ANGULAR_VELOCITY", covariance=[1.0, 2.0])])


def test_a_message_covariance_that_is_not_positive_definite_is_an_error(tmp_path):
    M = Messages(True)
    cov = np.diag([0.001, 0.001, 0.0, 0.0, 0.0, 0.03])  # a planar driver's zeros
    msg = M.twist_stamped_cov(2.0, [1, 0, 0], [0, 0, 0.1], cov)
    path = write_bag(tmp_path, "ros1", [("/vel", "geometry_msgs/msg/TwistWithCovarianceStamped", 2.0, msg)])
    with pytest.raises(
        ReadError, match=r"/vel \(sensor 'V'\) at t=2\.0: the message's covariance is not symmetric positive definite"
    ):
        list(BagReader(path, [TopicSpec("/vel", "V", "GENERIC_ODOMETER")]).readings())
    # the configured covariance instead
    _, (r,) = read_all(
        path, [TopicSpec("/vel", "V", "GENERIC_ODOMETER", covariance=[0.01] * 6, prefer_message_covariance=False)]
    )
    np.testing.assert_array_equal(r.z, [1, 0, 0, 0, 0, 0.1])


# --- sensor_msgs/NavSatFix --------------------------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_navsatfix_to_local_enu(tmp_path, fmt):
    """On the equator, a point of the ellipsoid at longitude δλ is (a cos δλ, a sin δλ, 0) in
    ECEF; seen from the origin (0°, 0°, 0 m): east a sin δλ, north 0, up a (cos δλ − 1). At
    latitude δφ, longitude 0 and altitude h: north (N(1 − e²) + h) sin δφ, up (N + h) cos δφ − a,
    N = a/√(1 − e² sin² δφ)."""
    M = Messages(fmt == "ros1")
    full = np.array([[4.0, 0.5, 0.1], [0.5, 9.0, 0.2], [0.1, 0.2, 16.0]])
    msgs = [
        ("/fix", "sensor_msgs/msg/NavSatFix", 0.9, M.navsat(0.9, -1, 1.0, 1.0, 0.0, full, 3)),  # no fix: skipped
        ("/fix", "sensor_msgs/msg/NavSatFix", 1.0, M.navsat(1.0, 0, 0.0, 0.0, 0.0, full, 3)),  # first valid: origin
        ("/fix", "sensor_msgs/msg/NavSatFix", 2.0, M.navsat(2.0, 1, 0.0, 0.001, 0.0, full, 2)),  # diagonal known
        ("/fix", "sensor_msgs/msg/NavSatFix", 3.0, M.navsat(3.0, 2, 0.001, 0.0, 5.0, full, 1)),  # approximated
        ("/fix", "sensor_msgs/msg/NavSatFix", 4.0, M.navsat(4.0, 0, float("nan"), 0.0, 0.0, full, 1)),  # NaN: skipped
    ]
    path = write_bag(tmp_path, fmt, msgs)
    reader, readings = read_all(path, [TopicSpec("/fix", "GPS", "ABSOLUTE_POSITION")])
    assert [r.t for r in readings] == pytest.approx([1.0, 2.0, 3.0], abs=1e-9)
    assert tuple(reader.origin) == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(readings[0].z, [0, 0, 0], atol=1e-9)
    dl = math.radians(0.001)
    np.testing.assert_allclose(readings[1].z, [WGS84_A * math.sin(dl), 0.0, WGS84_A * (math.cos(dl) - 1)], atol=1e-6)
    dp = math.radians(0.001)
    N = WGS84_A / math.sqrt(1 - WGS84_E2 * math.sin(dp) ** 2)
    h = 5.0
    np.testing.assert_allclose(
        readings[2].z, [0.0, (N * (1 - WGS84_E2) + h) * math.sin(dp), (N + h) * math.cos(dp) - WGS84_A], atol=1e-6
    )
    np.testing.assert_array_equal(readings[0].cov, full)  # KNOWN: full
    np.testing.assert_array_equal(readings[1].cov, np.diag([4.0, 9.0, 16.0]))  # DIAGONAL_KNOWN: diagonal only
    np.testing.assert_array_equal(readings[2].cov, full)  # APPROXIMATED: as given
    counts = reader.counts["GPS"]
    assert counts.messages == 5 and counts.readings == 3
    assert counts.skipped == {"no fix (status < 0)": 1, "NaN latitude, longitude or altitude": 1}


def test_navsatfix_given_origin_and_unknown_covariance(tmp_path):
    M = Messages(False)
    msgs = [("/fix", "sensor_msgs/msg/NavSatFix", 1.0, M.navsat(1.0, 0, 0.0, 0.001, 2.0, np.zeros(9), 0))]
    path = write_bag(tmp_path, "db3", msgs)
    enu = LocalEnu((0.0, 0.0, 0.0))
    reader, (r,) = read_all(
        path, [TopicSpec("/fix", "GPS", "ABSOLUTE_POSITION", covariance=[1.0, 1.0, 4.0])], enu_origin=enu
    )
    dl, h = math.radians(0.001), 2.0
    np.testing.assert_allclose(
        r.z, [(WGS84_A + h) * math.sin(dl), 0.0, (WGS84_A + h) * math.cos(dl) - WGS84_A], atol=1e-6
    )
    np.testing.assert_array_equal(r.cov, np.diag([1.0, 1.0, 4.0]))
    assert reader.origin == (0.0, 0.0, 0.0)
    with pytest.raises(ReadError, match=r"position_covariance_type is 0 \(unknown\), and no covariance is configured"):
        list(BagReader(path, [TopicSpec("/fix", "GPS", "ABSOLUTE_POSITION")]).readings())


# --- twist, pose, magnetic field, joint states ------------------------------------------------


@pytest.mark.parametrize("fmt", ["ros1", "db3", "mcap"])
def test_twist_and_pose_with_covariance_stamped(tmp_path, fmt):
    M = Messages(fmt == "ros1")
    tcov, pcov = spd(6, 11), spd(6, 12)
    msgs = [
        (
            "/vel",
            "geometry_msgs/msg/TwistWithCovarianceStamped",
            1.0,
            M.twist_stamped_cov(1.0, [1, 2, 3], [4, 5, 6], tcov),
        ),
        (
            "/pose",
            "geometry_msgs/msg/PoseWithCovarianceStamped",
            1.5,
            M.pose_stamped_cov(1.5, [7, 8, 9], [0, 0, 0, 1], pcov),
        ),
    ]
    path = write_bag(tmp_path, fmt, msgs)
    _, readings = read_all(
        path,
        [
            TopicSpec("/vel", "Odo", "GENERIC_ODOMETER"),
            TopicSpec("/vel", "Vel", "LINEAR_VELOCITY"),
            TopicSpec("/vel", "Gyro", "ANGULAR_VELOCITY"),
            TopicSpec("/pose", "Pose", "ABSOLUTE_POSE"),
            TopicSpec("/pose", "Pos", "ABSOLUTE_POSITION"),
        ],
    )
    by = {r.sensor: r for r in readings}
    np.testing.assert_array_equal(by["Odo"].z, [1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(by["Odo"].cov, tcov, rtol=1e-15)
    np.testing.assert_array_equal(by["Vel"].z, [1, 2, 3])
    np.testing.assert_allclose(by["Vel"].cov, tcov[:3, :3], rtol=1e-15)
    np.testing.assert_array_equal(by["Gyro"].z, [4, 5, 6])
    np.testing.assert_allclose(by["Gyro"].cov, tcov[3:, 3:], rtol=1e-15)
    np.testing.assert_array_equal(by["Pose"].z, [7, 8, 9, 1, 0, 0, 0])
    np.testing.assert_allclose(by["Pose"].cov, pcov, atol=1e-12)
    np.testing.assert_allclose(by["Pos"].cov, pcov[:3, :3], rtol=1e-15)


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
def test_magnetic_field(tmp_path, fmt):
    M = Messages(fmt == "ros1")
    cov = np.diag([1e-12, 2e-12, 3e-12])
    path = write_bag(
        tmp_path, fmt, [("/mag", "sensor_msgs/msg/MagneticField", 1.0, M.magnetic(1.0, [2e-5, 0, -4e-5], cov))]
    )
    _, (r,) = read_all(path, [TopicSpec("/mag", "Mag", "VECTOR_FIELD")])
    np.testing.assert_array_equal(r.z, [2e-5, 0, -4e-5])  # tesla, in the message's frame
    np.testing.assert_array_equal(r.cov, cov)


@pytest.mark.parametrize("fmt", ["ros1", "db3", "mcap"])
def test_joint_state_wheel_speeds_in_configured_order(tmp_path, fmt):
    M = Messages(fmt == "ros1")
    msgs = [
        (
            "/joint_states",
            "sensor_msgs/msg/JointState",
            1.0,
            M.joints(1.0, ["right_wheel", "arm", "left_wheel"], [2.0, 9.0, 1.5]),
        ),
        ("/joint_states", "sensor_msgs/msg/JointState", 1.05, M.joints(1.05, ["gripper"], [0.3])),  # other joints
        ("/joint_states", "sensor_msgs/msg/JointState", 1.1, M.joints(1.1, ["left_wheel", "right_wheel"], [1.0, -2.5])),
    ]
    path = write_bag(tmp_path, fmt, msgs)
    spec = TopicSpec(
        "/joint_states", "Odo", "DIFF_DRIVE_KINEMATIC", covariance=[0.01, 0.01], joints=["left_wheel", "right_wheel"]
    )
    reader, readings = read_all(path, [spec])
    assert [r.z.tolist() for r in readings] == [[1.5, 2.0], [1.0, -2.5]]
    np.testing.assert_array_equal(readings[0].cov, np.diag([0.01, 0.01]))
    assert reader.counts["Odo"].skipped == {"none of the configured joints in the message": 1}
    spec.joint_signs = [1.0, -1.0]
    _, readings = read_all(path, [spec])
    assert [r.z.tolist() for r in readings] == [[1.5, -2.0], [1.0, 2.5]]
    with pytest.raises(ReadError, match=r"needs the joint names"):
        BagReader(path, [TopicSpec("/joint_states", "Odo", "DIFF_DRIVE_KINEMATIC", covariance=[1, 1])])
    with pytest.raises(
        ReadError, match=r"no joint 'rear_wheel' in the message \(joints: right_wheel, arm, left_wheel\)"
    ):
        list(
            BagReader(
                path,
                [
                    TopicSpec(
                        "/joint_states",
                        "Odo",
                        "DIFF_DRIVE_KINEMATIC",
                        covariance=[1, 1],
                        joints=["left_wheel", "rear_wheel"],
                    )
                ],
            ).readings()
        )
    with pytest.raises(
        ReadError, match=r"the covariance is not in the message \(JointState has none\), and no covariance"
    ):
        list(
            BagReader(
                path, [TopicSpec("/joint_states", "Odo", "DIFF_DRIVE_KINEMATIC", joints=["left_wheel", "right_wheel"])]
            ).readings()
        )


# --- topics, time stamps, order ---------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["ros1", "db3", "mcap-dir"])
def test_missing_topic_names_the_bag_and_the_topics_present(tmp_path, fmt):
    M = Messages(fmt == "ros1")
    msgs = [
        (
            "/imu/data",
            "sensor_msgs/msg/Imu",
            1.0,
            M.imu(1.0, [0, 0, 0, 1], np.eye(3), [0, 0, 0], np.eye(3), [0, 0, 9.8], np.eye(3)),
        ),
        ("/fix", "sensor_msgs/msg/NavSatFix", 1.0, M.navsat(1.0, 0, 1.0, 1.0, 0.0, np.eye(3), 2)),
    ]
    path = write_bag(tmp_path, fmt, msgs)
    with pytest.raises(ReadError) as e:
        BagReader(path, [TopicSpec("/gps/fix", "GPS", "ABSOLUTE_POSITION")])
    assert str(e.value) == (
        f"{path}: no topic '/gps/fix' (sensor 'GPS'; topics: /fix [sensor_msgs/msg/NavSatFix], /imu/data [sensor_msgs/msg/Imu])"
    )
    assert "\n" not in str(e.value)
    with pytest.raises(
        ReadError,
        match=r"a sensor_msgs/msg/Imu cannot give a ABSOLUTE_POSITION reading \(it gives: ANGULAR_VELOCITY, LINEAR_ACCELERATION, ABSOLUTE_ORIENTATION\)",
    ):
        BagReader(path, [TopicSpec("/imu/data", "GPS", "ABSOLUTE_POSITION")])
    assert bag_topics(path) == {"/fix": ("sensor_msgs/msg/NavSatFix", 1), "/imu/data": ("sensor_msgs/msg/Imu", 1)}
    with pytest.raises(ReadError, match="no such bag"):
        BagReader(tmp_path / "nothing.bag", [TopicSpec("/fix", "GPS", "ABSOLUTE_POSITION")])


@pytest.mark.parametrize("fmt", ["ros1", "db3", "mcap"])
def test_header_stamps_are_sorted_across_latencies_and_receive_time_is_an_option(tmp_path, fmt):
    """An IMU with 100 ms latency and an odometer with 1 ms, both at 50 Hz, recorded in receive
    order: by header stamp the readings interleave differently than in the bag."""
    M = Messages(fmt == "ros1")
    eye3, eye6 = np.eye(3), np.eye(6)
    msgs = []
    for k in range(10):
        t = 1.0 + 0.02 * k
        msgs.append(
            ("/imu", "sensor_msgs/msg/Imu", t + 0.1, M.imu(t, [0, 0, 0, 1], eye3, [0, 0, k], eye3, [0, 0, 9.8], eye3))
        )
        msgs.append(
            (
                "/odom",
                "nav_msgs/msg/Odometry",
                t + 0.001,
                M.odometry(t, [0, 0, 0], [0, 0, 0, 1], eye6, [k, 0, 0], [0, 0, 0], eye6),
            )
        )
    msgs.sort(key=lambda m: m[2])  # a recorder writes in receive order
    path = write_bag(tmp_path, fmt, msgs)
    specs = [TopicSpec("/odom", "Odo", "GENERIC_ODOMETER"), TopicSpec("/imu", "Gyro", "ANGULAR_VELOCITY")]
    _, readings = read_all(path, specs)
    times = [r.t for r in readings]
    assert times == sorted(times) and len(readings) == 20
    # at equal stamps the odometer (listed first) comes first
    assert [r.sensor for r in readings] == ["Odo", "Gyro"] * 10
    assert [r.z[2] for r in readings if r.sensor == "Gyro"] == list(range(10))
    specs_receive = [
        TopicSpec("/odom", "Odo", "GENERIC_ODOMETER", stamp="receive"),
        TopicSpec("/imu", "Gyro", "ANGULAR_VELOCITY", stamp="receive"),
    ]
    _, readings = read_all(path, specs_receive)
    gyro_t = [r.t for r in readings if r.sensor == "Gyro"]
    np.testing.assert_allclose(gyro_t, 1.1 + 0.02 * np.arange(10), atol=1e-9)
    # a window shorter than the latency cannot sort them: an error, not a lost reading
    with pytest.raises(
        ReadError,
        match=r"arrived after readings up to t=.* were delivered \(more than 0\.01 s late\); increase the reorder window",
    ):
        list(BagReader(path, specs, reorder_window=0.01).readings())


def test_zero_header_stamp_is_an_error(tmp_path):
    M = Messages(True)
    msg = M.imu(0.0, [0, 0, 0, 1], np.eye(3), [0, 0, 0], np.eye(3), [0, 0, 9.8], np.eye(3))
    path = write_bag(tmp_path, "ros1", [("/imu", "sensor_msgs/msg/Imu", 3.0, msg)])
    with pytest.raises(ReadError, match=r"header stamp is zero \(not set by the publisher\); use stamp 'receive'"):
        list(BagReader(path, [TopicSpec("/imu", "Gyro", "ANGULAR_VELOCITY")]).readings())
    _, (r,) = read_all(path, [TopicSpec("/imu", "Gyro", "ANGULAR_VELOCITY", stamp="receive")])
    assert r.t == 3.0
