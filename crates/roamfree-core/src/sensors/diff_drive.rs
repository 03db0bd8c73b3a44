//! `DIFF_DRIVE_KINEMATIC`: wheel angular speeds of a differential-drive robot, order 1, the
//! forward-kinematic master of a wheeled robot (the paper's equation 3).
//!
//! ```text
//!   z = [ω_l, ω_r] (rad/s)          v_x = r/2 (ω_r + ω_l)      ω_z = r/L (ω_r − ω_l)
//! ```
//!
//! Parameters `<sensor>_r` (wheel radius, m) and `<sensor>_L` (baseline, the distance between
//! the wheels, m). The sensor frame is the kinematic centre (midway between the wheels, x forward,
//! z up); its displacement and misalignment place it in the robot frame (usually zero).
//!
//! The error is written in the reading's own space where the reading says something, and as
//! the no-slip, planar-motion constraints the model assumes elsewhere:
//!
//! ```text
//!   e = [ (v̂_x − ω̂_z L/2)/r − ω_l,  (v̂_x + ω̂_z L/2)/r − ω_r,  v̂_y,  v̂_z,  ω̂_x,  ω̂_y ]
//! ```
//!
//! with `v̂, ω̂` the sensor-frame twist predicted from the two poses. Its covariance is the
//! reading's 2×2 covariance for the first two components and `diag(σ²)` of the constraint
//! standard deviations (lateral and vertical speed, roll and pitch rate) for the others.

use nalgebra::{DVector, Vector3};

use super::model::{Evaluation, Order, ParameterSpec, ParameterValues, SensorModel, SensorSpec, Twist};
use crate::manifold::{Domain, Scalar};

#[derive(Clone, Copy, Debug, Default)]
pub struct DiffDrive;

const PARAMETERS: &[ParameterSpec] = &[
    ParameterSpec::required("r", Domain::Euclidean(1), &[0.15], "wheel radius (m)"),
    ParameterSpec::required("L", Domain::Euclidean(1), &[0.5], "baseline: distance between the wheels (m)"),
];

/// σ of v_y, v_z (m/s) and ω_x, ω_y (rad/s): tight, since the model says they are zero, but
/// not so tight that a bump or a little side slip dominates the fit.
pub const DEFAULT_CONSTRAINT_STD: &[f64] = &[0.01, 0.01, 0.01, 0.01];

static SPEC: SensorSpec = SensorSpec::new(
    "DIFF_DRIVE_KINEMATIC",
    "wheel speeds of a differential-drive robot (the paper's eq. 3)",
    "[ω_left, ω_right] wheel angular speeds (rad/s)",
    &[2],
    Order::Velocity,
)
.with_equation("e = [(v_x − ω_z L/2)/r − ω_l, (v_x + ω_z L/2)/r − ω_r, v_y, v_z, ω_x, ω_y] (the paper's eq. 3 + no-slip, planar constraints)")
.kinematic()
.with_parameters(PARAMETERS)
.with_constraints(DEFAULT_CONSTRAINT_STD);

impl SensorModel for DiffDrive {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let (radius, baseline) = (r.parameters.scalar("r"), r.parameters.scalar("L"));
        let (v, w) = (&r.state.velocity, &r.state.angular_velocity);
        let half_turn = w.z * baseline * T::cst(0.5);
        DVector::from_vec(vec![
            (v.x - half_turn) / radius - r.z(0),
            (v.x + half_turn) / radius - r.z(1),
            v.y,
            v.z,
            w.x,
            w.y,
        ])
    }

    fn sensor_twist(&self, p: &ParameterValues<'_, f64>, z: &[f64]) -> Option<Twist> {
        let (radius, baseline) = (p.scalar("r"), p.scalar("L"));
        let (left, right) = (z[0], z[1]);
        Some((
            Vector3::new(0.5 * radius * (right + left), 0.0, 0.0),
            Vector3::new(0.0, 0.0, radius / baseline * (right - left)),
        ))
    }
}
