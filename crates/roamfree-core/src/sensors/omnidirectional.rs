//! `OMNIDIRECTIONAL_KINEMATIC`: wheel angular speeds of a holonomic base, order 1, the
//! forward-kinematic master of a mecanum (4 wheels) or three-wheel omni base. The length of the
//! reading says which.
//!
//! Each wheel's speed is a linear function of the planar body twist `(v_x, v_y, ω_z)`:
//!
//! ```text
//!   ω_i = (a_i v_x + b_i v_y + c_i g ω_z) / r          (rad/s, positive = drives its way)
//!
//!   mecanum, z = [ω_fl, ω_fr, ω_rl, ω_rr] (rollers in the usual X, every wheel positive forward):
//!     ω_fl = (v_x − v_y − g ω_z)/r     ω_fr = (v_x + v_y + g ω_z)/r
//!     ω_rl = (v_x + v_y − g ω_z)/r     ω_rr = (v_x − v_y + g ω_z)/r       g = lx + ly
//!   three-wheel omni, z = [ω_1, ω_2, ω_3]: wheel i at angle θ_i = 90°, 210°, 330° from x (about z),
//!   distance R from the centre, driving tangentially (counter-clockwise positive):
//!     ω_i = (−sin θ_i v_x + cos θ_i v_y + R ω_z)/r                           g = R
//! ```
//!
//! Parameters: `<sensor>_r` wheel radius (m, no nominal) and `<sensor>_geometry`
//! `g` (m, no nominal): the lever arm of the yaw rate on the wheels, `lx + ly` (half wheelbase
//! plus half track) for mecanum, the base radius `R` for three wheels. One parameter rather
//! than `lx` and `ly` because the mecanum wheels see only their sum: two would be a singular
//! pair no data could separate. With a GPS both `r` (from v_x and v_y) and `g` (from ω_z, given r)
//! are observable.
//!
//! As the master, the twist is the least-squares inverse of the wheel Jacobian
//! `[v_x, v_y, g ω_z] = r (AᵀA)⁻¹ Aᵀ z` (exact for three wheels; for mecanum it averages out the
//! one redundant wheel combination, which no rigid motion excites). The sensor frame is the
//! base's centre, x forward, z up.
//!
//! The error is written in wheel-speed space (one component per wheel), then the planar
//! constraints, with covariance the reading's n×n and `diag(σ²)` of the constraint standard
//! deviations:
//!
//! ```text
//!   e = [ (a_i v̂_x + b_i v̂_y + c_i g ω̂_z)/r − ω_i  (i = 1..n),  v̂_z,  ω̂_x,  ω̂_y ]
//! ```

use nalgebra::{DVector, Matrix3, Vector3};

use super::model::{Evaluation, Order, ParameterSpec, ParameterValues, SensorModel, SensorSpec, Twist};
use crate::manifold::{Domain, Scalar};

#[derive(Clone, Copy, Debug, Default)]
pub struct Omnidirectional;

const PARAMETERS: &[ParameterSpec] = &[
    ParameterSpec::required("r", Domain::Euclidean(1), &[0.05], "wheel radius (m)"),
    ParameterSpec::required(
        "geometry",
        Domain::Euclidean(1),
        &[0.4],
        "yaw lever arm (m): lx + ly for mecanum, base radius R for three wheels",
    ),
];

/// σ of v_z (m/s) and ω_x, ω_y (rad/s).
pub const DEFAULT_CONSTRAINT_STD: &[f64] = &[0.01, 0.01, 0.01];

static SPEC: SensorSpec = SensorSpec::new(
    "OMNIDIRECTIONAL_KINEMATIC",
    "wheel speeds of an omnidirectional base: four mecanum wheels or three omni wheels",
    "[fl, fr, rl, rr] mecanum wheel speeds or [w1, w2, w3] omni wheel speeds (wheels at 90°, 210°, 330°), rad/s",
    &[4, 3],
    Order::Velocity,
)
.with_equation(
    "wheel speeds linear in (v_x, v_y, ω_z), the twist their least-squares inverse; constraints v_z, ω_x, ω_y",
)
.kinematic()
.with_parameters(PARAMETERS)
.with_constraints(DEFAULT_CONSTRAINT_STD);

/// Rows `[a_i, b_i, c_i]` of the wheel Jacobian for a reading of `n` wheels.
pub fn wheel_jacobian(n: usize) -> Vec<[f64; 3]> {
    match n {
        4 => vec![[1.0, -1.0, -1.0], [1.0, 1.0, 1.0], [1.0, 1.0, -1.0], [1.0, -1.0, 1.0]],
        3 => [90.0f64, 210.0, 330.0]
            .iter()
            .map(|deg| {
                let theta = deg.to_radians();
                [-theta.sin(), theta.cos(), 1.0]
            })
            .collect(),
        _ => panic!("an omnidirectional reading has 3 or 4 wheel speeds, not {n}"),
    }
}

impl SensorModel for Omnidirectional {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let (radius, geometry) = (r.parameters.scalar("r"), r.parameters.scalar("geometry"));
        let (v, w) = (&r.state.velocity, &r.state.angular_velocity);
        let turn = geometry * w.z;
        let mut e: Vec<T> = wheel_jacobian(r.z.len())
            .iter()
            .zip(r.z)
            .map(|(row, &measured)| {
                (v.x * T::cst(row[0]) + v.y * T::cst(row[1]) + turn * T::cst(row[2])) / radius - T::cst(measured)
            })
            .collect();
        e.extend([v.z, w.x, w.y]);
        DVector::from_vec(e)
    }

    fn sensor_twist(&self, p: &ParameterValues<'_, f64>, z: &[f64]) -> Option<Twist> {
        let (radius, geometry) = (p.scalar("r"), p.scalar("geometry"));
        let rows = wheel_jacobian(z.len());
        let mut normal = Matrix3::zeros();
        let mut rhs = Vector3::zeros();
        for (row, &speed) in rows.iter().zip(z) {
            let a = Vector3::new(row[0], row[1], row[2]);
            normal += a * a.transpose();
            rhs += a * speed;
        }
        // AᵀA is diagonal and well conditioned for both layouts (see wheel_jacobian)
        let solution = normal.try_inverse().expect("the wheel Jacobians have full column rank") * rhs * radius;
        Some((Vector3::new(solution.x, solution.y, 0.0), Vector3::new(0.0, 0.0, solution.z / geometry)))
    }
}
