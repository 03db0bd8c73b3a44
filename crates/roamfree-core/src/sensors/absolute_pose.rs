//! `ABSOLUTE_POSE`: position and orientation of the sensor frame in the world frame (motion
//! capture, a SLAM or localization system's map pose, a GNSS/INS solution), order 0.
//!
//! ```text
//!   z = [p, q] (7: metres, world frame; unit quaternion w x y z rotating S into W)
//!   e = [ p_S − z_p,  log(z_q⁻¹ ⊗ q_WS) ]          (6)
//! ```
//!
//! The covariance is 6×6 and lives in the error's space: position (m², world axes), then the
//! rotation vector δ (rad², in the axes of the measured frame) of a reading perturbed on the
//! right, `z_q = q_WS ⊗ exp(δ)` — the same tangent as every SO(3) variable (manifold/mod.rs).
//! No parameters besides the placement (lever arm S, misalignment q_OS).

use nalgebra::DVector;

use super::residual_parts::{orientation_error, reading3, reading_quaternion};
use super::SensorState;
use crate::manifold::Scalar;

pub const ERROR_DIM: usize = 6;
/// Where the quaternion starts in `z`.
pub const QUATERNION_AT: usize = 3;

pub fn error<T: Scalar>(state: &SensorState<T>, z: &[f64]) -> DVector<T> {
    let position = state.position - reading3::<T>(z, 0);
    let rotation = orientation_error(&state.orientation, &reading_quaternion(z, QUATERNION_AT));
    DVector::from_iterator(ERROR_DIM, position.iter().chain(rotation.iter()).copied())
}
