//! The abstract sensor (the paper's section 3.1): from robot poses to the kinematic state of a
//! sensor frame.
//!
//! A sensor S sits at displacement `S` (its origin in the robot frame O) with misalignment
//! `q_OS` (its orientation in O: `v_O = R_OS v_S`). From the robot poses `x(t) = [p, q]`
//! (O in the world frame W) we predict, written once for every logical sensor:
//!
//! ```text
//!   position     p_S = p + R S                orientation  q_WS = q ⊗ q_OS
//!   velocity     v_S = R_OSᵀ (v + ω × S)      angular rate ω_S = R_OSᵀ ω
//!   acceleration a_S = R_OSᵀ (a + α × S + ω × (ω × S))      α_S = R_OSᵀ α
//! ```
//!
//! with `v, ω, a, α` the robot's body-frame velocities and accelerations from finite
//! differences of consecutive poses, according to the order of the sensor:
//!
//! * order 0 (one pose x₁): position and orientation at x₁;
//! * order 1 (poses x₀, x₁, `dt = t₁ − t₀`): the constant body twist that carries x₀ to x₁ —
//!   the rigid-body motion the forward-kinematic prediction ([`integrate_twist`]) integrates
//!   exactly: `ω = log(q₀⁻¹ q₁)/dt`, `v = J(ω dt)⁻¹ R₀ᵀ (p₁ − p₀)/dt`, with `J` the left
//!   Jacobian of SO(3) ([`so3::left_jacobian`]). On a circular arc this is the true speed and
//!   heading (a chord-over-dt rule would under-read the speed by `φ²/6`, φ = ω dt/2, and point
//!   it off the heading); position and orientation at x₁;
//! * order 2 (poses x₀, x₁, x₂): central differences at the middle pose x₁:
//!   `v = R₁ᵀ (p₂ − p₀)/(t₂ − t₀)`, `a = R₁ᵀ ((p₂ − p₁)/dt₂ − (p₁ − p₀)/dt₁) · 2/(t₂ − t₀)`,
//!   `ω = (ω₀₁ + ω₁₂)/2`, `α = (ω₁₂ − ω₀₁) · 2/(t₂ − t₀)`; position and orientation at x₁.
//!
//! Accelerations are kinematic (gravity is not included; a specific-force model adds it).

use nalgebra::{Quaternion, Vector3};

use crate::manifold::{se3, so3, Scalar};

/// Predicted kinematic state of a sensor frame. Velocities and accelerations are expressed in
/// the sensor frame; quantities beyond the sensor's order are zero.
#[derive(Clone, Debug)]
pub struct SensorState<T: Scalar> {
    /// Sensor origin in the world frame.
    pub position: Vector3<T>,
    /// Sensor orientation in the world frame (`v_W = R_WS v_S`).
    pub orientation: Quaternion<T>,
    pub velocity: Vector3<T>,
    pub angular_velocity: Vector3<T>,
    pub acceleration: Vector3<T>,
    pub angular_acceleration: Vector3<T>,
}

/// Body-frame twist `(v, ω)` of a robot moving from pose `x0` to `x1` in `dt` seconds with
/// constant twist (order-1 rule; inverse of [`integrate_twist`]).
pub fn twist_between<T: Scalar>(x0: &[T], x1: &[T], dt: f64) -> (Vector3<T>, Vector3<T>) {
    let inv_dt = T::cst(1.0 / dt);
    let q0 = se3::orientation(x0);
    let rotation = so3::minus(&se3::orientation(x1), &q0);
    let travel = so3::rotate_inverse(&q0, &(se3::position(x1) - se3::position(x0)));
    (so3::left_jacobian_inverse(&rotation) * travel * inv_dt, rotation * inv_dt)
}

