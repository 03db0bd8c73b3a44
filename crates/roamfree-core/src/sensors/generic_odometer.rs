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

use super::SensorState;
use crate::manifold::Scalar;

pub fn error<T: Scalar>(state: &SensorState<T>, z: &[f64]) -> DVector<T> {
    DVector::from_fn(6, |i, _| {
        let predicted = if i < 3 { state.velocity[i] } else { state.angular_velocity[i - 3] };
        predicted - T::cst(z[i])
    })
}

pub fn sensor_twist(z: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
    (Vector3::new(z[0], z[1], z[2]), Vector3::new(z[3], z[4], z[5]))
}
