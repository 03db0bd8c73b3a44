//! `LINEAR_VELOCITY`: velocity of the sensor's origin in its own axes (a Doppler velocity log,
//! optical flow scaled to metres, a wheel-speed or radar velocity sensor), order 1.
//!
//! ```text
//!   z = gain ⊙ v_S + bias (3, m/s, sensor frame)        e = gain ⊙ v_S + bias − z
//! ```
//!
//! `v_S = R_OSᵀ (v + ω × S)` from the constant body twist of the interval that contains the
//! reading. Parameters (⊙: per-axis product), both at their nominal value until added:
//! `<sensor>_gain` (3, nominal [1, 1, 1]) and `<sensor>_bias` (3, m/s, nominal 0).

use nalgebra::DVector;

use super::model::{Evaluation, Order, ParameterSpec, SensorModel, SensorSpec};
use super::residual_parts::{bias, gain_bias_error, GAIN};
use crate::manifold::Scalar;

#[derive(Clone, Copy, Debug, Default)]
pub struct LinearVelocity;

const PARAMETERS: &[ParameterSpec] = &[GAIN, bias("per-axis offset (m/s)")];

static SPEC: SensorSpec = SensorSpec::new(
    "LINEAR_VELOCITY",
    "sensor-frame linear velocity with per-axis gain and bias (Doppler velocity log, optical flow)",
    "[vx, vy, vz] = gain ⊙ v_S + bias (m/s, sensor frame)",
    &[3],
    Order::Velocity,
)
.with_equation("e = gain ⊙ v_S + bias − z")
.with_parameters(PARAMETERS);

impl SensorModel for LinearVelocity {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        gain_bias_error(&r.state.velocity, r)
    }
}
