"""The ROAMFREE paper's listings 1-6 (section 6, the LURCH wheelchair), runnable.

The code below the stand-in has the shape of the paper's rospy node, in roamfree's snake_case
API; instead of ROS topics it is fed the simulated log of :class:`roamfree.sim.LurchScenario`,
played back by a small stand-in for ``rospy`` (topics, callbacks, a clock, ``Rate.sleep``).

The node runs twice, as in the paper: first in calibration mode (the parameters of listings 2
and 3 estimated, a 60 s window, Levenberg-Marquardt, one solve once the window is full), then
in tracking mode with the calibrated values fixed (a 10 s window, Gauss-Newton, listing 6's
loop: ``estimate(iterations=5)`` at 10 Hz), the markers tracked online both times.

    python examples/lurch_listings.py [--seed 0] [--track-for 60]
"""

from __future__ import annotations

import argparse
import types

import numpy as np
import roamfree as rf
from roamfree import sim
from roamfree.sim import lurch
from roamfree.sim.maths import quat_conj, quat_mul

ROAMFREE, SensorTypes, ParameterTypes, SolverMethod = rf.ROAMFREE, rf.SensorType, rf.ParameterType, rf.SolverMethod


# --- a stand-in for rospy, playing back the simulated log ---------------------------------------


class Rospy:
    """Topics with time-stamped messages; ``Rate(hz).sleep()`` advances the clock by 1/hz and
    delivers, in time order, every message stamped up to the new time to its subscribers."""

    def __init__(self, messages, t0, t_end):
        self._messages = sorted(messages, key=lambda m: (m[0], m[1]))  # (stamp, order, topic, msg)
        self._next, self._now, self._end = 0, t0, t_end
        self._callbacks = {}

    def get_time(self):
        return self._now

    def Subscriber(self, topic, msg_type, callback):
        self._callbacks.setdefault(topic, []).append(callback)

    def is_shutdown(self):
        return self._now > self._end + 1e-6

    def Rate(self, hz):
        node = self

        class Rate:
            def sleep(self):
                node._now += 1.0 / hz
                while node._next < len(node._messages) and node._messages[node._next][0] <= node._now + 1e-9:
                    _, _, topic, msg = node._messages[node._next]
                    node._next += 1
                    for callback in node._callbacks.get(topic, []):
                        callback(msg)

        return Rate()


def msg(**fields):
    return types.SimpleNamespace(**fields)


def simulated_log(scenario):
    """ROS-like messages of the scenario: wheel speeds, two nav_msgs/Odometry streams (laser
    scan matching) and ALVAR marker detections (one message per camera frame)."""
    out = []
    enc = scenario.quantized_encoders()
    for t, z in zip(enc.t, enc.z):
        out.append((t, 0, "/wheel_speeds", msg(header=msg(stamp=t), velocity=tuple(z))))
    for k, side in enumerate(("left", "right")):
        las = scenario.laser_odometry(side)
        for t, z in zip(las.t, las.z):
            twist = msg(linear=msg(x=z[0], y=z[1], z=0.0), angular=msg(x=0.0, y=0.0, z=z[5]))
            out.append((t, 1 + k, f"/laser_odometry_{side}", msg(header=msg(stamp=t), twist=msg(twist=twist))))
    cam = scenario.marker_sightings()
    for t in np.unique(cam.t):
        seen = [
            msg(id=int(i) + 1, pose=msg(pose=msg(position=msg(x=z[0], y=z[1], z=z[2]))))
            for i, z in zip(cam.ids[cam.t == t], cam.z[cam.t == t])
        ]
        out.append((t, 3, "/ar_pose_marker", msg(header=msg(stamp=t), markers=seen)))
    return out


def timeFromROSheader(m):
    return m.header.stamp


# --- the node: listings 1-6 -----------------------------------------------------------------------


