# Victoria Park, Sydney (shared data victoria_park/): the ACFR utility car, rear-wheel encoder speed and
# front steering angle (Ackermann), and a failing GPS receiver (jumps and gaps: robust kernel).
#
#   roamfree calibrate examples/victoria_park.yaml ../shared/data/victoria_park --out out/vp-calib
#   roamfree track     out/vp-calib/calibrated.yaml ../shared/data/victoria_park --out out/vp-track --hold-parameters
#
# Track with the calibrated file, its parameters held: calibrating inside the tracking window from
# the guesses here is not stable (docs/real-data.md).
#
# Calibrated: the speed gain kv, the steering offset delta0 and the wheelbase (the README's geometry:
# L = 2.83 m; the steering gain ks is held at 1, since only ks/wheelbase is observable at moderate
# steering angles, see the README's Ackermann section).
name: Victoria Park
log: ../../shared/data/victoria_park

calibrate:
  method: LEVENBERG_MARQUARDT
  iterations: 50
  # a batch solve every 5 s of log while reading: the poses stay near the fixes as the log grows,
  # so that the robust kernel judges the fixes against a good trajectory (dead reckoning drifts
  # 160 m; with a solve every 50 s and a Cauchy kernel the batch settled 370 m from the fixes,
  # all but ignoring them)
  rate: 0.2
  function_tolerance: 1.0e-9
track:
  method: GAUSS_NEWTON
  window: 20.0
  iterations: 5
  rate: 5.0

# Position from the first GPS fix, heading from its course once the car has moved 15 m; free, with a prior.
initial_pose:
  from_sensor: GPS
  course_distance: 15.0

sensors:
  Car:
    type: ACKERMANN_KINEMATIC
    master: true
    source:
      file: odometry.csv
      time: time_ms
      time_scale: 0.001
      z: [speed_m_s, steering_rad]
    covariance: [0.0025, 0.0004]          # σ 0.05 m/s, 0.02 rad
    average: {period: 0.2}                # 40 Hz into 5 Hz poses: 12k instead of 62k poses
    parameters:
      kv: {value: 1.0, fixed: false}
      delta0: {value: 0.0, fixed: false}
      ks: 1.0
      wheelbase: {value: 2.5, fixed: false, tolerance: 0.1}

  GPS:
    type: ABSOLUTE_POSITION
    # local metres from ACFR (x east-like, y north-like); no altitude: the transform appends z = 0
    source:
      file: gps.csv
      time: time_ms
      time_scale: 0.001
      z: [x_m_Lo_m, y_m_La_m]
      transform: [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]
    covariance: [4.0, 4.0, 1.0]           # of the reading [x, y, 0]: σ 2 m horizontally
    # Huber, not Cauchy: convex, so a fix far from a drifting estimate still pulls it back, where
    # Cauchy's influence vanishes with the distance (see calibrate: above)
    robust_kernel: {kernel: HUBER, k: 2.0}
