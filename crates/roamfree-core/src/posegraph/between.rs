//! Relative-pose ("between") factors over SE(2) and SE(3), with hand-written Jacobians.
//!
//! # Error
//!
//! An edge (i, j) with measurement Z says `X_i⁻¹ X_j ≈ Z` (the pose of j in the frame of i). Its
//! error is the logarithm of the discrepancy, GTSAM's `BetweenFactor` error:
//!
//! ```text
//!   E = Z⁻¹ X_i⁻¹ X_j = (t_e, R_e)
//!   SE(2):  e = [V(θ_e)⁻¹ t_e ; θ_e],   V(θ)⁻¹ = β I + (θ/2) J,   β = (θ/2) cot(θ/2),
//!           J = [[0, 1], [−1, 0]],  θ_e = wrap(θ_j − θ_i − θ_z)
//!   SE(3):  e = [J_l(ω)⁻¹ t_e ; ω],     ω = Log(R_e),   J_l⁻¹ = I − ½[ω]× + c(θ)[ω]×²,
//!           c(θ) = (1 − (θ/2) cot(θ/2))/θ²,  θ = |ω|
//! ```
//!
//! and its cost is `½ eᵀ Ω e`. Both are written translation first, in the order of the g2o
//! information matrix (x, y, θ) and (x, y, z, rx, ry, rz). GTSAM orders Pose3 coordinates
//! (rotation, translation) and `readG2o` permutes the information blocks to match; permuting
//! `e` and Ω together leaves `eᵀ Ω e` unchanged, so this cost *is* GTSAM's `graph.error()` for
//! the same file (checked against the `gtsam` wheel in `tests/test_g2o.py`). It is not g2o's
//! χ² (whose SE(3) rotation error is the quaternion's vector part, about half the angle).
//!
//! # Jacobians
//!
//! With respect to the project's ⊞ on each pose (world-frame translation `p ← p + δp`, body
//! rotation `R ← R Exp(δθ)` in 3D, `θ ← θ + δθ` in 2D; see [`crate::manifold`]), with
//! `d = p_j − p_i`, `M = R_zᵀ R_iᵀ`, `S = [[0, −1], [1, 0]]`:
//!
//! ```text
//!   SE(2):  ∂e/∂δp_j = [V⁻¹M; 0],   ∂e/∂δθ_j = [w; 1],              w = (β' I + ½ J) t_e
//!           ∂e/∂δp_i = −[V⁻¹M; 0],  ∂e/∂δθ_i = [−V⁻¹ M S d − w; −1]
//!   SE(3):  ∂ω/∂δθ_j = J_r⁻¹(ω),    ∂ω/∂δθ_i = −J_r⁻¹(ω) R_jᵀ R_i,   ∂ω/∂δp = 0
//!           ∂v/∂δp_j = J_l⁻¹ M,     ∂v/∂δp_i = −J_l⁻¹ M
//!           ∂v/∂δθ_j = D ∂ω/∂δθ_j,  ∂v/∂δθ_i = J_l⁻¹ R_zᵀ [R_iᵀ d]× + D ∂ω/∂δθ_i
//! ```
//!
//! where `J_r⁻¹(ω) = J_l⁻¹(ω)ᵀ` and `D = ∂(J_l(ω)⁻¹ t)/∂ω` at `t = t_e`:
//!
//! ```text
//!   D = ½[t]× + c ((ωᵀt) I + ω tᵀ − 2 t ωᵀ) + (c'(θ)/θ) (ω ωᵀt − t ωᵀω) ωᵀ
//! ```
//!
//! β, β', c and c'/θ switch to their Taylor series near θ = 0 (Bernoulli numbers:
//! `(x/2)cot(x/2) = Σ B₂ₙ x²ⁿ/(2n)!`), where the closed forms cancel catastrophically. The
//! tests check every block against central differences through ⊞ and against the automatic
//! derivative of [`between_error`], the same error written once, generic over the scalar.

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Matrix6, SMatrix, UnitQuaternion, Vector2, Vector3};