def run_node(rospy, scenario, calibrate, L, params):
    # Listing 1: the main ROAMFREE object (x0: the start pose in the marker frame)
    RF = ROAMFREE(
        fixed_lag_length=L,
        t0=rospy.get_time(),
        x0=list(scenario.start_pose),
        solver=SolverMethod.LEVENBERG_MARQUARDT if calibrate else SolverMethod.GAUSS_NEWTON,
    )

    # Listing 2: the differential-drive kinematic master
    RF.add_sensor("Odo", master=True, type=SensorTypes.DIFF_DRIVE_KINEMATIC)
    RF.set_sensor_displacement("Odo", [0.0, 0.0, 0.0], fixed=True)
    RF.set_sensor_misalignment("Odo", [0.0, 0.0, 0.0], fixed=True)
    RF.add_parameter(ParameterTypes.EUCLIDEAN_1D, "Odo_r", [params["r"]], fixed=not calibrate)  # wheel radius
    RF.add_parameter(ParameterTypes.EUCLIDEAN_1D, "Odo_L", [params["L"]], fixed=not calibrate)  # ... and baseline

    # Listing 3: the laser scan-matching odometers (yaw from direct inspection: +-90 deg)
    for side in ("left", "right"):
        RF.add_sensor(f"Hokuyo_{side}", master=False, type=SensorTypes.GENERIC_ODOMETER)
        RF.set_sensor_displacement(f"Hokuyo_{side}", list(lurch.LASER_DISPLACEMENTS[side]), fixed=True)
        RF.set_sensor_misalignment(f"Hokuyo_{side}", params[side], fixed=not calibrate)
        if calibrate:  # only the yaw is calibrated: hold roll and pitch level (sigma 1e-4 rad)
            RF.add_prior(
                f"Hokuyo_{side}_misalignment", RF.get_parameter(f"Hokuyo_{side}_misalignment"), [1e-8, 1e-8, 1e4]
            )

    # the camera's geometry, shared by every marker sensor (behind the seat back, looking back)
    RF.add_sensor("Camera", master=False, type=SensorTypes.FIXED_FEATURE_POSITION)
    RF.set_sensor_displacement("Camera", list(lurch.CAMERA_DISPLACEMENT), fixed=True)
    RF.set_sensor_misalignment("Camera", params["camera"], fixed=not calibrate)

    # Listing 5: callbacks (wheel speeds, the two laser odometers, the marker tracker)
    def encoder_callback(msg):
        RF.add_measurement("Odo", timeFromROSheader(msg), list(msg.velocity), enc_cov)

    def laser_callback(name):
        def callback(msg):
            z = [msg.twist.twist.linear.x, msg.twist.twist.linear.y, 0.0, 0.0, 0.0, msg.twist.twist.angular.z]
            T = timeFromROSheader(msg)
            RF.add_measurement(name, T, z, z_cov)

        return callback

    def marker_callback(msg):
        T = timeFromROSheader(msg)
        for m in msg.markers:
            id = m.id
            if id not in markers:  # Listing 4: a new marker, initialised at the current pose
                RF.add_sensor("FM_" + str(id), master=False, type=SensorTypes.FIXED_FEATURE_POSITION)  # e.g. FM_5
                _, pose = RF.get_newest_pose()
                RF.add_parameter(ParameterTypes.EUCLIDEAN_3D, "FM_" + str(id) + "_Fposition", pose[:3], fixed=False)
                RF.share_geometric_parameters("FM_" + str(id), "Camera")
                markers.add(id)
            z = [m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z]
            sigma = lurch.MARKER_STD_AT_1M * float(np.dot(z, z))  # grows with the squared distance
            RF.add_measurement("FM_" + str(id), T, z, [sigma**2] * 3)

    enc_cov = scenario.quantized_encoders().cov
    z_cov = [0.01**2, 0.01**2, 1.0, 1.0, 1.0, 0.01**2]
    markers = set()
    rospy.Subscriber("/wheel_speeds", "JointState", encoder_callback)
    rospy.Subscriber("/laser_odometry_left", "nav_msgs/Odometry", laser_callback("Hokuyo_left"))
    rospy.Subscriber("/laser_odometry_right", "nav_msgs/Odometry", laser_callback("Hokuyo_right"))
    rospy.Subscriber("/ar_pose_marker", "AlvarMarkers", marker_callback)

    # Listing 6: the main loop (calibration: wait for the window to fill, then solve once)
    published = []
    r = rospy.Rate(10)
    t0 = rospy.get_time()
    while not rospy.is_shutdown():
        if calibrate and rospy.get_time() - t0 >= L - 1e-6:
            RF.estimate(iterations=100)
            break
        if not calibrate and rospy.get_time() > t0:
            # run 5 solver iterations
            pose = RF.estimate(iterations=5)
            # publish pose transformation ("base_link" in "world")
            published.append((RF.get_newest_pose()[0], pose))
        r.sleep()
    return RF, published


def main():
    parser = argparse.ArgumentParser(description="the ROAMFREE paper's listings 1-6 on the simulated LURCH log")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--track-for", type=float, default=60.0, help="seconds of online tracking (default 60)")
    args = parser.parse_args()
    scenario = sim.LurchScenario(duration=max(60.0, args.track_for), seed=args.seed)

    guess = {"r": 0.150, "L": 0.500, "left": [0.0, 0.0, 90.0], "right": [0.0, 0.0, -90.0], "camera": [0, 0, 0, 1.0]}
    rospy = Rospy(simulated_log(scenario), scenario.t0, scenario.t_end)
    RF, _ = run_node(rospy, scenario, calibrate=True, L=60.0, params=guess)
    calibrated = {
        "r": RF.get_parameter("Odo_r")[0],
        "L": RF.get_parameter("Odo_L")[0],
        "left": RF.get_parameter("Hokuyo_left_misalignment"),
        "right": RF.get_parameter("Hokuyo_right_misalignment"),
        "camera": RF.get_parameter("Camera_misalignment"),
    }
    camera_error = quat_mul(quat_conj(np.array(lurch.CAMERA_MISALIGNMENT)), calibrated["camera"])
    print(f"calibration ({RF.stats.edges} edges, {RF.stats.iterations} LM iterations, {RF.stats.seconds:.2f} s):")
    print(f"  r = {calibrated['r']:.5f} m (true 0.159), L = {calibrated['L']:.5f} m (true 0.545)")
    for side in ("left", "right"):
        q = calibrated[side]
        print(f"  {side} laser yaw {np.degrees(2 * np.arctan2(q[3], q[0])):+.2f} deg (qz {q[3]:+.4f})")
    print(
        f"  camera q {np.round(calibrated['camera'], 4)} ({np.degrees(2 * np.linalg.norm(camera_error[1:])):.3f} deg off)"
    )

    rospy = Rospy(simulated_log(scenario), scenario.t0, scenario.t0 + args.track_for)
    RF, published = run_node(rospy, scenario, calibrate=False, L=10.0, params=calibrated)
    errors = np.array([np.linalg.norm(pose[:2] - scenario.pose_at(t)[:2]) for t, pose in published])
    print(
        f"tracking {args.track_for:g} s at 10 Hz: newest pose x-y error max {errors.max() * 100:.2f} cm, "
        f"mean {errors.mean() * 100:.2f} cm"
    )


if __name__ == "__main__":
    main()
