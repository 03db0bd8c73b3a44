//! The façade rules the logical-sensor library adds (ARCHITECTURE.md invariants 4 and 5):
//!
//! * a quaternion inside a reading (ABSOLUTE_POSE, ABSOLUTE_ORIENTATION, FIXED_FEATURE_POSE) is
//!   validated like a quaternion parameter — zero or far-from-unit norm is an error naming the
//!   sensor and the timestamp, a rounding-level deviation is normalized — and its covariance is
//!   that of 3 rotation axes (6×6 for a pose, 3×3 for an orientation);
//! * gains, biases, the distortion matrix and the world's gravity exist from `add_sensor` on at
//!   their nominal values, held fixed, and `add_parameter` enables them; the world field `h` of a
//!   VECTOR_FIELD has no nominal value and must be added before its readings;
//! * a range-bearing reading may have 2 or 3 values.

mod common;

use nalgebra::DMatrix;
use roamfree_core::graph::Outcome;
use roamfree_core::manifold::{Domain, DomainError};
use roamfree_core::solve::CovarianceError;
use roamfree_core::{Error, FusionProblem, ProblemConfig};

fn cov(n: usize, variance: f64) -> DMatrix<f64> {
    DMatrix::identity(n, n) * variance
}

fn problem() -> FusionProblem {
    let mut p = FusionProblem::new(ProblemConfig::default()).unwrap();
    p.add_sensor("mocap", "ABSOLUTE_POSE", false).unwrap();
    p.add_sensor("ahrs", "ABSOLUTE_ORIENTATION", false).unwrap();
    p.add_sensor("tag", "FIXED_FEATURE_POSE", false).unwrap();
    p.add_parameter("tag_Fposition", Domain::Euclidean(3), &[1.0, 0.0, 0.0], false).unwrap();
    p.add_parameter("tag_Forientation", Domain::SO3, &[1.0, 0.0, 0.0, 0.0], false).unwrap();
    p
}

