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

use super::model::{Evaluation, Order, SensorModel, SensorSpec};
use super::residual_parts::orientation_error;
use crate::manifold::Scalar;

#[derive(Clone, Copy, Debug, Default)]
pub struct AbsoluteOrientation;

static SPEC: SensorSpec = SensorSpec::new(
    "ABSOLUTE_ORIENTATION",
    "orientation of the sensor in the world frame (AHRS)",
    "[qw, qx, qy, qz] sensor orientation in W; covariance 3×3 on the rotation vector (rad²)",
    &[4],
    Order::Pose,
)
.with_equation("e = log(z_q⁻¹ ⊗ q_WS)")
.with_quaternion_at(0);

impl SensorModel for AbsoluteOrientation {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let rotation = orientation_error(&r.state.orientation, &r.z_quaternion(0));
        DVector::from_column_slice(rotation.as_slice())
    }
}
