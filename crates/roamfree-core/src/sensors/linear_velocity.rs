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

use super::residual_parts::vector3;
use super::{ParameterScope, ParameterSpec, SensorState};
use crate::manifold::{Domain, Scalar};

pub const PARAMETERS: &[ParameterSpec] = &[
    ParameterSpec {
        suffix: "gain",
        domain: Domain::Euclidean(3),
        nominal: Some(&[1.0, 1.0, 1.0]),
        scope: ParameterScope::Sensor,
        doc: "per-axis scale factor (dimensionless)",
    },
    ParameterSpec {
        suffix: "bias",
        domain: Domain::Euclidean(3),
        nominal: Some(&[0.0, 0.0, 0.0]),
        scope: ParameterScope::Sensor,
        doc: "per-axis offset (m/s)",
    },
];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    let (gain, bias) = (vector3(params[0]), vector3(params[1]));
    let predicted = gain.component_mul(&state.velocity) + bias;
    DVector::from_fn(3, |i, _| predicted[i] - T::cst(z[i]))
}
