//! The list of built-in sensor models: one line per model. Everything that enumerates sensors —
//! the Python `SensorType` enum, the sensor table in the docs, the generic test suites — reads
//! this list, so a model added here is everywhere at once and a model missing a piece fails a
//! test rather than panicking at run time.

use std::sync::{Arc, OnceLock};

use super::edge::SensorKind;
use super::{
    absolute_orientation::AbsoluteOrientation, absolute_pose::AbsolutePose, absolute_position::AbsolutePosition,
    absolute_velocity::AbsoluteVelocity, ackermann::Ackermann, angular_velocity::AngularVelocity,
    diff_drive::DiffDrive, displacement::Displacement, fixed_feature_pose::FixedFeaturePose,
    fixed_feature_position::FixedFeaturePosition, fixed_feature_range_bearing::FixedFeatureRangeBearing,
    generic_odometer::GenericOdometer, linear_acceleration::LinearAcceleration, linear_velocity::LinearVelocity,
    omnidirectional::Omnidirectional, skid_steer::SkidSteer, vector_field::VectorField,
};

/// A shared handle on a sensor model.
pub type SensorKindRef = Arc<dyn SensorKind>;

/// The built-in models, in the order the documentation lists them.
pub fn builtin() -> &'static [SensorKindRef] {
    static MODELS: OnceLock<Vec<SensorKindRef>> = OnceLock::new();
    MODELS.get_or_init(|| {
        vec![
            Arc::new(DiffDrive),
            Arc::new(Ackermann),
            Arc::new(SkidSteer),
            Arc::new(Omnidirectional),
            Arc::new(GenericOdometer),
            Arc::new(AbsolutePosition),
            Arc::new(AbsolutePose),
            Arc::new(AbsoluteOrientation),
            Arc::new(AbsoluteVelocity),
            Arc::new(LinearVelocity),
            Arc::new(AngularVelocity),
            Arc::new(LinearAcceleration),
            Arc::new(VectorField),
            Arc::new(FixedFeaturePosition),
            Arc::new(FixedFeaturePose),
            Arc::new(FixedFeatureRangeBearing),
            Arc::new(Displacement),
        ]
    })
}

/// The built-in model of this name (case-insensitive).
pub fn find(name: &str) -> Option<SensorKindRef> {
    builtin().iter().find(|k| k.spec().name.eq_ignore_ascii_case(name)).cloned()
}
