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

use super::{ParameterScope, ParameterSpec, SensorState};
use crate::manifold::{Domain, Scalar};

pub const ERROR_DIM: usize = 6;

pub const PARAMETERS: &[ParameterSpec] = &[
    ParameterSpec {
        suffix: "r",
        domain: Domain::Euclidean(1),
        nominal: None,
        scope: ParameterScope::Sensor,
        doc: "wheel radius (m)",
    },
    ParameterSpec {
        suffix: "L",
        domain: Domain::Euclidean(1),
        nominal: None,
        scope: ParameterScope::Sensor,
        doc: "baseline: distance between the wheels (m)",
    },
];

/// σ of v_y, v_z (m/s) and ω_x, ω_y (rad/s): tight, since the model says they are zero, but
/// not so tight that a bump or a little side slip dominates the fit.
pub const DEFAULT_CONSTRAINT_STD: &[f64] = &[0.01, 0.01, 0.01, 0.01];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    let (r, l) = (params[0][0], params[1][0]);
    let (v, w) = (&state.velocity, &state.angular_velocity);
    let half_turn = w.z * l * T::cst(0.5);
    DVector::from_vec(vec![
        (v.x - half_turn) / r - T::cst(z[0]),
        (v.x + half_turn) / r - T::cst(z[1]),
        v.y,
        v.z,
        w.x,
        w.y,
    ])
}

pub fn sensor_twist(params: &[&[f64]], z: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
    let (r, l) = (params[0][0], params[1][0]);
    let (left, right) = (z[0], z[1]);
    (Vector3::new(0.5 * r * (right + left), 0.0, 0.0), Vector3::new(0.0, 0.0, r / l * (right - left)))
}
