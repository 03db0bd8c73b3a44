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

use super::model::{Evaluation, Order, ParameterSpec, ParameterValues, SensorModel, SensorSpec, Twist};
use crate::manifold::{Domain, Scalar};

#[derive(Clone, Copy, Debug, Default)]
pub struct SkidSteer;

const PARAMETERS: &[ParameterSpec] = &[
    ParameterSpec::required("r", Domain::Euclidean(1), &[0.165], "wheel (sprocket) radius (m)"),
    ParameterSpec::required("B", Domain::Euclidean(1), &[0.8], "effective baseline (m): ω_z = r/B (ω_r − ω_l)"),
    ParameterSpec::with_nominal(
        "slip",
        Domain::Euclidean(1),
        &[1.0],
        "longitudinal slip factor: v_x = slip·r/2 (ω_r + ω_l)",
    ),
];

/// σ of v_y, v_z (m/s) and ω_x, ω_y (rad/s). Looser sideways than a differential drive's: a
/// skid-steer's no-side-slip point wanders a little with the load and the ground.
pub const DEFAULT_CONSTRAINT_STD: &[f64] = &[0.02, 0.01, 0.01, 0.01];

static SPEC: SensorSpec = SensorSpec::new(
    "SKID_STEER_KINEMATIC",
    "wheel (track) speeds of a skid-steered robot, with an effective baseline and a slip factor",
    "[ω_left, ω_right] wheel angular speeds (rad/s)",
    &[2],
    Order::Velocity,
)
.with_equation("v = slip·r/2 (ω_r + ω_l), ω = r/B (ω_r − ω_l); e in wheel speeds + constraints")
.kinematic()
.with_parameters(PARAMETERS)
.with_constraints(DEFAULT_CONSTRAINT_STD);

impl SensorModel for SkidSteer {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let (radius, baseline, slip) =
            (r.parameters.scalar("r"), r.parameters.scalar("B"), r.parameters.scalar("slip"));
        let (v, w) = (&r.state.velocity, &r.state.angular_velocity);
        let rolling = v.x / slip;
        let half_turn = w.z * baseline * T::cst(0.5);
        DVector::from_vec(vec![
            (rolling - half_turn) / radius - r.z(0),
            (rolling + half_turn) / radius - r.z(1),
            v.y,
            v.z,
            w.x,
            w.y,
        ])
    }

    fn sensor_twist(&self, p: &ParameterValues<'_, f64>, z: &[f64]) -> Option<Twist> {
        let (radius, baseline, slip) = (p.scalar("r"), p.scalar("B"), p.scalar("slip"));
        let (left, right) = (z[0], z[1]);
        Some((
            Vector3::new(slip * 0.5 * radius * (right + left), 0.0, 0.0),
            Vector3::new(0.0, 0.0, radius / baseline * (right - left)),
        ))
    }
}
