//! Sensors: the abstract sensor ([`frame`]) and the logical sensors, one file per measurement
//! domain, each with its error function `e = ẑ(x_S) − z` (the paper's equation 1), its
//! calibration parameters and, for forward-kinematic sensors, the body twist its reading implies.
//!
//! A reading becomes one factor over
//!
//! ```text
//!   [robot poses (1, 2 or 3, by the sensor's order)] + [displacement S] + [misalignment q_OS]
//!   + [the sensor's own parameters, in the order of `SensorType::parameters`]
//! ```
//!
//! [`SensorEdge`] is that factor's [`Residual`]: it predicts the sensor state from the poses and
//! the placement (written once, in [`frame`]) and hands it to the logical sensor's error function.

pub mod absolute_orientation;
pub mod absolute_pose;
pub mod absolute_position;
pub mod absolute_velocity;
pub mod ackermann;
pub mod angular_velocity;
pub mod constraints;
pub mod diff_drive;
pub mod displacement;
pub mod fixed_feature_pose;
pub mod fixed_feature_position;
pub mod fixed_feature_range_bearing;
pub mod frame;
pub mod generic_odometer;
pub mod linear_acceleration;
pub mod linear_velocity;
pub mod omnidirectional;
pub mod residual_parts;
pub mod skid_steer;
pub mod timed;
pub mod vector_field;

use nalgebra::{DMatrix, DVector, Vector3};

use crate::manifold::{Domain, Scalar};
use crate::solve::Residual;

pub use frame::{predict_sensor_state, SensorState};

/// Whose parameter it is: the sensor's own (`<sensor>_<suffix>`) or the world's (`<suffix>`,
/// shared by every sensor that reads it, e.g. gravity).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParameterScope {
    Sensor,
    World,
}

/// A calibration parameter a logical sensor reads.
#[derive(Clone, Copy, Debug)]
pub struct ParameterSpec {
    pub suffix: &'static str,
    pub domain: Domain,
    /// The value it takes when the user does not add it (held fixed there); `None`: the user
    /// must add it before the sensor's readings.
    pub nominal: Option<&'static [f64]>,
    pub scope: ParameterScope,
    pub doc: &'static str,
}

impl ParameterSpec {
    /// The parameter's name for the sensor `sensor`.
    pub fn name_for(&self, sensor: &str) -> String {
        match self.scope {
            ParameterScope::Sensor => format!("{sensor}_{}", self.suffix),
            ParameterScope::World => self.suffix.to_string(),
        }
    }
}

/// The kinds of logical sensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SensorType {
    AbsolutePosition,
    DiffDriveKinematic,
    GenericOdometer,
    FixedFeaturePosition,
    Displacement,
    AckermannKinematic,
    SkidSteerKinematic,
    OmnidirectionalKinematic,
    AbsolutePose,
    AbsoluteOrientation,
    AbsoluteVelocity,
    LinearVelocity,
    AngularVelocity,
    LinearAcceleration,
    VectorField,
    FixedFeaturePose,
    FixedFeatureRangeBearing,
}

impl SensorType {
    pub const ALL: [SensorType; 17] = [
        SensorType::AbsolutePosition,
        SensorType::DiffDriveKinematic,
        SensorType::GenericOdometer,
        SensorType::FixedFeaturePosition,
        SensorType::Displacement,
        SensorType::AckermannKinematic,
        SensorType::SkidSteerKinematic,
        SensorType::OmnidirectionalKinematic,
        SensorType::AbsolutePose,
        SensorType::AbsoluteOrientation,
        SensorType::AbsoluteVelocity,
        SensorType::LinearVelocity,
        SensorType::AngularVelocity,
        SensorType::LinearAcceleration,
        SensorType::VectorField,
        SensorType::FixedFeaturePose,
        SensorType::FixedFeatureRangeBearing,
    ];