/// The pose reached from `x0` by the constant body twist `(v, ω)` in `dt` seconds, exactly:
/// `q₁ = q₀ ⊗ exp(ω dt)`, `p₁ = p₀ + R₀ J(ω dt) v dt`. Inverse of [`twist_between`].
pub fn integrate_twist(x0: &[f64], v: &Vector3<f64>, w: &Vector3<f64>, dt: f64) -> Vec<f64> {
    let q0 = se3::orientation(x0);
    let p1 = se3::position(x0) + so3::rotate(&q0, &(so3::left_jacobian(&(w * dt)) * (v * dt)));
    let mut q1 = q0 * so3::exp((w * dt).as_slice());
    q1 /= q1.norm();
    se3::from_parts(&p1, &q1)
}

/// The robot-frame twist `(v_O, ω_O)` that gives the sensor-frame twist `(v_S, ω_S)`, inverting
/// `ω_S = R_OSᵀ ω_O`, `v_S = R_OSᵀ (v_O + ω_O × S)`.
pub fn robot_twist_from_sensor(
    v_s: &Vector3<f64>,
    w_s: &Vector3<f64>,
    displacement: &[f64],
    misalignment: &[f64],
) -> (Vector3<f64>, Vector3<f64>) {
    let q_os = so3::from_slice(misalignment);
    let s = Vector3::from_column_slice(displacement);
    let w_o = so3::rotate(&q_os, w_s);
    let v_o = so3::rotate(&q_os, v_s) - w_o.cross(&s);
    (v_o, w_o)
}

/// The kinematic state of the sensor frame from 1, 2 or 3 consecutive robot poses
/// (`times` are their timestamps, seconds).
pub fn predict_sensor_state<T: Scalar>(
    poses: &[&[T]],
    times: &[f64],
    displacement: &[T],
    misalignment: &[T],
) -> SensorState<T> {
    let zero = Vector3::zeros();
    let (reference, v, w, a, alpha) = match poses.len() {
        1 => (poses[0], zero, zero, zero, zero),
        2 => {
            let (v, w) = twist_between(poses[0], poses[1], times[1] - times[0]);
            (poses[1], v, w, zero, zero)
        }
        3 => {
            let (dt1, dt2, span) = (times[1] - times[0], times[2] - times[1], times[2] - times[0]);
            let q1 = se3::orientation(poses[1]);
            let (p0, p1, p2) = (se3::position(poses[0]), se3::position(poses[1]), se3::position(poses[2]));
            let v = so3::rotate_inverse(&q1, &(p2 - p0)) * T::cst(1.0 / span);
            let a_world = ((p2 - p1) * T::cst(1.0 / dt2) - (p1 - p0) * T::cst(1.0 / dt1)) * T::cst(2.0 / span);
            let a = so3::rotate_inverse(&q1, &a_world);
            let w01 = so3::minus(&q1, &se3::orientation(poses[0])) * T::cst(1.0 / dt1);
            let w12 = so3::minus(&se3::orientation(poses[2]), &q1) * T::cst(1.0 / dt2);
            let w = (w01 + w12) * T::cst(0.5);
            let alpha = (w12 - w01) * T::cst(2.0 / span);
            (poses[1], v, w, a, alpha)
        }
        n => panic!("a sensor reading involves 1 to 3 poses, not {n}"),
    };
    let q = se3::orientation(reference);
    let q_os = so3::from_slice(misalignment);
    let s = Vector3::new(displacement[0], displacement[1], displacement[2]);
    let to_sensor = |u: Vector3<T>| so3::rotate_inverse(&q_os, &u);
    // below order 2 the acceleration is not predicted at all (zero, as documented), not even
    // the centripetal part of the lever arm
    let centripetal = if poses.len() == 3 { w.cross(&w.cross(&s)) } else { zero };
    SensorState {
        position: se3::position(reference) + so3::rotate(&q, &s),
        orientation: q * q_os,
        velocity: to_sensor(v + w.cross(&s)),
        angular_velocity: to_sensor(w),
        acceleration: to_sensor(a + alpha.cross(&s) + centripetal),
        angular_acceleration: to_sensor(alpha),
    }
}
