//! `SKID_STEER_KINEMATIC`: wheel (or track) angular speeds of a skid-steered robot, order 1, the
//! forward-kinematic master of a tracked or four-wheel skid-steer base.
//!
//! ```text
//!   z = [ω_l, ω_r] (rad/s)      v_x = slip · r/2 (ω_r + ω_l)      ω_z = r/B (ω_r − ω_l)
//! ```
//!
//! A skid-steer turns by dragging its wheels sideways, so the differential-drive model holds
//! only with *effective* parameters (the usual ICR-based simplification):
//!
//! * `<sensor>_r` wheel (sprocket) radius (m, no nominal);
//! * `<sensor>_B` effective baseline (m, no nominal): larger than the track width, since the
//!   wheels slide in a turn and the yaw rate falls short of the rolling prediction;
//! * `<sensor>_slip` longitudinal slip factor (nominal 1, held fixed until added): the share of
//!   the rolling speed the robot actually makes good (< 1 on loose ground).
//!
//! The sensor frame is the point that moves without side slip (the projection of the
//! instantaneous centres of rotation on the robot's axis; the geometric centre for a
//! symmetric load), x forward, z up.
//!
//! Observability: the motion gives only `slip·r` (speed) and `r/B` (yaw rate), two numbers for
//! three parameters, so `r` and `slip` cannot both be estimated: keep `slip` at its nominal 1 and
//! estimate `r` and `B` (then `r` is the effective rolling radius), or fix `r` to the measured
//! radius and estimate `slip` and `B`.
//!
//! The error is written in wheel-speed space, then the no-side-slip, planar constraints:
//!
//! ```text
//!   e = [ (v̂_x/slip − ω̂_z B/2)/r − ω_l,  (v̂_x/slip + ω̂_z B/2)/r − ω_r,  v̂_y,  v̂_z,  ω̂_x,  ω̂_y ]
//! ```
//!
//! with covariance the reading's 2×2 for the wheels and `diag(σ²)` of the constraint standard
//! deviations for the rest.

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
        doc: "wheel (sprocket) radius (m)",
    },
    ParameterSpec {
        suffix: "B",
        domain: Domain::Euclidean(1),
        nominal: None,
        scope: ParameterScope::Sensor,
        doc: "effective baseline (m): ω_z = r/B (ω_r − ω_l)",
    },
    ParameterSpec {
        suffix: "slip",
        domain: Domain::Euclidean(1),
        nominal: Some(&[1.0]),
        scope: ParameterScope::Sensor,
        doc: "longitudinal slip factor: v_x = slip·r/2 (ω_r + ω_l)",
    },
];

/// σ of v_y, v_z (m/s) and ω_x, ω_y (rad/s). Looser sideways than a differential drive's: a
/// skid-steer's no-side-slip point wanders a little with the load and the ground.
pub const DEFAULT_CONSTRAINT_STD: &[f64] = &[0.02, 0.01, 0.01, 0.01];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    let (r, baseline, slip) = (params[0][0], params[1][0], params[2][0]);
    let (v, w) = (&state.velocity, &state.angular_velocity);
    let rolling = v.x / slip;
    let half_turn = w.z * baseline * T::cst(0.5);
    DVector::from_vec(vec![
        (rolling - half_turn) / r - T::cst(z[0]),
        (rolling + half_turn) / r - T::cst(z[1]),
        v.y,
        v.z,
        w.x,
        w.y,
    ])
}

pub fn sensor_twist(params: &[&[f64]], z: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
    let (r, baseline, slip) = (params[0][0], params[1][0], params[2][0]);
    let (left, right) = (z[0], z[1]);
    (Vector3::new(slip * 0.5 * r * (right + left), 0.0, 0.0), Vector3::new(0.0, 0.0, r / baseline * (right - left)))
}
