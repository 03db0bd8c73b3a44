//! `LINEAR_ACCELERATION`: the specific force on the sensor in its own axes (an accelerometer:
//! it reads +g upwards at rest), order 2.
//!
//! ```text
//!   f = a_S − R_WSᵀ g_W,   g_W = [0, 0, −gravity]   (world z up)
//!   z = gain ⊙ f + bias (3, m/s², sensor frame)       e = gain ⊙ f + bias − z
//! ```
//!
//! `a_S = R_OSᵀ (a + α × S + ω × (ω × S))` from central differences of the three poses around
//! the reading (the middle one nearest to it; see `frame.rs`), `R_WS` at the middle pose.
//! Central differences of poses are the mean acceleration over roughly one pose period, which
//! is what an accelerometer that averages over its sample period reads. Parameters:
//! `<sensor>_gain` (3, nominal [1, 1, 1]), `<sensor>_bias` (3, m/s², nominal 0), and the world
//! parameter `gravity` (1, m/s², nominal 9.80665, shared by every sensor that reads it).

use nalgebra::{DVector, Vector3};

use super::model::{Evaluation, Order, ParameterSpec, SensorModel, SensorSpec};
use super::residual_parts::{bias, gain_bias_error, GAIN};
use crate::manifold::{so3, Domain, Scalar};

/// Standard gravity (m/s²), the nominal value of the world parameter `gravity`.
pub const STANDARD_GRAVITY: f64 = 9.80665;

#[derive(Clone, Copy, Debug, Default)]
pub struct LinearAcceleration;

const PARAMETERS: &[ParameterSpec] = &[
    GAIN,
    bias("per-axis offset (m/s²)"),
    ParameterSpec::with_nominal(
        "gravity",
        Domain::Euclidean(1),
        &[STANDARD_GRAVITY],
        "magnitude of gravity (m/s²), pointing along −z of the world frame",
    )
    .world(),
];

static SPEC: SensorSpec = SensorSpec::new(
    "LINEAR_ACCELERATION",
    "accelerometer: specific force in the sensor frame (+g up at rest), with gain and bias",
    "[ax, ay, az] = gain ⊙ (a_S − R_WSᵀ g_W) + bias (m/s², sensor frame)",
    &[3],
    Order::Acceleration,
)
.with_equation("f = a_S − R_WSᵀ [0, 0, −gravity], e = gain ⊙ f + bias − z")
.with_parameters(PARAMETERS);

impl SensorModel for LinearAcceleration {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let gravity_world = Vector3::new(T::zero(), T::zero(), -r.parameters.scalar("gravity"));
        let specific_force = r.state.acceleration - so3::rotate_inverse(&r.state.orientation, &gravity_world);
        gain_bias_error(&specific_force, r)
    }
}