    /// The name used in the Python API and configuration files.
    pub fn name(&self) -> &'static str {
        match self {
            SensorType::AbsolutePosition => "ABSOLUTE_POSITION",
            SensorType::DiffDriveKinematic => "DIFF_DRIVE_KINEMATIC",
            SensorType::GenericOdometer => "GENERIC_ODOMETER",
            SensorType::FixedFeaturePosition => "FIXED_FEATURE_POSITION",
            SensorType::Displacement => "DISPLACEMENT",
            SensorType::AckermannKinematic => "ACKERMANN_KINEMATIC",
            SensorType::SkidSteerKinematic => "SKID_STEER_KINEMATIC",
            SensorType::OmnidirectionalKinematic => "OMNIDIRECTIONAL_KINEMATIC",
            SensorType::AbsolutePose => "ABSOLUTE_POSE",
            SensorType::AbsoluteOrientation => "ABSOLUTE_ORIENTATION",
            SensorType::AbsoluteVelocity => "ABSOLUTE_VELOCITY",
            SensorType::LinearVelocity => "LINEAR_VELOCITY",
            SensorType::AngularVelocity => "ANGULAR_VELOCITY",
            SensorType::LinearAcceleration => "LINEAR_ACCELERATION",
            SensorType::VectorField => "VECTOR_FIELD",
            SensorType::FixedFeaturePose => "FIXED_FEATURE_POSE",
            SensorType::FixedFeatureRangeBearing => "FIXED_FEATURE_RANGE_BEARING",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name().eq_ignore_ascii_case(name))
    }

    /// The lengths a reading `z` may have (e.g. range-bearing with or without elevation).
    pub fn measurement_dims(&self) -> Vec<usize> {
        match self {
            SensorType::OmnidirectionalKinematic => omnidirectional::MEASUREMENT_DIMS.to_vec(),
            SensorType::FixedFeatureRangeBearing => {
                vec![fixed_feature_range_bearing::PLANAR_DIM, fixed_feature_range_bearing::SPATIAL_DIM]
            }
            _ => vec![self.measurement_dim()],
        }
    }

    /// Length of the error vector for a reading of length `z_len`.
    pub fn error_dim_for(&self, z_len: usize) -> usize {
        match self {
            SensorType::DiffDriveKinematic => diff_drive::ERROR_DIM,
            SensorType::Displacement => displacement::ERROR_DIM,
            SensorType::AckermannKinematic => ackermann::ERROR_DIM,
            SensorType::SkidSteerKinematic => skid_steer::ERROR_DIM,
            SensorType::OmnidirectionalKinematic => omnidirectional::error_dim_for(z_len),
            SensorType::AbsolutePose => absolute_pose::ERROR_DIM,
            SensorType::AbsoluteOrientation => absolute_orientation::ERROR_DIM,
            SensorType::FixedFeaturePose => fixed_feature_pose::ERROR_DIM,
            _ => z_len,
        }
    }

    /// Length of a reading `z` (the first of [`Self::measurement_dims`]).
    pub fn measurement_dim(&self) -> usize {
        match self {
            SensorType::AbsolutePosition => 3,
            SensorType::DiffDriveKinematic => 2,
            SensorType::GenericOdometer => 6,
            SensorType::FixedFeaturePosition => 3,
            SensorType::Displacement => 7,
            SensorType::AckermannKinematic | SensorType::SkidSteerKinematic => 2,
            SensorType::OmnidirectionalKinematic => omnidirectional::MEASUREMENT_DIMS[0],
            SensorType::AbsolutePose => 7,
            SensorType::AbsoluteOrientation => 4,
            SensorType::AbsoluteVelocity => 3,
            SensorType::LinearVelocity => 3,
            SensorType::AngularVelocity => 3,
            SensorType::LinearAcceleration => 3,
            SensorType::VectorField => 3,
            SensorType::FixedFeaturePose => 7,
            SensorType::FixedFeatureRangeBearing => fixed_feature_range_bearing::PLANAR_DIM,
        }
    }

    /// Length of the error vector for a reading of length [`Self::measurement_dim`].
    pub fn error_dim(&self) -> usize {
        self.error_dim_for(self.measurement_dim())
    }

    /// 0: constrains a pose; 1: velocities (two poses); 2: accelerations (three poses).
    pub fn order(&self) -> usize {
        match self {
            SensorType::AbsolutePosition
            | SensorType::FixedFeaturePosition
            | SensorType::Displacement
            | SensorType::AbsolutePose
            | SensorType::AbsoluteOrientation
            | SensorType::VectorField
            | SensorType::FixedFeaturePose
            | SensorType::FixedFeatureRangeBearing => 0,
            SensorType::DiffDriveKinematic
            | SensorType::GenericOdometer
            | SensorType::AckermannKinematic
            | SensorType::SkidSteerKinematic
            | SensorType::OmnidirectionalKinematic
            | SensorType::AbsoluteVelocity
            | SensorType::LinearVelocity
            | SensorType::AngularVelocity => 1,
            SensorType::LinearAcceleration => 2,
        }
    }

    /// Whether a reading relates the sensor's previous reading to this one (two order-0 ends)
    /// rather than consecutive poses.
    pub fn is_relative(&self) -> bool {
        matches!(self, SensorType::Displacement)
    }

    /// How many pose nodes one reading's factor touches.
    pub fn pose_count(&self) -> usize {
        if self.is_relative() {
            2
        } else {
            self.order() + 1
        }
    }

    /// Size of a reading's covariance: the reading's length, less one for a quaternion in it
    /// (whose uncertainty is a 3-vector in its tangent space).
    pub fn covariance_dim(&self, z_len: usize) -> usize {
        z_len.saturating_sub(usize::from(self.quaternion_in_reading().is_some()))
    }

    /// Where a unit quaternion (w x y z) starts in `z`, for the sensors whose reading has one.
    pub fn quaternion_in_reading(&self) -> Option<usize> {
        match self {
            SensorType::Displacement => Some(3),
            SensorType::AbsolutePose => Some(absolute_pose::QUATERNION_AT),
            SensorType::AbsoluteOrientation => Some(0),
            SensorType::FixedFeaturePose => Some(fixed_feature_pose::QUATERNION_AT),
            _ => None,
        }
    }

    pub fn parameters(&self) -> &'static [ParameterSpec] {
        match self {
            SensorType::AbsolutePosition | SensorType::Displacement => &[],
            SensorType::DiffDriveKinematic => diff_drive::PARAMETERS,
            SensorType::GenericOdometer => &[],
            SensorType::FixedFeaturePosition => fixed_feature_position::PARAMETERS,
            SensorType::AckermannKinematic => ackermann::PARAMETERS,
            SensorType::SkidSteerKinematic => skid_steer::PARAMETERS,
            SensorType::OmnidirectionalKinematic => omnidirectional::PARAMETERS,
            SensorType::AbsolutePose | SensorType::AbsoluteOrientation | SensorType::AbsoluteVelocity => &[],
            SensorType::LinearVelocity => linear_velocity::PARAMETERS,
            SensorType::AngularVelocity => angular_velocity::PARAMETERS,
            SensorType::LinearAcceleration => linear_acceleration::PARAMETERS,
            SensorType::VectorField => vector_field::PARAMETERS,
            SensorType::FixedFeaturePose => fixed_feature_pose::PARAMETERS,
            SensorType::FixedFeatureRangeBearing => fixed_feature_range_bearing::PARAMETERS,
        }
    }

    /// Whether its readings can predict the next pose (and so the sensor can be the master).
    pub fn is_kinematic(&self) -> bool {
        matches!(
            self,
            SensorType::DiffDriveKinematic
                | SensorType::GenericOdometer
                | SensorType::AckermannKinematic
                | SensorType::SkidSteerKinematic
                | SensorType::OmnidirectionalKinematic
        )
    }

    /// `e(x_S, params, z)`.
    pub fn error<T: Scalar>(&self, state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
        match self {
            SensorType::AbsolutePosition => absolute_position::error(state, z),
            SensorType::DiffDriveKinematic => diff_drive::error(state, params, z),
            SensorType::GenericOdometer => generic_odometer::error(state, z),
            SensorType::FixedFeaturePosition => fixed_feature_position::error(state, params, z),
            SensorType::Displacement => unreachable!("a relative sensor's error takes two states: SensorEdge"),
            SensorType::AckermannKinematic => ackermann::error(state, params, z),
            SensorType::SkidSteerKinematic => skid_steer::error(state, params, z),
            SensorType::OmnidirectionalKinematic => omnidirectional::error(state, params, z),
            SensorType::AbsolutePose => absolute_pose::error(state, z),
            SensorType::AbsoluteOrientation => absolute_orientation::error(state, z),
            SensorType::AbsoluteVelocity => absolute_velocity::error(state, z),
            SensorType::LinearVelocity => linear_velocity::error(state, params, z),
            SensorType::AngularVelocity => angular_velocity::error(state, params, z),
            SensorType::LinearAcceleration => linear_acceleration::error(state, params, z),
            SensorType::VectorField => vector_field::error(state, params, z),
            SensorType::FixedFeaturePose => fixed_feature_pose::error(state, params, z),
            SensorType::FixedFeatureRangeBearing => fixed_feature_range_bearing::error(state, params, z),
        }
    }

    /// For kinematic sensors: the sensor-frame twist `(v_S, ω_S)` the reading implies.
    pub fn sensor_twist(&self, params: &[&[f64]], z: &[f64]) -> Option<(Vector3<f64>, Vector3<f64>)> {
        match self {
            SensorType::DiffDriveKinematic => Some(diff_drive::sensor_twist(params, z)),
            SensorType::GenericOdometer => Some(generic_odometer::sensor_twist(z)),
            SensorType::AckermannKinematic => Some(ackermann::sensor_twist(params, z)),
            SensorType::SkidSteerKinematic => Some(skid_steer::sensor_twist(params, z)),
            SensorType::OmnidirectionalKinematic => Some(omnidirectional::sensor_twist(params, z)),
            _ => None,
        }
    }

    /// Covariance of the error vector given the covariance of the reading (they differ only
    /// where the error has components the reading does not carry, such as the no-slip
    /// constraints of wheeled kinematics, whose standard deviations are `constraint_std`).
    pub fn error_covariance(&self, reading_cov: &DMatrix<f64>, constraint_std: &[f64]) -> DMatrix<f64> {
        match self {
            SensorType::DiffDriveKinematic
            | SensorType::AckermannKinematic
            | SensorType::SkidSteerKinematic
            | SensorType::OmnidirectionalKinematic => constraints::error_covariance(reading_cov, constraint_std),
            _ => reading_cov.clone(),
        }
    }

    /// Default standard deviations of the kinematic constraints the error adds (empty if none).
    pub fn default_constraint_std(&self) -> &'static [f64] {
        match self {
            SensorType::DiffDriveKinematic => diff_drive::DEFAULT_CONSTRAINT_STD,
            SensorType::AckermannKinematic => ackermann::DEFAULT_CONSTRAINT_STD,
            SensorType::SkidSteerKinematic => skid_steer::DEFAULT_CONSTRAINT_STD,
            SensorType::OmnidirectionalKinematic => omnidirectional::DEFAULT_CONSTRAINT_STD,
            _ => &[],
        }
    }
}

