//! `LINEAR_ACCELERATION`: the specific force on the sensor in its own axes (an accelerometer:
//! it reads +g upwards at rest), order 2.
//!
//! ```text
//!   f = a_S − R_WSᵀ g_W,   g_W = [0, 0, −gravity]   (world z up)
//!   z = gain ⊙ f + bias (3, m/s², sensor frame)       e = gain ⊙ f + bias − z
//! ```
//!
//! `a_S = R_OSᵀ (a + α × S + ω × (ω × S))` from central differences of the three poses around
//! the reading (the middle one nearest to it; see `frame.rs`), `R_WS` at the middle pose.
//! Central differences of poses are the mean acceleration over roughly one pose period, which
//! is what an accelerometer that averages over its sample period reads. Parameters:
//! `<sensor>_gain` (3, nominal [1, 1, 1]), `<sensor>_bias` (3, m/s², nominal 0), and the world
//! parameter `gravity` (1, m/s², nominal 9.80665, shared by every sensor that reads it).

use nalgebra::{DVector, Vector3};

use super::residual_parts::{bias, gain_bias_error, GAIN};
use super::{ParameterScope, ParameterSpec, SensorState};
use crate::manifold::{so3, Domain, Scalar};

/// Standard gravity (m/s²), the nominal value of the world parameter `gravity`.
pub const STANDARD_GRAVITY: f64 = 9.80665;

pub const PARAMETERS: &[ParameterSpec] = &[
    GAIN,
    bias("per-axis offset (m/s²)"),
    ParameterSpec {
        suffix: "gravity",
        domain: Domain::Euclidean(1),
        nominal: Some(&[STANDARD_GRAVITY]),
        scope: ParameterScope::World,
        doc: "magnitude of gravity (m/s²), pointing along −z of the world frame",
    },
];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    let gravity_world = Vector3::new(T::zero(), T::zero(), -params[2][0]);
    let specific_force = state.acceleration - so3::rotate_inverse(&state.orientation, &gravity_world);
    gain_bias_error(&specific_force, params, z)
}
