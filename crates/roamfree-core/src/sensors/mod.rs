//! Sensors: the abstract sensor ([`frame`]), the plug-in interface of logical sensors
//! ([`model`]), one file per built-in model, their [`registry`], and a reading as a factor
//! ([`edge`]).
//!
//! A reading of a sensor becomes one factor over
//!
//! ```text
//!   [robot poses (by the sensor's order)] + [displacement S] + [misalignment q_OS]
//!   + [the sensor's own parameters, as its spec lists them] (+ [its latency])
//! ```
//!
//! The factor predicts the sensor frame's kinematic state from the poses and the placement
//! (written once, in [`frame`]) and hands it to the model's error function (the paper's
//! equation 1, `e = ẑ(x_S) − z`).
//!
//! Adding a sensor: one file with a type implementing [`SensorModel`], and one line in
//! [`registry`] (see `docs/adding-a-sensor.md`).

pub mod absolute_orientation;
pub mod absolute_pose;
pub mod absolute_position;
pub mod absolute_velocity;
pub mod ackermann;
pub mod angular_velocity;
pub mod diff_drive;
pub mod displacement;
pub mod edge;
pub mod fixed_feature_pose;
pub mod fixed_feature_position;
pub mod fixed_feature_range_bearing;
pub mod frame;
pub mod generic_odometer;
pub mod linear_acceleration;
pub mod linear_velocity;
pub mod model;
pub mod numeric;
pub mod omnidirectional;
pub mod registry;
pub mod residual_parts;
pub mod skid_steer;
pub mod vector_field;

use crate::manifold::Domain;

pub use edge::{evaluate_reading, EdgeLayout, PoseInputs, SensorEdge, SensorKind, Slot};
pub use frame::{predict_sensor_state, SensorState};
pub use model::{Evaluation, Order, ParameterScope, ParameterSpec, ParameterValues, SensorModel, SensorSpec, Twist};
pub use numeric::{ErrorFunction, NumericSensor};
pub use registry::SensorKindRef;

/// Domain of the displacement parameter `<sensor>_displacement` (metres, in the robot frame).
pub const DISPLACEMENT_DOMAIN: Domain = Domain::Euclidean(3);
/// Domain of the misalignment parameter `<sensor>_misalignment` (q_OS, w x y z).
pub const MISALIGNMENT_DOMAIN: Domain = Domain::SO3;
