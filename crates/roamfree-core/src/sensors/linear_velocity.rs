//! `LINEAR_VELOCITY`: velocity of the sensor's origin in its own axes (a Doppler velocity log,
//! optical flow scaled to metres, a wheel-speed or radar velocity sensor), order 1.
//!
//! ```text
//!   z = gain ⊙ v_S + bias (3, m/s, sensor frame)        e = gain ⊙ v_S + bias − z
//! ```
//!
//! `v_S = R_OSᵀ (v + ω × S)` from the constant body twist of the interval that contains the
//! reading. Parameters (⊙: per-axis product), both at their nominal value until added:
//! `<sensor>_gain` (3, nominal [1, 1, 1]) and `<sensor>_bias` (3, m/s, nominal 0).

use nalgebra::DVector;

use super::residual_parts::{bias, gain_bias_error, GAIN};
use super::{ParameterSpec, SensorState};
use crate::manifold::Scalar;

pub const PARAMETERS: &[ParameterSpec] = &[GAIN, bias("per-axis offset (m/s)")];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    gain_bias_error(&state.velocity, params, z)
}