#[test]
#[allow(clippy::approx_constant)] // 0.7071: a typed-in, near-unit quaternion on purpose
fn quaternion_readings_of_zero_or_wrong_norm_are_refused_naming_sensor_and_time() {
    let mut p = problem();
    let cases: [(&str, Vec<f64>, usize, usize); 3] = [
        ("mocap", vec![1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0], 6, 3),
        ("ahrs", vec![0.0; 4], 3, 0),
        ("tag", vec![0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 6, 3),
    ];
    for (sensor, z, n, at) in cases {
        let error = p.add_measurement(sensor, 0.0, &z, &cov(n, 1e-4)).unwrap_err();
        assert!(
            matches!(&error, Error::InvalidQuaternionReading { sensor: s, t, at: a, source: DomainError::ZeroNormQuaternion }
                if s == sensor && *t == 0.0 && *a == at),
            "{error:?}"
        );
        let message = error.to_string();
        assert!(message.contains(sensor) && message.contains("t=0") && message.contains("zero norm"), "{message}");
    }
    let mut far = vec![0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0];
    let error = p.add_measurement("mocap", 0.0, &far, &cov(6, 1e-4)).unwrap_err();
    assert!(matches!(error, Error::InvalidQuaternionReading { source: DomainError::NonUnitQuaternion { .. }, .. }));
    // nothing was attached or counted
    assert_eq!(p.counts("mocap").unwrap().attached + p.counts("ahrs").unwrap().attached, 0);
    assert_eq!(p.graph().factors().factors.len(), 0);
    // a typed-in (0.7071, 0, 0, 0.7071) is fine: normalized, not refused
    far[3..].copy_from_slice(&[0.7071, 0.0, 0.0, 0.7071]);
    let outcome = p.add_measurement("mocap", 0.0, &far, &cov(6, 1e-4)).unwrap();
    assert!(matches!(outcome, Outcome::Attached { .. }), "{outcome:?}");
}

#[test]
fn a_quaternion_reading_has_the_covariance_of_its_rotation_axes() {
    let mut p = problem();
    let pose = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    // 7×7 (the length of z) is the wrong shape: the covariance is of the 6-D error
    let error = p.add_measurement("mocap", 0.0, &pose, &cov(7, 1e-4)).unwrap_err();
    assert!(
        matches!(
            error,
            Error::ReadingCovariance { source: CovarianceError::WrongShape { expected: 6, rows: 7, cols: 7 }, .. }
        ),
        "{error:?}"
    );
    assert!(matches!(p.add_measurement("mocap", 0.0, &pose, &cov(6, 1e-4)).unwrap(), Outcome::Attached { .. }));
    let error = p.add_measurement("ahrs", 0.0, &[1.0, 0.0, 0.0, 0.0], &cov(4, 1e-4)).unwrap_err();
    assert!(matches!(error, Error::ReadingCovariance { source: CovarianceError::WrongShape { expected: 3, .. }, .. }));
    assert!(matches!(
        p.add_measurement("ahrs", 0.0, &[1.0, 0.0, 0.0, 0.0], &cov(3, 1e-4)).unwrap(),
        Outcome::Attached { .. }
    ));
}

#[test]
fn nominal_parameters_exist_fixed_from_add_sensor_and_add_parameter_enables_them() {
    let mut p = FusionProblem::new(ProblemConfig::default()).unwrap();
    p.add_sensor("gyro", "ANGULAR_VELOCITY", false).unwrap();
    p.add_sensor("accel", "LINEAR_ACCELERATION", false).unwrap();
    p.add_sensor("accel2", "LINEAR_ACCELERATION", false).unwrap();
    p.add_sensor("mag", "VECTOR_FIELD", false).unwrap();
    p.add_sensor("dvl", "LINEAR_VELOCITY", false).unwrap();
    for (name, value) in [
        ("gyro_gain", vec![1.0; 3]),
        ("gyro_bias", vec![0.0; 3]),
        ("accel_gain", vec![1.0; 3]),
        ("accel_bias", vec![0.0; 3]),
        ("dvl_gain", vec![1.0; 3]),
        ("dvl_bias", vec![0.0; 3]),
        ("gravity", vec![9.80665]),
        ("mag_A", vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
        ("mag_b", vec![0.0; 3]),
    ] {
        assert_eq!(p.get_parameter(name).unwrap(), value, "{name}");
        assert!(p.is_parameter_fixed(name).unwrap(), "{name} must start fixed");
    }
    // gravity is the world's: one parameter, no per-sensor copy
    assert!(p.get_parameter("accel_gravity").is_err());
    assert_eq!(p.parameter_names().iter().filter(|n| n.contains("gravity")).count(), 1);
    // enabling: the nominal placeholder takes the user's value and fixed flag (once)
    p.add_parameter("gyro_bias", Domain::Euclidean(3), &[0.01, 0.0, 0.0], false).unwrap();
    assert_eq!(p.get_parameter("gyro_bias").unwrap(), vec![0.01, 0.0, 0.0]);
    assert!(!p.is_parameter_fixed("gyro_bias").unwrap());
    assert!(matches!(
        p.add_parameter("gyro_bias", Domain::Euclidean(3), &[0.0; 3], false),
        Err(Error::DuplicateParameter { parameter: _ })
    ));
    p.add_parameter("gravity", Domain::Euclidean(1), &[9.81], false).unwrap();
    assert!(matches!(
        p.add_parameter("mag_A", Domain::Euclidean(3), &[1.0; 3], false),
        Err(Error::ParameterDomain { .. })
    ));
    // h has no nominal value: the magnetometer's readings need it
    let error = p.add_measurement("mag", 0.0, &[20.0, 0.0, -40.0], &cov(3, 0.1)).unwrap_err();
    assert!(matches!(&error, Error::MissingParameter { parameter, .. } if parameter == "mag_h"), "{error:?}");
    p.add_parameter("mag_h", Domain::Euclidean(3), &[20.0, 0.0, -40.0], true).unwrap();
    assert!(matches!(
        p.add_measurement("mag", 0.0, &[20.0, 0.0, -40.0], &cov(3, 0.1)).unwrap(),
        Outcome::Attached { .. }
    ));
}

#[test]
fn range_bearing_readings_have_two_or_three_values() {
    let mut p = FusionProblem::new(ProblemConfig::default()).unwrap();
    p.add_sensor("lidar", "FIXED_FEATURE_RANGE_BEARING", false).unwrap();
    p.add_parameter("lidar_Fposition", Domain::Euclidean(3), &[2.0, 1.0, 0.5], false).unwrap();
    assert!(matches!(p.add_measurement("lidar", 0.0, &[2.2, 0.46], &cov(2, 1e-3)).unwrap(), Outcome::Attached { .. }));
    assert!(matches!(
        p.add_measurement("lidar", 0.0, &[2.3, 0.46, 0.2], &cov(3, 1e-3)).unwrap(),
        Outcome::Attached { .. }
    ));
    let error = p.add_measurement("lidar", 0.0, &[2.3], &cov(1, 1e-3)).unwrap_err();
    assert!(matches!(&error, Error::WrongReadingSize { expected, got: 1, .. } if expected == &vec![2, 3]), "{error:?}");
    assert!(error.to_string().contains("2 or 3"), "{error}");
    // the covariance follows the reading's length
    let error = p.add_measurement("lidar", 0.0, &[2.3, 0.46, 0.2], &cov(2, 1e-3)).unwrap_err();
    assert!(matches!(error, Error::ReadingCovariance { source: CovarianceError::WrongShape { expected: 3, .. }, .. }));
}
