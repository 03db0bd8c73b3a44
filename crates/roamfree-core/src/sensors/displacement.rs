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

use nalgebra::DVector;

use super::model::{Evaluation, Order, SensorModel, SensorSpec};
use crate::manifold::{so3, Scalar};

#[derive(Clone, Copy, Debug, Default)]
pub struct Displacement;

static SPEC: SensorSpec = SensorSpec::new(
    "DISPLACEMENT",
    "pose of the sensor relative to its previous reading (visual / LiDAR odometry increments)",
    "[dx, dy, dz, qw, qx, qy, qz] sensor pose in the frame of its previous reading; covariance 6×6 on [dp (m), dθ (rad)]",
    &[7],
    Order::Relative,
)
.with_equation("e = [R_WS(t′)ᵀ (p_S(t) − p_S(t′)) − Δp, log(Δq⁻¹ ⊗ q_WS(t′)⁻¹ q_WS(t))]; the first reading is the reference")
.with_quaternion_at(3);

impl SensorModel for Displacement {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let previous = r.previous.as_ref().expect("a relative reading is evaluated with its previous state");
        let current = &r.state;
        let dp = so3::rotate_inverse(&previous.orientation, &(current.position - previous.position));
        let dq = previous.orientation.conjugate() * current.orientation;
        let rotation_error = so3::minus(&dq, &r.z_quaternion(3));
        let position_error = dp - r.z3(0);
        DVector::from_iterator(6, position_error.iter().chain(rotation_error.iter()).copied())
    }
}
