//! Small pieces the logical sensors' error functions share, generic over the scalar.
//!
//! * [`orientation_error`]: `log(z_q⁻¹ ⊗ q)` — the rotation vector (radians, in the frame of the
//!   reading) that takes the measured orientation to the predicted one, so that a reading
//!   perturbed on the right, `z_q ⊗ exp(δ)`, gives the error `−δ` (the same sign convention,
//!   `e = ẑ − z`, as every Euclidean component). Its covariance is the 3×3 covariance of `δ`.
//! * [`wrap_angle`]: an angle difference brought to (−π, π], so that a bearing of 3.1 rad read
//!   as −3.1 rad is an error of −0.083 rad, not 6.2 rad. The multiple of 2π is chosen on the
//!   real part, so derivatives pass through unchanged.
//! * [`GAIN`], [`bias`], [`gain_bias_error`]: the per-axis scale and offset of the sensors that
//!   read `z = gain ⊙ x + bias` (velocity, angular rate, specific force).

use nalgebra::{DVector, Quaternion, Vector3};

use super::model::{Evaluation, ParameterSpec};
use crate::manifold::{so3, Domain, Scalar};

/// `<sensor>_gain`: per-axis scale factor, nominal 1.
pub const GAIN: ParameterSpec = ParameterSpec::with_nominal(
    "gain",
    Domain::Euclidean(3),
    &[1.0, 1.0, 1.0],
    "per-axis scale factor (dimensionless)",
);

/// `<sensor>_bias`: per-axis offset, nominal 0; `doc` gives its unit.
pub const fn bias(doc: &'static str) -> ParameterSpec {
    ParameterSpec::with_nominal("bias", Domain::Euclidean(3), &[0.0, 0.0, 0.0], doc)
}

/// `e = gain ⊙ x + bias − z`.
pub fn gain_bias_error<T: Scalar>(x: &Vector3<T>, reading: &Evaluation<'_, T>) -> DVector<T> {
    let p = &reading.parameters;
    let predicted = p.vector3("gain").component_mul(x) + p.vector3("bias");
    DVector::from_fn(3, |i, _| predicted[i] - reading.z(i))
}

/// `log(z_q⁻¹ ⊗ predicted)`.
pub fn orientation_error<T: Scalar>(predicted: &Quaternion<T>, measured: &Quaternion<T>) -> Vector3<T> {
    so3::minus(predicted, measured)
}

/// `a` wrapped to (−π, π].
pub fn wrap_angle<T: Scalar>(a: T) -> T {
    let two_pi = 2.0 * std::f64::consts::PI;
    let turns = ((std::f64::consts::PI - a.re()) / two_pi).floor();
    a + T::cst(two_pi * turns)
}
