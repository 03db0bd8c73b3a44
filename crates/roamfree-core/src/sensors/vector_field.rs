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

use super::model::{Evaluation, Order, ParameterSpec, SensorModel, SensorSpec};
use crate::manifold::{so3, Domain, Scalar};

#[derive(Clone, Copy, Debug, Default)]
pub struct VectorField;

const PARAMETERS: &[ParameterSpec] = &[
    ParameterSpec::with_nominal(
        "A",
        Domain::Euclidean(9),
        &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "distortion matrix (soft iron, scale, non-orthogonality), 3×3 row-major",
    ),
    ParameterSpec::with_nominal("b", Domain::Euclidean(3), &[0.0, 0.0, 0.0], "bias (hard iron), in the field's units"),
    ParameterSpec::required(
        "h",
        Domain::Euclidean(3),
        &[0.22, 0.0, -0.42],
        "the field in the world frame, in its units",
    ),
];

static SPEC: SensorSpec = SensorSpec::new(
    "VECTOR_FIELD",
    "a world-fixed vector field seen in the sensor frame: magnetometer, gravity direction (the paper's eq. 2)",
    "[x, y, z] = A R_WSᵀ h + b, in the field's units (sensor frame)",
    &[3],
    Order::Pose,
)
.with_equation("e = A R_WSᵀ h + b − z (the paper's eq. 2)")
.with_parameters(PARAMETERS);

impl SensorModel for VectorField {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let a = Matrix3::from_row_slice(&r.parameters.get("A")[..9]);
        let (b, h) = (r.parameters.vector3("b"), r.parameters.vector3("h"));
        let predicted = a * so3::rotate_inverse(&r.state.orientation, &h) + b;
        DVector::from_fn(3, |i, _| predicted[i] - r.z(i))
    }
}