use crate::manifold::{se2, se3, so3, Scalar};
use crate::solve::{Factor, Linearization, VarId, Variable};

/// Below this |θ| the SE(2) coefficients β, β' use their series (first omitted terms ~1e-15).
const SE2_SERIES_BELOW: f64 = 0.1;
/// Below this θ² the SE(3) coefficients c and c'/θ use their series (first omitted terms below
/// 1e-15 relative).
const SE3_SERIES_BELOW_SQUARED: f64 = 0.25;

/// `β(θ) = (θ/2) cot(θ/2)` and its derivative.
fn beta(theta: f64) -> (f64, f64) {
    if theta.abs() < SE2_SERIES_BELOW {
        let t2 = theta * theta;
        let value = 1.0 - t2 / 12.0 - t2 * t2 / 720.0 - t2 * t2 * t2 / 30240.0;
        let slope = -theta / 6.0 - theta * t2 / 180.0 - theta * t2 * t2 / 5040.0 - theta * t2 * t2 * t2 / 151200.0;
        (value, slope)
    } else {
        let half = 0.5 * theta;
        let (s, c) = half.sin_cos();
        let cot = c / s;
        (half * cot, 0.5 * (cot - half / (s * s)))
    }
}

/// `c(θ) = (1 − (θ/2) cot(θ/2))/θ²` and `c'(θ)/θ`, from θ².
fn jacobian_coefficients(theta_squared: f64) -> (f64, f64) {
    // a_k = |B_{2k+2}|/(2k+2)!: c = Σ a_k θ^{2k}, c'/θ = Σ 2k a_k θ^{2k−2}
    const A: [f64; 6] =
        [1.0 / 12.0, 1.0 / 720.0, 1.0 / 30240.0, 1.0 / 1209600.0, 1.0 / 47900160.0, 691.0 / 1_307_674_368_000.0];
    let t2 = theta_squared;
    if t2 < SE3_SERIES_BELOW_SQUARED {
        let c = A[0] + t2 * (A[1] + t2 * (A[2] + t2 * (A[3] + t2 * (A[4] + t2 * A[5]))));
        let d = 2.0 * A[1] + t2 * (4.0 * A[2] + t2 * (6.0 * A[3] + t2 * (8.0 * A[4] + t2 * 10.0 * A[5])));
        (c, d)
    } else {
        let t = t2.sqrt();
        let (s, co) = (0.5 * t).sin_cos();
        let cot = co / s;
        let c = 1.0 / t2 - cot / (2.0 * t);
        let d = -2.0 / (t2 * t2) + cot / (2.0 * t2 * t) + 1.0 / (4.0 * t2 * s * s);
        (c, d)
    }
}

/// The error `Log(Z⁻¹ X_i⁻¹ X_j)`, translation first, generic over the scalar: `[x y θ]` poses
/// for SE(2) (3 values), `[x y z qw qx qy qz]` for SE(3) (7 values).
pub fn between_error<T: Scalar>(xi: &[T], xj: &[T], z: &[T]) -> Vec<T> {
    if xi.len() == 3 {
        let e = se2::compose(&se2::inverse(z), &se2::compose(&se2::inverse(xi), xj));
        let theta = e[2];
        let half = theta * T::cst(0.5);
        let b = if theta.re().abs() < 1e-6 {
            T::one() - theta * theta / T::cst(12.0)
        } else {
            half * half.cos() / half.sin()
        };
        vec![b * e[0] + half * e[1], -half * e[0] + b * e[1], theta]
    } else {
        let e = se3::compose(&se3::inverse(z), &se3::compose(&se3::inverse(xi), xj));
        let omega = so3::log(&se3::orientation(&e));
        let v = so3::left_jacobian_inverse(&omega) * se3::position(&e);
        vec![v.x, v.y, v.z, omega.x, omega.y, omega.z]
    }
}

