//! `ABSOLUTE_VELOCITY`: velocity of the sensor's origin in world axes (GNSS Doppler velocity,
//! a motion-capture system's velocity), order 1.
//!
//! ```text
//!   z = v_W (3, m/s, world frame)          e = R_WS v_S − z
//! ```
//!
//! with `v_S` the sensor-frame velocity of the constant body twist between the two poses of
//! the interval and `R_WS` at its later pose, i.e. the velocity at the end of the interval
//! (a reading on a pose's timestamp is compared with the velocity at that pose). Since the
//! lever arm enters through `v_S = R_OSᵀ (v + ω × S)`, an antenna away from the centre sees
//! the turn; the misalignment cancels (`R_WS v_S = R (v + ω × S)`). No parameters.

use nalgebra::DVector;

use super::model::{Evaluation, Order, SensorModel, SensorSpec};
use crate::manifold::{so3, Scalar};

#[derive(Clone, Copy, Debug, Default)]
pub struct AbsoluteVelocity;

static SPEC: SensorSpec = SensorSpec::new(
    "ABSOLUTE_VELOCITY",
    "velocity of the sensor in world axes (GNSS Doppler)",
    "[vx, vy, vz] sensor velocity in W axes (m/s)",
    &[3],
    Order::Velocity,
)
.with_equation("e = R_WS v_S − z (velocity at the interval's end pose)");

impl SensorModel for AbsoluteVelocity {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let world = so3::rotate(&r.state.orientation, &r.state.velocity);
        DVector::from_fn(3, |i, _| world[i] - r.z(i))
    }
}
