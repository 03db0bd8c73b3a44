//! Hand-written Jacobians of a reading's error: the model's derivative with respect to the
//! sensor state ([`ErrorJacobian`], from [`SensorModel::error_jacobian`]) chained with the
//! abstract sensor's derivative with respect to the poses and the placement, written once here.
//!
//! Conventions (those of ⊞): a pose `[p, q]` moves as `[p + δp, q ⊗ exp(δθ)]` (δp in the world
//! frame, δθ in the body frame), a quaternion parameter as `q ⊗ exp(δ)`, a Euclidean one as
//! `b + δ`. The model gives `∂e/∂p_S` (world frame), `∂e/∂θ_S` with `q_WS ⊗ exp(θ_S)`,
//! `∂e/∂v_S`, `∂e/∂ω_S` (sensor frame) and `∂e/∂δb` for each of its parameters. The abstract
//! sensor ([`frame`](super::frame)) contributes, with `R = R(q)` of the reference pose (the
//! reading's, or x₁ of an order-1 pair), `R_OS = R(q_OS)`, `[a]×` the cross-product matrix and
//! `∂(Rᵀ y)/∂δ = [Rᵀ y]×` for `R ← R exp(δ)`:
//!
//! ```text
//!   p_S = p + R S:        ∂/∂δp = I,   ∂/∂δθ = −R [S]×,   ∂/∂S = R
//!   q_WS = q ⊗ q_OS:      ∂θ_S/∂δθ = R_OSᵀ,                 ∂θ_S/∂δ_OS = I
//! ```
//!
//! and for order 1 (poses x₀, x₁, `dt`), with `φ = log(q₀⁻¹ q₁)`, `u = R₀ᵀ (p₁ − p₀)/dt`,
//! `v = J_l(φ)⁻¹ u`, `ω = φ/dt` (the body twist of [`twist_between`](super::frame::twist_between)):
//!
//! ```text
//!   ∂u/∂δp₀ = −R₀ᵀ/dt,   ∂u/∂δθ₀ = [u]×,   ∂u/∂δp₁ = R₀ᵀ/dt
//!   ∂φ/∂δθ₀ = −J_l(φ)⁻¹,  ∂φ/∂δθ₁ = J_r(φ)⁻¹ = J_l(φ)⁻ᵀ
//!   ∂v = J_l(φ)⁻¹ ∂u + D ∂φ,   D = ∂(J_l(φ)⁻¹ u)/∂φ  (three Dual64 passes of a 3-vector function)
//!   v_S = R_OSᵀ (v + ω × S):  ∂v_S = R_OSᵀ (∂v − [S]× ∂ω),  ∂v_S/∂S = R_OSᵀ [ω]×,  ∂v_S/∂δ_OS = [v_S]×
//!   ω_S = R_OSᵀ ω:             ∂ω_S = R_OSᵀ ∂ω,                                  ∂ω_S/∂δ_OS = [ω_S]×
//! ```
//!
//! It covers readings at pose nodes of order 0 or 1 with constant parameters (one sample each);
//! interpolated, relative, order-2 and time-varying-parameter readings keep the automatic
//! derivative.

use nalgebra::{DMatrix, DVector, Matrix3, Quaternion, UnitQuaternion, Vector3};
use num_dual::Dual64;

use super::edge::{EdgeLayout, PoseInputs};
use super::frame::predict_sensor_state;
use super::model::{Evaluation, Order, ParameterValues, SensorModel};
use crate::manifold::{se3, so3};

/// `e` and its derivatives with respect to what the model reads (see the module documentation
/// for the frames); `None`: `e` does not depend on it. Blocks are `n × 3` (`n × k` for a
/// parameter of tangent dimension k).
#[derive(Clone, Debug)]
pub struct ErrorJacobian {
    pub error: DVector<f64>,
    pub position: Option<DMatrix<f64>>,
    pub orientation: Option<DMatrix<f64>>,
    pub velocity: Option<DMatrix<f64>>,
    pub angular_velocity: Option<DMatrix<f64>>,
    /// One per parameter of the spec, in its order.
    pub parameters: Vec<Option<DMatrix<f64>>>,
}

