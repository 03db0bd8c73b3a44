//! `GENERIC_ODOMETER`: linear and angular velocity of the sensor frame, in the sensor frame
//! (ICP scan matching or visual odometry divided by its period, a robot's own v/ω odometry),
//! order 1.
//!
//! ```text
//!   z = [v_S, ω_S] (6: m/s, rad/s, sensor frame)      e = [v̂_S − v_S, ω̂_S − ω_S]
//! ```
//!
//! It is a forward-kinematic sensor: as the master, its reading is the twist that predicts the
//! next pose (moved from the sensor frame to the robot frame through S and q_OS).

use nalgebra::{DVector, Vector3};

use super::model::{Evaluation, Order, ParameterValues, SensorModel, SensorSpec, Twist};
use crate::manifold::Scalar;

#[derive(Clone, Copy, Debug, Default)]
pub struct GenericOdometer;

static SPEC: SensorSpec = SensorSpec::new(
    "GENERIC_ODOMETER",
    "sensor-frame linear and angular velocity (visual/laser odometry, scan matching)",
    "[vx, vy, vz, ωx, ωy, ωz] sensor-frame velocity (m/s, rad/s)",
    &[6],
    Order::Velocity,
)
.with_equation("e = [v_S, ω_S] − z")
.kinematic();

impl SensorModel for GenericOdometer {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let (v, w) = (&r.state.velocity, &r.state.angular_velocity);
        DVector::from_fn(6, |i, _| if i < 3 { v[i] } else { w[i - 3] } - r.z(i))
    }

    fn sensor_twist(&self, _: &ParameterValues<'_, f64>, z: &[f64]) -> Option<Twist> {
        Some((Vector3::new(z[0], z[1], z[2]), Vector3::new(z[3], z[4], z[5])))
    }
}
