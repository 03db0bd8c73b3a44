//! `ABSOLUTE_POSITION`: the sensor's position in the world frame (a GPS antenna, a motion-capture
//! marker), order 0.
//!
//! ```text
//!   z = p_S (3, metres, world frame)     e = (p + R S) − z
//! ```
//!
//! The lever arm is the sensor's displacement `S`; there are no other parameters.

use nalgebra::DVector;

use super::model::{Evaluation, Order, SensorModel, SensorSpec};
use crate::manifold::Scalar;

#[derive(Clone, Copy, Debug, Default)]
pub struct AbsolutePosition;

static SPEC: SensorSpec = SensorSpec::new(
    "ABSOLUTE_POSITION",
    "position of the sensor in the world frame (GPS/GNSS in local ENU, motion capture)",
    "[x, y, z] sensor position in W (m)",
    &[3],
    Order::Pose,
)
.with_equation("e = p_S − z");

impl SensorModel for AbsolutePosition {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        DVector::from_fn(3, |i, _| r.state.position[i] - r.z(i))
    }
}
