//! `DISPLACEMENT`: the relative pose of the sensor frame between its previous and its current
//! reading (visual or LiDAR odometry reporting increments).
//!
//! ```text
//!   z = [Δp (3, m, in the sensor frame at the previous reading), Δq (4, w x y z)]
//!   T̂ = T_WS(t_prev)⁻¹ T_WS(t):   Δp̂ = R_WS(t_prev)ᵀ (p_S(t) − p_S(t_prev)),   Δq̂ = q_WS(t_prev)⁻¹ ⊗ q_WS(t)
//!   e = [Δp̂ − Δp,  log(Δq⁻¹ ⊗ Δq̂)]       (6; covariance 6×6 on [δp (m), δθ (rad)])
//! ```
//!
//! Each end is a pose node chosen like an order-0 reading (the nearest to the reading's time):
//! the first reading of the sensor only sets the reference; readings must arrive in order.

use nalgebra::{DVector, Vector3};

use super::SensorState;
use crate::manifold::{so3, Scalar};

pub const ERROR_DIM: usize = 6;

pub fn error<T: Scalar>(previous: &SensorState<T>, current: &SensorState<T>, z: &[f64]) -> DVector<T> {
    let dp = so3::rotate_inverse(&previous.orientation, &(current.position - previous.position));
    let dq = previous.orientation.conjugate() * current.orientation;
    let zq = so3::from_slice(&[T::cst(z[3]), T::cst(z[4]), T::cst(z[5]), T::cst(z[6])]);
    let rotation_error = so3::minus(&dq, &zq);
    let position_error = dp - Vector3::new(T::cst(z[0]), T::cst(z[1]), T::cst(z[2]));
    DVector::from_fn(ERROR_DIM, |i, _| if i < 3 { position_error[i] } else { rotation_error[i - 3] })
}
