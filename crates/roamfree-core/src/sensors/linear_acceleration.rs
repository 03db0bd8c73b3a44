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

use super::residual_parts::vector3;
use super::{ParameterScope, ParameterSpec, SensorState};
use crate::manifold::{so3, Domain, Scalar};

/// Standard gravity (m/s²), the nominal value of the world parameter `gravity`.
pub const STANDARD_GRAVITY: f64 = 9.80665;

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
        doc: "per-axis offset (m/s²)",
    },
    ParameterSpec {
        suffix: "gravity",
        domain: Domain::Euclidean(1),
        nominal: Some(&[STANDARD_GRAVITY]),
        scope: ParameterScope::World,
        doc: "magnitude of gravity (m/s²), pointing along −z of the world frame",
    },
];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    let (gain, bias, gravity) = (vector3(params[0]), vector3(params[1]), params[2][0]);
    let gravity_world = Vector3::new(T::zero(), T::zero(), -gravity);
    let specific_force = state.acceleration - so3::rotate_inverse(&state.orientation, &gravity_world);
    let predicted = gain.component_mul(&specific_force) + bias;
    DVector::from_fn(3, |i, _| predicted[i] - T::cst(z[i]))
}
