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
        doc: "per-axis offset (rad/s)",
    },
];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    let (gain, bias) = (vector3(params[0]), vector3(params[1]));
    let predicted = gain.component_mul(&state.angular_velocity) + bias;
    DVector::from_fn(3, |i, _| predicted[i] - T::cst(z[i]))
}
