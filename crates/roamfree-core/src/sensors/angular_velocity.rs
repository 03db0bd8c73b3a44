//! `ANGULAR_VELOCITY`: angular rate of the sensor frame in its own axes (a gyroscope), order 1.
//!
//! ```text
//!   z = gain ⊙ ω_S + bias (3, rad/s, sensor frame)      e = gain ⊙ ω_S + bias − z
//! ```
//!
//! `ω_S = R_OSᵀ ω` from the constant body twist of the interval that contains the reading (the
//! paper's equation 7, with a gain). Parameters (⊙: per-axis product), both at their nominal
//! value until added: `<sensor>_gain` (3, nominal [1, 1, 1]) and `<sensor>_bias` (3, rad/s,
//! nominal 0). A gyroscope's misalignment q_OS is estimable too, when the motion turns about
//! more than one axis or another sensor sees the orientation.

use nalgebra::DVector;

use super::model::{Evaluation, Order, ParameterSpec, SensorModel, SensorSpec};
use super::residual_parts::{bias, gain_bias_error, GAIN};
use crate::manifold::Scalar;

#[derive(Clone, Copy, Debug, Default)]
pub struct AngularVelocity;

const PARAMETERS: &[ParameterSpec] = &[GAIN, bias("per-axis offset (rad/s)")];

static SPEC: SensorSpec = SensorSpec::new(
    "ANGULAR_VELOCITY",
    "gyroscope: sensor-frame angular velocity with per-axis gain and bias",
    "[ωx, ωy, ωz] = gain ⊙ ω_S + bias (rad/s, sensor frame)",
    &[3],
    Order::Velocity,
)
.with_equation("e = gain ⊙ ω_S + bias − z")
.with_parameters(PARAMETERS);

impl SensorModel for AngularVelocity {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        gain_bias_error(&r.state.angular_velocity, r)
    }
}
