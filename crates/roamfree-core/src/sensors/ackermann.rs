//! `ACKERMANN_KINEMATIC`: speed and steering angle of a car-like vehicle, order 1, the
//! forward-kinematic master of an Ackermann-steered robot (bicycle model).
//!
//! ```text
//!   z = [speed (m/s), steer (rad)]       e.g. rear-axle wheel odometry and the steering encoder
//!   δ = ks·steer + δ0                    the (virtual, central) front-wheel angle
//!   v_x = kv·speed                       ω_z = v_x tan(δ) / l
//! ```
//!
//! Parameters: `<sensor>_kv` speed gain (nominal 1), `<sensor>_ks` steering gain
//! (nominal 1), `<sensor>_delta0` steering offset (rad, nominal 0), `<sensor>_wheelbase` `l`
//! (m, no nominal: the user adds it). The sensor frame is the centre of the rear axle, x forward,
//! z up: there a car moves without side slip; its displacement and misalignment place it in the
//! robot frame.
//!
//! The error is in the reading's own space, then the no-slip, planar-motion constraints:
//!
//! ```text
//!   e = [ v̂_x/kv − speed,  ŝteer − steer,  v̂_y,  v̂_z,  ω̂_x,  ω̂_y ]
//!   ŝteer = (δ̂ − δ0)/ks,     δ̂ = atan(l ω̂_z / v̂_x)      (moving)
//! ```
//!
//! `δ̂` is the wheel angle the predicted twist needs, forwards and in reverse alike (atan, not
//! atan2: a predicted speed of the wrong sign must not land on atan2's branch cut at ±π). It is
//! smooth wherever `v̂_x ≠ 0`, which the speed component keeps true for a moving reading. It is
//! undefined at rest, where
//! the steering says nothing about the motion; so when `|speed| < STEER_MIN_SPEED` (decided on the
//! reading, a constant of the factor, so the error stays smooth in the unknowns) the second
//! component is the first-order expansion of the moving one taken at the speed `STEER_MIN_SPEED`:
//!
//! ```text
//!   ŝteer − steer ≈ (l ω̂_z − v̂_x tan δ) cos²δ / (ks · STEER_MIN_SPEED)
//! ```
//!
//! It weighs the steering less the slower the car goes and, at rest, keeps the yaw rate at zero
//! (a car cannot turn on the spot) with σ_ω = ks σ_steer STEER_MIN_SPEED / (l cos²δ).
//! Both components are in the reading's units, so the error covariance is the reading's 2×2
//! covariance for them and `diag(σ²)` of the constraint standard deviations for the others.
//!
//! Observability (with a GPS): `kv` from the distance travelled; `δ0` and `ks/l` from the yaw
//! rate. At small steering angles `ω_z ≈ v (ks·steer + δ0)/l`, so `ks` and `l` enter only as the
//! ratio `ks/l` (and `δ0/l`): estimate one of them with the other known (the wheelbase measured with
//! a tape, or `ks = 1` for a steering encoder calibrated in wheel angle). Only the curvature of
//! `tan` at large steering angles separates them, weakly.

use nalgebra::{DVector, Vector3};

use super::model::{Evaluation, Order, ParameterSpec, ParameterValues, SensorModel, SensorSpec, Twist};
use crate::manifold::{Domain, Scalar};

/// Below this measured speed (m/s) the steering component switches to its low-speed form.
pub const STEER_MIN_SPEED: f64 = 0.1;

#[derive(Clone, Copy, Debug, Default)]
pub struct Ackermann;

const PARAMETERS: &[ParameterSpec] = &[
    ParameterSpec::with_nominal("kv", Domain::Euclidean(1), &[1.0], "speed gain: v_x = kv·speed"),
    ParameterSpec::with_nominal("ks", Domain::Euclidean(1), &[1.0], "steering gain: δ = ks·steer + δ0"),
    ParameterSpec::with_nominal("delta0", Domain::Euclidean(1), &[0.0], "steering offset δ0 (rad)"),
    ParameterSpec::required("wheelbase", Domain::Euclidean(1), &[2.8], "wheelbase: rear axle to front axle (m)"),
];

/// σ of v_y, v_z (m/s) and ω_x, ω_y (rad/s), as for the differential drive.
pub const DEFAULT_CONSTRAINT_STD: &[f64] = &[0.01, 0.01, 0.01, 0.01];

static SPEC: SensorSpec = SensorSpec::new(
    "ACKERMANN_KINEMATIC",
    "speed and steering angle of a car-like vehicle (bicycle model about the rear axle)",
    "[speed (m/s), steer (rad)], e.g. rear-axle wheel odometry and the steering encoder",
    &[2],
    Order::Velocity,
)
.with_equation("v = kv·speed, ω = v tan(ks·steer + δ0)/wheelbase (bicycle model); e in the reading's space + no-slip, planar constraints")
.kinematic()
.with_parameters(PARAMETERS)
.with_constraints(DEFAULT_CONSTRAINT_STD);

impl SensorModel for Ackermann {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let p = &r.parameters;
        let (kv, ks, delta0, wheelbase) = (p.scalar("kv"), p.scalar("ks"), p.scalar("delta0"), p.scalar("wheelbase"));
        let (v, w) = (&r.state.velocity, &r.state.angular_velocity);
        let (speed, steer) = (r.z[0], r.z[1]);
        let steer_error = if speed.abs() >= STEER_MIN_SPEED {
            let wheel_angle = (wheelbase * w.z / v.x).atan();
            (wheel_angle - delta0) / ks - T::cst(steer)
        } else {
            let delta = ks * T::cst(steer) + delta0;
            let cos = delta.cos();
            (wheelbase * w.z - v.x * delta.tan()) * cos * cos / (ks * T::cst(STEER_MIN_SPEED))
        };
        DVector::from_vec(vec![v.x / kv - T::cst(speed), steer_error, v.y, v.z, w.x, w.y])
    }

    fn sensor_twist(&self, p: &ParameterValues<'_, f64>, z: &[f64]) -> Option<Twist> {
        let (kv, ks, delta0, wheelbase) = (p.scalar("kv"), p.scalar("ks"), p.scalar("delta0"), p.scalar("wheelbase"));
        let v = kv * z[0];
        Some((Vector3::new(v, 0.0, 0.0), Vector3::new(0.0, 0.0, v * (ks * z[1] + delta0).tan() / wheelbase)))
    }
}