/// Domain of the displacement parameter `<sensor>_displacement` (metres, in the robot frame).
pub const DISPLACEMENT_DOMAIN: Domain = Domain::Euclidean(3);
/// Domain of the misalignment parameter `<sensor>_misalignment` (q_OS, w x y z).
pub const MISALIGNMENT_DOMAIN: Domain = Domain::SO3;

/// The residual of one reading: variables are `[poses…, displacement, misalignment, params…]`.
#[derive(Clone, Debug)]
pub struct SensorEdge {
    pub sensor_type: SensorType,
    pub z: Vec<f64>,
    /// Timestamps of the poses, oldest first.
    pub pose_times: Vec<f64>,
}

impl Residual for SensorEdge {
    fn dim(&self) -> usize {
        self.sensor_type.error_dim_for(self.z.len())
    }

    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let n = self.pose_times.len();
        let poses: Vec<&[T]> = x[..n].iter().map(|v| v.as_slice()).collect();
        if self.sensor_type.is_relative() {
            let at = |i: usize| predict_sensor_state(&poses[i..=i], &self.pose_times[i..=i], &x[n], &x[n + 1]);
            return displacement::error(&at(0), &at(1), &self.z);
        }
        let state = predict_sensor_state(&poses, &self.pose_times, &x[n], &x[n + 1]);
        let params: Vec<&[T]> = x[n + 2..].iter().map(|v| v.as_slice()).collect();
        self.sensor_type.error(&state, &params, &self.z)
    }

    fn name(&self) -> &'static str {
        self.sensor_type.name()
    }
}
