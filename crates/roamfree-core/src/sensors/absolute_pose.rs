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

use super::model::{Evaluation, Order, SensorModel, SensorSpec};
use super::residual_parts::orientation_error;
use crate::manifold::Scalar;

#[derive(Clone, Copy, Debug, Default)]
pub struct AbsolutePose;

static SPEC: SensorSpec = SensorSpec::new(
    "ABSOLUTE_POSE",
    "pose of the sensor in the world frame (motion capture, localization against a map)",
    "[x, y, z, qw, qx, qy, qz] sensor pose in W; covariance 6×6 on [position (m), rotation vector (rad)]",
    &[7],
    Order::Pose,
)
.with_equation("e = [p_S − z_p, log(z_q⁻¹ ⊗ q_WS)]")
.with_quaternion_at(3);

impl SensorModel for AbsolutePose {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let position = r.state.position - r.z3(0);
        let rotation = orientation_error(&r.state.orientation, &r.z_quaternion(3));
        DVector::from_iterator(6, position.iter().chain(rotation.iter()).copied())
    }
}