/// `W e` and `W J` as solver types.
fn whitened<const N: usize>(
    w: &SMatrix<f64, N, N>,
    e: &SMatrix<f64, N, 1>,
    blocks: [SMatrix<f64, N, N>; 2],
    variables: &[&Variable],
) -> Linearization {
    let residual = DVector::from_column_slice((w * e).as_slice());
    let [ji, jj] = blocks;
    let jacobians = [ji, jj]
        .iter()
        .zip(variables)
        .map(|(j, var)| if var.fixed { None } else { Some(DMatrix::from_column_slice(N, N, (w * j).as_slice())) })
        .collect();
    Linearization { residual, jacobians }
}

/// An SE(2) relative-pose factor: variables `[X_i, X_j]` (domain SE2), measurement `[x y θ]`.
#[derive(Clone, Debug)]
pub struct Between2 {
    variables: [VarId; 2],
    measurement: [f64; 3],
    /// `W` with `Wᵀ W = Ω`.
    sqrt_information: Matrix3<f64>,
}

impl Between2 {
    pub fn new(from: VarId, to: VarId, measurement: [f64; 3], sqrt_information: Matrix3<f64>) -> Self {
        Self { variables: [from, to], measurement, sqrt_information }
    }

    /// The unwhitened error `e` and its Jacobians with respect to `δX_i` and `δX_j`.
    pub fn error_and_jacobians(&self, xi: &[f64], xj: &[f64]) -> (Vector3<f64>, [Matrix3<f64>; 2]) {
        let [zx, zy, zt] = self.measurement;
        let d = Vector2::new(xj[0] - xi[0], xj[1] - xi[1]);
        let m = rotation2(-(xi[2] + zt));
        let t_e = m * d - rotation2(-zt) * Vector2::new(zx, zy);
        let theta = se2::wrap_angle(xj[2] - xi[2] - zt);
        let (b, b_slope) = beta(theta);
        let j = Matrix2::new(0.0, 1.0, -1.0, 0.0);
        let v_inv = Matrix2::identity() * b + j * (0.5 * theta);
        let v = v_inv * t_e;
        let w = (Matrix2::identity() * b_slope + j * 0.5) * t_e;
        let vm = v_inv * m;
        let s_d = Vector2::new(-d.y, d.x);
        let wi = -(vm * s_d) - w;
        let ji = Matrix3::new(-vm[(0, 0)], -vm[(0, 1)], wi.x, -vm[(1, 0)], -vm[(1, 1)], wi.y, 0.0, 0.0, -1.0);
        let jj = Matrix3::new(vm[(0, 0)], vm[(0, 1)], w.x, vm[(1, 0)], vm[(1, 1)], w.y, 0.0, 0.0, 1.0);
        (Vector3::new(v.x, v.y, theta), [ji, jj])
    }
}

fn rotation2(theta: f64) -> Matrix2<f64> {
    let (s, c) = theta.sin_cos();
    Matrix2::new(c, -s, s, c)
}

impl Factor for Between2 {
    fn residual_dim(&self) -> usize {
        3
    }

    fn variables(&self) -> &[VarId] {
        &self.variables
    }

    fn residual(&self, variables: &[&Variable]) -> DVector<f64> {
        let (e, _) = self.error_and_jacobians(&variables[0].value, &variables[1].value);
        DVector::from_column_slice((self.sqrt_information * e).as_slice())
    }

    fn linearize(&self, variables: &[&Variable]) -> Linearization {
        let (e, blocks) = self.error_and_jacobians(&variables[0].value, &variables[1].value);
        whitened(&self.sqrt_information, &e, blocks, variables)
    }

    fn kind(&self) -> &str {
        "between_se2"
    }
}

/// An SE(3) relative-pose factor: variables `[X_i, X_j]` (domain SE3), measurement
/// `[x y z qw qx qy qz]` (unit quaternion).
#[derive(Clone, Debug)]
pub struct Between3 {
    variables: [VarId; 2],
    translation: Vector3<f64>,
    rotation: UnitQuaternion<f64>,
    sqrt_information: Matrix6<f64>,
}

