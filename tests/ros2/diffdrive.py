"""The scenario of the ROS 2 integration test, shared by its processes: a differential-drive
robot (roamfree.sim.DiffDriveScenario) with wheel encoders (sensor_msgs/JointState, 50 Hz), a
gyroscope (sensor_msgs/Imu, 50 Hz) and a GNSS receiver (sensor_msgs/NavSatFix, 5 Hz, lever arm
0.3 m), and the node's configuration for it (:func:`node_spec`, given to ``roamfree-ros2 --spec``).

The simulation's clock starts at ``T0`` (the environment variable ``ROAMFREE_TEST_T0``, wall
clock seconds chosen by the test), so that the messages' header stamps are real times and the
node's clock is the one the pose is predicted to.
"""

from __future__ import annotations

import os

import roamfree as rf
from roamfree.io import TopicSpec

DURATION = 40.0  # s of simulated driving
SEED = 7
ENCODER_STD = 0.05  # rad/s per wheel
GYRO_STD = 0.005  # rad/s
GPS_STD = 0.02  # m per axis
GPS_RATE = 5.0  # Hz
GPS_LEVER_ARM = (0.3, 0.0, 0.0)  # m, in base_link
GPS_LATENCY = 0.25  # s: each fix is published this long after its stamp (out of order)
ENU_ORIGIN = (45.4781, 9.2270, 120.0)  # latitude, longitude (deg), altitude (m)
WINDOW = 5.0  # s, fixed lag
STALE_AGE = 7.0  # s: re-published fixes this old are older than the window
TRUE_R, TRUE_L = 0.159, 0.545
INITIAL_R, INITIAL_L = 0.150, 0.500
PRIOR_STD_R, PRIOR_STD_L = 0.01, 0.05

TOPIC_ENCODERS, TOPIC_IMU, TOPIC_GPS = "/wheels/joint_states", "/imu/data", "/gps/fix"
JOINTS = ("left_wheel_joint", "right_wheel_joint")


def t0() -> float:
    return float(os.environ["ROAMFREE_TEST_T0"])


def scenario(start: float) -> rf.sim.DiffDriveScenario:
    return rf.sim.DiffDriveScenario(duration=DURATION, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=SEED, t0=start)


def make_problem(start: float) -> rf.FusionProblem:
    """Online tracking (5 s window, Gauss-Newton) and calibration of r and L from their
    initial guesses, with priors of the guesses' uncertainty (a short window needs them before
    the robot has turned enough to determine L)."""
    RF = rf.FusionProblem(fixed_lag_length=WINDOW, t0=start, solver=rf.SolverMethod.GAUSS_NEWTON, keep_history=False)
    RF.add_sensor("Odo", rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [INITIAL_R], fixed=False)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [INITIAL_L], fixed=False)
    RF.add_prior("Odo_r", [INITIAL_R], [[PRIOR_STD_R**2]])
    RF.add_prior("Odo_L", [INITIAL_L], [[PRIOR_STD_L**2]])
    RF.add_sensor("GPS", rf.SensorType.ABSOLUTE_POSITION)
    RF.set_sensor_displacement("GPS", list(GPS_LEVER_ARM), fixed=True)
    RF.add_sensor("Gyro", rf.SensorType.ANGULAR_VELOCITY)
    return RF


def node_spec():
    from roamfree.ros2 import NodeSpec

    return NodeSpec(
        make_problem=make_problem,
        topics=[
            TopicSpec(TOPIC_ENCODERS, "Odo", "DIFF_DRIVE_KINEMATIC", covariance=[ENCODER_STD**2] * 2, joints=JOINTS),
            TopicSpec(TOPIC_IMU, "Gyro", "ANGULAR_VELOCITY"),
            TopicSpec(TOPIC_GPS, "GPS", "ABSOLUTE_POSITION"),
        ],
        message_types={
            TOPIC_ENCODERS: "sensor_msgs/msg/JointState",
            TOPIC_IMU: "sensor_msgs/msg/Imu",
            TOPIC_GPS: "sensor_msgs/msg/NavSatFix",
        },
        t0=t0(),
        enu_origin=ENU_ORIGIN,
        rate=5.0,
        iterations=3,
        publish_at=os.environ.get("ROAMFREE_TEST_PUBLISH_AT", "now"),
        world_frame="world",
        base_frame="base_link",
        calibrated_path=os.environ.get("ROAMFREE_TEST_CALIBRATED"),
    )
