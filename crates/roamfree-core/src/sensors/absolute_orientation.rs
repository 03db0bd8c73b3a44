//! `ABSOLUTE_ORIENTATION`: orientation of the sensor frame in the world frame (an AHRS's
//! fused output, a compass-and-tilt unit), order 0.
//!
//! ```text
//!   z = q (4: unit quaternion w x y z rotating S into W)     e = log(z_q⁻¹ ⊗ q_WS)   (3)
//! ```
//!
//! `q_WS = q ⊗ q_OS`: the misalignment q_OS is how the unit sits on the robot (estimable).
//! The covariance is 3×3, of the rotation vector δ (rad², in the axes of the measured frame)
//! of a reading perturbed on the right, `z_q = q_WS ⊗ exp(δ)`. No parameters.

use nalgebra::DVector;

use super::residual_parts::{orientation_error, reading_quaternion};
use super::SensorState;
use crate::manifold::Scalar;

pub const ERROR_DIM: usize = 3;

pub fn error<T: Scalar>(state: &SensorState<T>, z: &[f64]) -> DVector<T> {
    let rotation = orientation_error(&state.orientation, &reading_quaternion(z, 0));
    DVector::from_column_slice(rotation.as_slice())
}