impl ErrorJacobian {
    /// The error `e`, no derivative yet (add the blocks `e` depends on).
    pub fn new(error: DVector<f64>, parameter_count: usize) -> Self {
        Self {
            error,
            position: None,
            orientation: None,
            velocity: None,
            angular_velocity: None,
            parameters: vec![None; parameter_count],
        }
    }
}

/// A 3 × 6 derivative with respect to a pose: `[∂/∂δp | ∂/∂δθ]`.
#[derive(Clone, Copy)]
struct PoseBlock {
    position: Matrix3<f64>,
    rotation: Matrix3<f64>,
}

impl PoseBlock {
    fn map(self, a: &Matrix3<f64>) -> Self {
        Self { position: a * self.position, rotation: a * self.rotation }
    }

    fn sub(self, other: Self) -> Self {
        Self { position: self.position - other.position, rotation: self.rotation - other.rotation }
    }
}

/// `jacobian[:, first..first + 3] += block · a` (n × 3 times 3 × 3, column-major, n rows).
fn add_product(jacobian: &mut [f64], n: usize, first: usize, block: &DMatrix<f64>, a: &Matrix3<f64>) {
    let b = block.as_slice();
    let (b0, b1, b2) = (&b[..n], &b[n..2 * n], &b[2 * n..3 * n]);
    for j in 0..3 {
        let (a0, a1, a2) = (a[(0, j)], a[(1, j)], a[(2, j)]);
        let out = &mut jacobian[(first + j) * n..(first + j + 1) * n];
        for (((o, x0), x1), x2) in out.iter_mut().zip(b0).zip(b1).zip(b2) {
            *o += x0 * a0 + x1 * a1 + x2 * a2;
        }
    }
}

/// `jacobian[:, first..first + k] += block` (n × k).
fn add_block(jacobian: &mut [f64], n: usize, first: usize, block: &DMatrix<f64>) {
    let out = &mut jacobian[first * n..(first + block.ncols()) * n];
    for (o, b) in out.iter_mut().zip(block.as_slice()) {
        *o += b;
    }
}

/// `R(q)` of a unit quaternion.
fn rotation_matrix(q: &Quaternion<f64>) -> Matrix3<f64> {
    UnitQuaternion::new_unchecked(*q).to_rotation_matrix().into_inner()
}

/// `D = ∂(J_l(φ)⁻¹ u)/∂φ`, one `Dual64` pass per column.
fn left_jacobian_inverse_derivative(phi: &Vector3<f64>, u: &Vector3<f64>) -> Matrix3<f64> {
    let u = u.map(Dual64::from_re);
    let mut d = Matrix3::zeros();
    for c in 0..3 {
        let mut at = phi.map(Dual64::from_re);
        at[c].eps = 1.0;
        let v = so3::left_jacobian_inverse(&at) * u;
        for r in 0..3 {
            d[(r, c)] = v[r].eps;
        }
    }
    d
}

