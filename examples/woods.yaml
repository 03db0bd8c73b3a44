# UTIAS "Lost in the Woods" (shared data utias_lost_in_the_woods/): a wheeled robot with v/ω wheel
# odometry and a laser measuring range and bearing to 17 thin vertical tubes, Vicon ground truth.
#
#   roamfree calibrate examples/woods.yaml ../shared/data/utias_lost_in_the_woods --out out/woods-calib
#   roamfree track     out/woods-calib/calibrated.yaml ../shared/data/utias_lost_in_the_woods --out out/woods-track --hold-parameters
#
# Track with the calibrated file, its parameters held: calibrating inside the tracking window from
# the guesses here is not stable (docs/real-data.md).
#
# Calibrated: the laser's lever arm (README: d = 0.219 m ahead of the centre, started here from 0),
# the odometry's speed scale and yaw-rate scale, and the 17 landmark positions (unknown at start:
# each is initialized at its first sighting from the current pose and the reading).
name: UTIAS Lost in the Woods
log: ../../shared/data/utias_lost_in_the_woods

calibrate:
  method: LEVENBERG_MARQUARDT
  iterations: 60

track:
  method: GAUSS_NEWTON
  window: 10.0
  iterations: 5
  rate: 10.0

# The Vicon pose at t = 0 (groundtruth.csv, k = 0), so that the estimate is in the Vicon frame.
initial_pose:
  planar: [3.019756132877692, 0.0708990475403322, -166.73973465152807]

sensors:
  Odo:
    type: DIFF_DRIVE_KINEMATIC
    master: true
    # The file gives the unicycle input (v, ω); as "wheel speeds" of a robot with r = L = 1,
    # [ω_l, ω_r] = [v − ω/2, v + ω/2], the diff-drive model's r is the speed scale and r/L
    # the yaw-rate scale. The covariance is the README's (v_var, om_var), mapped by the transform.
    source:
      file: odometry.csv
      time: t_s
      z: [v_m_s, omega_rad_s]
      transform: [[1.0, -0.5], [1.0, 0.5]]
    covariance: [4.4e-3, 8.2e-3]
    parameters:
      r: {value: 1.0, fixed: false}     # speed scale
      L: {value: 1.0, fixed: false}     # speed scale / yaw-rate scale

  # One logical sensor per landmark (Laser_1 … Laser_17), all placed by Laser's displacement.
  Laser:
    type: FIXED_FEATURE_RANGE_BEARING
    source:
      file: range_bearing.csv
      time: t_s
      z: [range_m, bearing_rad]
    one_per: {column: landmark_index}
    covariance: [9.0e-4, 6.7e-4]      # README: r_var, b_var
    # Started from 0. A planar scanner cannot see its own height: the prior pins z (and only z).
    displacement:
      value: [0.0, 0.0, 0.0]
      fixed: false
      prior: {std: [10.0, 10.0, 0.001]}
      tolerance: 0.02
    parameters:
      Fposition:
        value: first_sight
        fixed: false
        # a planar scanner cannot see a landmark's height either: the prior pins it
        prior: {std: [100.0, 100.0, 0.001]}

ground_truth:
  file: groundtruth.csv
  time: t_s
  x: x_m
  y: y_m
  heading: theta_rad
  where: {valid: 1}

reference_features:
  sensor: Laser
  file: landmarks.csv
  key: landmark_index
  position: [x_m, y_m]
