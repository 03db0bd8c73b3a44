//! `VECTOR_FIELD`: a world-fixed vector field seen in the sensor frame (a magnetometer, an
//! accelerometer at rest used as a gravity-direction sensor), order 0: the paper's equation 2.
//!
//! ```text
//!   z = A R_WSᵀ h + b (3, the field's units, e.g. µT or gauss; sensor frame)
//!   e = A R_WSᵀ h + b − z
//! ```
//!
//! Parameters: `<sensor>_A` (MATRIX_3D: 9 values, row-major, nominal identity) — soft-iron
//! distortion and axis scale/non-orthogonality; `<sensor>_b` (3, nominal 0) — hard-iron bias;
//! `<sensor>_h` (3, the field in the world frame; no nominal: the user adds it, e.g. the local
//! Earth field from a geomagnetic model, and may estimate it).

use nalgebra::{DVector, Matrix3};

use super::residual_parts::vector3;
use super::{ParameterScope, ParameterSpec, SensorState};
use crate::manifold::{so3, Domain, Scalar};

pub const PARAMETERS: &[ParameterSpec] = &[
    ParameterSpec {
        suffix: "A",
        domain: Domain::Euclidean(9),
        nominal: Some(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
        scope: ParameterScope::Sensor,
        doc: "distortion matrix (soft iron, scale, non-orthogonality), 3×3 row-major",
    },
    ParameterSpec {
        suffix: "b",
        domain: Domain::Euclidean(3),
        nominal: Some(&[0.0, 0.0, 0.0]),
        scope: ParameterScope::Sensor,
        doc: "bias (hard iron), in the field's units",
    },
    ParameterSpec {
        suffix: "h",
        domain: Domain::Euclidean(3),
        nominal: None,
        scope: ParameterScope::Sensor,
        doc: "the field in the world frame, in its units",
    },
];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    let a = Matrix3::from_row_slice(&params[0][..9]);
    let (b, h) = (vector3(params[1]), vector3(params[2]));
    let predicted = a * so3::rotate_inverse(&state.orientation, &h) + b;
    DVector::from_fn(3, |i, _| predicted[i] - T::cst(z[i]))
}