/// The analytic linearization of one reading of `model` (see the module documentation), as
/// [`Residual::jacobian_into`](crate::solve::Residual::jacobian_into) asks: `false` where this
/// layout or the model has no hand-written Jacobian. With no column wanted (a cost evaluation)
/// it is the model's error alone, on every layout this covers.
pub fn linearize_reading<M: SensorModel>(
    model: &M,
    layout: &EdgeLayout,
    z: &[f64],
    x: &[&[f64]],
    columns: &[Option<usize>],
    error: &mut [f64],
    jacobian: &mut [f64],
) -> bool {
    let spec = model.spec();
    let PoseInputs::Nodes(times) = &layout.poses else { return false };
    if !matches!(spec.order, Order::Pose | Order::Velocity) || layout.slots.iter().any(|s| s.weights.len() != 1) {
        return false;
    }
    let n_poses = times.len();
    let n_parameters = spec.parameters.len();
    if x.len() != n_poses + 2 + n_parameters {
        return false;
    }
    let (displacement, misalignment) = (x[n_poses], x[n_poses + 1]);
    let state = predict_sensor_state(&x[..n_poses], times, displacement, misalignment);
    let parameters = &x[n_poses + 2..];
    let reading =
        Evaluation { state, previous: None, parameters: ParameterValues::new(&spec.parameters, parameters), z };
    if columns.iter().all(Option::is_none) {
        // the error alone (a cost evaluation): the model's, without the derivatives nobody reads
        error.copy_from_slice(model.error(&reading).as_slice());
        return true;
    }
    let Some(de) = model.error_jacobian(&reading) else { return false };
    let n = error.len();
    debug_assert_eq!(de.error.len(), n);
    error.copy_from_slice(de.error.as_slice());

    let reference = n_poses - 1;
    let r = rotation_matrix(&se3::orientation(x[reference]));
    let q_os = so3::from_slice(misalignment);
    let r_os_t = rotation_matrix(&q_os).transpose();
    let s = Vector3::new(displacement[0], displacement[1], displacement[2]);
    let (v_s, w_s) = (&reading.state.velocity, &reading.state.angular_velocity);

    // the reference pose: position and orientation of the sensor
    if let Some(first) = columns[reference] {
        if let Some(dp) = &de.position {
            add_product(jacobian, n, first, dp, &Matrix3::identity());
            add_product(jacobian, n, first + 3, dp, &(-r * so3::hat(&s)));
        }
        if let Some(dth) = &de.orientation {
            add_product(jacobian, n, first + 3, dth, &r_os_t);
        }
    }
    // the twist of an order-1 pair
    let twist_rows = de.velocity.is_some() || de.angular_velocity.is_some();
    let twist_columns = spec.order == Order::Velocity && columns[..=n_poses].iter().any(Option::is_some);
    if twist_rows && twist_columns {
        let dt = times[1] - times[0];
        let (q0, q1) = (se3::orientation(x[0]), se3::orientation(x[1]));
        let r0_t = rotation_matrix(&q0).transpose();
        let phi = so3::minus(&q1, &q0);
        let u = r0_t * (se3::position(x[1]) - se3::position(x[0])) / dt;
        let m = so3::left_jacobian_inverse(&phi);
        let d = left_jacobian_inverse_derivative(&phi, &u);
        let w = phi / dt;
        let du = [
            PoseBlock { position: -r0_t / dt, rotation: so3::hat(&u) },
            PoseBlock { position: r0_t / dt, rotation: Matrix3::zeros() },
        ];
        let dphi = [
            PoseBlock { position: Matrix3::zeros(), rotation: -m },
            PoseBlock { position: Matrix3::zeros(), rotation: m.transpose() },
        ];
        let s_hat = so3::hat(&s);
        for k in 0..2 {
            let Some(first) = columns[k] else { continue };
            let dv = PoseBlock {
                position: m * du[k].position + d * dphi[k].position,
                rotation: m * du[k].rotation + d * dphi[k].rotation,
            };
            let dw = PoseBlock { position: dphi[k].position / dt, rotation: dphi[k].rotation / dt };
            let dv_s = dv.sub(dw.map(&s_hat)).map(&r_os_t);
            let dw_s = dw.map(&r_os_t);
            for (block, derivative) in [(&de.velocity, dv_s), (&de.angular_velocity, dw_s)] {
                if let Some(block) = block {
                    add_product(jacobian, n, first, block, &derivative.position);
                    add_product(jacobian, n, first + 3, block, &derivative.rotation);
                }
            }
        }
        if let (Some(first), Some(dv)) = (columns[n_poses], &de.velocity) {
            add_product(jacobian, n, first, dv, &(r_os_t * so3::hat(&w)));
        }
    }
    // the placement
    if let (Some(first), Some(dp)) = (columns[n_poses], &de.position) {
        add_product(jacobian, n, first, dp, &r);
    }
    if let Some(first) = columns[n_poses + 1] {
        if let Some(dth) = &de.orientation {
            add_product(jacobian, n, first, dth, &Matrix3::identity());
        }
        if spec.order == Order::Velocity {
            if let Some(dv) = &de.velocity {
                add_product(jacobian, n, first, dv, &so3::hat(v_s));
            }
            if let Some(dw) = &de.angular_velocity {
                add_product(jacobian, n, first, dw, &so3::hat(w_s));
            }
        }
    }
    // the model's own parameters
    for (i, block) in de.parameters.iter().enumerate() {
        if let (Some(first), Some(block)) = (columns[n_poses + 2 + i], block) {
            add_block(jacobian, n, first, block);
        }
    }
    true
}
