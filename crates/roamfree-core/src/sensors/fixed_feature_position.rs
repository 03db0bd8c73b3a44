//! `FIXED_FEATURE_POSITION`: the position of a world-fixed feature (a fiducial marker, a
//! landmark) measured in the sensor frame, order 0.
//!
//! ```text
//!   z = F_S (3, metres, sensor frame)    e = R_WSᵀ (F − p_S) − z
//! ```
//!
//! Parameter `<sensor>_Fposition`: the feature's position F in the world frame (no default:
//! the user gives a guess, e.g. from the first sighting).

use nalgebra::{DVector, Vector3};

use super::{ParameterScope, ParameterSpec, SensorState};
use crate::manifold::{so3, Domain, Scalar};

pub const PARAMETERS: &[ParameterSpec] = &[ParameterSpec {
    suffix: "Fposition",
    domain: Domain::Euclidean(3),
    nominal: None,
    scope: ParameterScope::Sensor,
    doc: "position of the feature in the world frame (m)",
}];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    let f = Vector3::new(params[0][0], params[0][1], params[0][2]);
    let predicted = so3::rotate_inverse(&state.orientation, &(f - state.position));
    DVector::from_fn(3, |i, _| predicted[i] - T::cst(z[i]))
}
