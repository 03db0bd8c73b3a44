# Clearpath Husky, robot_localization's test1.bag (shared data robot_localization_bags/husky_test1/),
# read directly from the ROS 1 bag: wheel odometry (nav_msgs/Odometry twist), a Microstrain IMU mounted
# rotated (sensor_msgs/Imu: gyroscope and accelerometer) and a GPS (sensor_msgs/NavSatFix → local ENU).
#
#   roamfree calibrate examples/husky.yaml ../shared/data/robot_localization_bags/husky_test1/test1.bag --out out/husky-calib
#   roamfree track     out/husky-calib/calibrated.yaml ../shared/data/robot_localization_bags/husky_test1/test1.bag --out out/husky-track --hold-parameters
#
# Track with the calibrated file, its parameters held: calibrating inside the tracking window from
# the guesses here is not stable (docs/real-data.md).
#
# Calibrated: the IMU's mount rotation, started from identity (the README's launch file says
# roll +90°, yaw −90°: rpy_deg [90, 0, -90]), the gyroscope and accelerometer biases.
name: Husky test1.bag
log: ../../shared/data/robot_localization_bags/husky_test1/test1.bag

calibrate:
  method: LEVENBERG_MARQUARDT
  iterations: 200
  function_tolerance: 1.0e-10
track:
  method: GAUSS_NEWTON
  window: 10.0
  iterations: 5
  rate: 10.0

# W is ENU at the first fix; the heading from the GPS course once the robot has moved 5 m.
# The robot starts on the level (roll and pitch 0 ± 0.3°): the GPS altitude is unusable, so without
# it a tilt of the whole trajectory trades against the IMU mount's tilt about the robot's lateral
# axis (the accelerometer sees only their sum), and the mount comes out ~4° off.
initial_pose:
  from_sensor: GPS
  course_distance: 5.0
  std: [3.0, 3.0, 3.0, 0.005, 0.005, 0.5]

sensors:
  Odo:
    type: GENERIC_ODOMETER
    master: true
    source: {topic: /husky_velocity_controller/odom, message: nav_msgs/msg/Odometry}
    covariance: message                   # the twist covariance: vx 0.001, wz 0.03, the rest 0.001
    average: {period: 0.5}

  Gyro:
    type: ANGULAR_VELOCITY
    source: {topic: /imu/data, message: sensor_msgs/msg/Imu}
    covariance: message                   # 4e-4 (rad/s)² per axis
    average: {period: 0.5}                # over the poses' intervals
    displacement: [0.0, -0.3, 0.52]       # base_link → imu_link (README), known
    misalignment: {rpy_deg: [0.0, 0.0, 0.0], fixed: false, tolerance_deg: 2.0}
    parameters:
      bias: {value: [0.0, 0.0, 0.0], fixed: false, tolerance: 0.005}

  Acc:
    type: LINEAR_ACCELERATION
    source: {topic: /imu/data, message: sensor_msgs/msg/Imu}
    # the message's 0.0096 (m/s²)² is the sensor's noise; the robot's vibration, which 10 Hz poses
    # cannot follow, is larger (χ²/dof ≈ 12 with it): σ × 4
    covariance: {message: true, variance_scale: 16.0}
    average: {period: 0.5}                # centred on the poses
    same_placement_as: Gyro
    parameters:
      bias: {value: [0.0, 0.0, 0.0], fixed: false, tolerance: 0.05}

  GPS:
    type: ABSOLUTE_POSITION
    source: {topic: /fix, message: sensor_msgs/msg/NavSatFix}
    # the receiver's covariance; its altitude is unusable (it wanders over 42 m): scaled out
    covariance: {message: true, variance_scale: [1.0, 1.0, 10000.0]}
    robust_kernel: {kernel: HUBER, k: 3.0}
    timing: INTERPOLATE                   # at its own time stamp, between the 2 Hz poses
