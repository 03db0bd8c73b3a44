//! `ABSOLUTE_POSITION`: the sensor's position in the world frame (a GPS antenna, a motion-capture
//! marker), order 0.
//!
//! ```text
//!   z = p_S (3, metres, world frame)     e = (p + R S) − z
//! ```
//!
//! The lever arm is the sensor's displacement `S`; there are no other parameters.

use nalgebra::DVector;

use super::SensorState;
use crate::manifold::Scalar;

pub fn error<T: Scalar>(state: &SensorState<T>, z: &[f64]) -> DVector<T> {
    DVector::from_fn(3, |i, _| state.position[i] - T::cst(z[i]))
}