impl Between3 {
    pub fn new(from: VarId, to: VarId, measurement: &[f64], sqrt_information: Matrix6<f64>) -> Self {
        let q = nalgebra::Quaternion::new(measurement[3], measurement[4], measurement[5], measurement[6]);
        Self {
            variables: [from, to],
            translation: Vector3::new(measurement[0], measurement[1], measurement[2]),
            rotation: UnitQuaternion::from_quaternion(q),
            sqrt_information,
        }
    }

    /// The unwhitened error `e = [v; ω]` and its Jacobians with respect to `δX_i` and `δX_j`.
    pub fn error_and_jacobians(&self, xi: &[f64], xj: &[f64]) -> (SMatrix<f64, 6, 1>, [Matrix6<f64>; 2]) {
        let qi = unit(&xi[3..7]);
        let qj = unit(&xj[3..7]);
        let qz_inv = self.rotation.inverse();
        let d = Vector3::new(xj[0] - xi[0], xj[1] - xi[1], xj[2] - xi[2]);
        let qiz = qz_inv * qi.inverse(); // M = R_zᵀ R_iᵀ
        let local = qi.inverse_transform_vector(&d); // R_iᵀ d
        let t_e = qz_inv * (local - self.translation);
        let q_e = qiz * qj;
        // atan2-based (accurate at small angles, unlike acos), from the shorter of ±q: |ω| ≤ π
        let omega = so3::log(q_e.quaternion());
        let (c, c_slope) = jacobian_coefficients(omega.norm_squared());
        let k = so3::hat(&omega);
        let jl_inv = Matrix3::identity() - k * 0.5 + k * k * c;
        let v = jl_inv * t_e;
        // D = ∂(J_l⁻¹ t)/∂ω at t = t_e
        let wt = omega.dot(&t_e);
        let f = omega * wt - t_e * omega.norm_squared();
        let dmat = so3::hat(&t_e) * 0.5
            + (Matrix3::identity() * wt + omega * t_e.transpose() - t_e * omega.transpose() * 2.0) * c
            + f * omega.transpose() * c_slope;
        let jr_inv = jl_inv.transpose();
        let m = qiz.to_rotation_matrix().into_inner();
        let rji = (qj.inverse() * qi).to_rotation_matrix().into_inner(); // R_jᵀ R_i
        let dw_i = -jr_inv * rji;
        let dw_j = jr_inv;
        let jm = jl_inv * m;
        let dv_ti = jl_inv * qz_inv.to_rotation_matrix().into_inner() * so3::hat(&local) + dmat * dw_i;
        let dv_tj = dmat * dw_j;
        let mut ji = Matrix6::zeros();
        let mut jj = Matrix6::zeros();
        ji.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-jm));
        ji.fixed_view_mut::<3, 3>(0, 3).copy_from(&dv_ti);
        ji.fixed_view_mut::<3, 3>(3, 3).copy_from(&dw_i);
        jj.fixed_view_mut::<3, 3>(0, 0).copy_from(&jm);
        jj.fixed_view_mut::<3, 3>(0, 3).copy_from(&dv_tj);
        jj.fixed_view_mut::<3, 3>(3, 3).copy_from(&dw_j);
        let e = SMatrix::<f64, 6, 1>::new(v.x, v.y, v.z, omega.x, omega.y, omega.z);
        (e, [ji, jj])
    }
}

/// A stored quaternion (w, x, y, z) as a unit quaternion (the solver keeps them normalized).
fn unit(q: &[f64]) -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
}

impl Factor for Between3 {
    fn residual_dim(&self) -> usize {
        6
    }

    fn variables(&self) -> &[VarId] {
        &self.variables
    }

    fn residual(&self, variables: &[&Variable]) -> DVector<f64> {
        let (e, _) = self.error_and_jacobians(&variables[0].value, &variables[1].value);
        DVector::from_column_slice((self.sqrt_information * e).as_slice())
    }

    fn linearize(&self, variables: &[&Variable]) -> Linearization {
        let (e, blocks) = self.error_and_jacobians(&variables[0].value, &variables[1].value);
        whitened(&self.sqrt_information, &e, blocks, variables)
    }

    fn kind(&self) -> &str {
        "between_se3"
    }
}
