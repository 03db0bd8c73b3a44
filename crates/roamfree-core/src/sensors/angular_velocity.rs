//! `ANGULAR_VELOCITY`: angular rate of the sensor frame in its own axes (a gyroscope), order 1.
//!
//! ```text
//!   z = gain ⊙ ω_S + bias (3, rad/s, sensor frame)      e = gain ⊙ ω_S + bias − z
//! ```
//!
//! `ω_S = R_OSᵀ ω` from the constant body twist of the interval that contains the reading (the
//! paper's equation 7, with a gain). Parameters (⊙: per-axis product), both at their nominal
//! value until added: `<sensor>_gain` (3, nominal [1, 1, 1]) and `<sensor>_bias` (3, rad/s,
//! nominal 0). A gyroscope's misalignment q_OS is estimable too, when the motion turns about
//! more than one axis or another sensor sees the orientation.

use nalgebra::DVector;

use super::residual_parts::{bias, gain_bias_error, GAIN};
use super::{ParameterSpec, SensorState};
use crate::manifold::Scalar;

pub const PARAMETERS: &[ParameterSpec] = &[GAIN, bias("per-axis offset (rad/s)")];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    gain_bias_error(&state.angular_velocity, params, z)
}
