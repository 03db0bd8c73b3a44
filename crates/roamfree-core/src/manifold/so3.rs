//! SO(3) as unit quaternions (w, x, y, z), generic over the scalar.
//!
//! ```text
//!   exp(δ) = [cos(θ/2), sin(θ/2) δ/θ],  θ = |δ|
//!   log(q) = θ v/|v|,  θ = 2 atan2(|v|, w),  with q = [w, v] taken with w ≥ 0
//!   q ⊞ δ = q ⊗ exp(δ)          (right, body-frame perturbation)
//!   p ⊟ q = log(q⁻¹ ⊗ p)
//! ```
//!
//! Near θ = 0 both maps switch to their Taylor series, chosen on the real part of the scalar
//! so that forward-mode derivatives at exactly δ = 0 are exact (the closed forms divide 0 by 0
//! there). `log` takes the shorter of q and −q (w ≥ 0), so its result has |δ| ≤ π.

use nalgebra::{Quaternion, Vector3};

use super::Scalar;

/// Below this squared angle the series are used; their truncation error is far below f64
/// precision there (next term ~ θ^4/3840 ≈ 1e-24).
const SMALL_ANGLE_SQUARED: f64 = 1e-10;

#[inline]
pub fn from_slice<T: Scalar>(q: &[T]) -> Quaternion<T> {
    Quaternion::new(q[0], q[1], q[2], q[3])
}

#[inline]
pub fn to_slice<T: Scalar>(q: &Quaternion<T>) -> Vec<T> {
    vec![q.w, q.i, q.j, q.k]
}

/// Rotation vector → unit quaternion.
pub fn exp<T: Scalar>(delta: &[T]) -> Quaternion<T> {
    let theta2 = delta[0] * delta[0] + delta[1] * delta[1] + delta[2] * delta[2];
    let half = T::cst(0.5);
    let (w, s) = if theta2.re() < SMALL_ANGLE_SQUARED {
        // cos(θ/2) ≈ 1 − θ²/8,  sin(θ/2)/θ ≈ 1/2 − θ²/48
        (T::one() - theta2 / T::cst(8.0), half - theta2 / T::cst(48.0))
    } else {
        let theta = theta2.sqrt();
        ((theta * half).cos(), (theta * half).sin() / theta)
    };
    Quaternion::new(w, delta[0] * s, delta[1] * s, delta[2] * s)
}

/// Unit quaternion → rotation vector (|δ| ≤ π).
pub fn log<T: Scalar>(q: &Quaternion<T>) -> Vector3<T> {
    let q = if q.w.re() < 0.0 { -*q } else { *q };
    let v = Vector3::new(q.i, q.j, q.k);
    let n2 = v.norm_squared();
    let scale = if n2.re() < SMALL_ANGLE_SQUARED * 0.25 {
        // θ/|v| = 2 atan(|v|/w)/|v| ≈ (2/w)(1 − |v|²/(3w²))
        let w2 = q.w * q.w;
        T::cst(2.0) / q.w * (T::one() - n2 / (T::cst(3.0) * w2))
    } else {
        let n = n2.sqrt();
        T::cst(2.0) * n.atan2(q.w) / n
    };
    v * scale
}

/// `q ⊞ δ = q ⊗ exp(δ)`.
pub fn plus<T: Scalar>(q: &Quaternion<T>, delta: &[T]) -> Quaternion<T> {
    q * exp(delta)
}

/// `p ⊟ q = log(q⁻¹ ⊗ p)`.
pub fn minus<T: Scalar>(p: &Quaternion<T>, q: &Quaternion<T>) -> Vector3<T> {
    log(&(q.conjugate() * p))
}

/// `R(q) v`, without forming the matrix.
pub fn rotate<T: Scalar>(q: &Quaternion<T>, v: &Vector3<T>) -> Vector3<T> {
    // v' = v + 2 w (u × v) + 2 u × (u × v), u = vector part
    let u = Vector3::new(q.i, q.j, q.k);
    let t = u.cross(v) * T::cst(2.0);
    v + t * q.w + u.cross(&t)
}

/// `R(q)ᵀ v`.
pub fn rotate_inverse<T: Scalar>(q: &Quaternion<T>, v: &Vector3<T>) -> Vector3<T> {
    rotate(&q.conjugate(), v)
}

/// Quaternion from roll, pitch, yaw (radians, intrinsic z-y'-x'': R = Rz(yaw) Ry(pitch) Rx(roll)).
pub fn from_roll_pitch_yaw(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll * 0.5).sin_cos();
    let (sp, cp) = (pitch * 0.5).sin_cos();
    let (sy, cy) = (yaw * 0.5).sin_cos();
    [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
}

/// Below this squared angle the left-Jacobian coefficients use their series.
const JACOBIAN_SERIES_BELOW: f64 = 1e-4;

/// `[u]×`, the cross-product matrix: `[u]× v = u × v`.
pub fn hat<T: Scalar>(u: &Vector3<T>) -> nalgebra::Matrix3<T> {
    let z = T::zero();
    nalgebra::Matrix3::new(z, -u.z, u.y, u.z, z, -u.x, -u.y, u.x, z)
}

/// Left Jacobian of SO(3), `J(θ) = I + (1 − cos θ)/θ² [θ]× + (θ − sin θ)/θ³ [θ]×²`: a body
/// moving with the constant twist (v, ω) for dt travels `J(ω dt) v dt` (in its initial axes).
pub fn left_jacobian<T: Scalar>(theta: &Vector3<T>) -> nalgebra::Matrix3<T> {
    let t2 = theta.norm_squared();
    // (θ − sin θ)/θ³ cancels catastrophically for small θ: below θ² = 1e-4 use the series,
    // whose first omitted term (θ⁶/362880) is below 3e-18 there
    let (a, b) = if t2.re() < JACOBIAN_SERIES_BELOW {
        let t4 = t2 * t2;
        (
            T::cst(0.5) - t2 / T::cst(24.0) + t4 / T::cst(720.0),
            T::cst(1.0 / 6.0) - t2 / T::cst(120.0) + t4 / T::cst(5040.0),
        )
    } else {
        let t = t2.sqrt();
        let s = (t * T::cst(0.5)).sin();
        // 1 − cos θ = 2 sin²(θ/2), without cancellation
        (T::cst(2.0) * s * s / t2, (t - t.sin()) / (t2 * t))
    };
    let k = hat(theta);
    nalgebra::Matrix3::identity() + k * a + k * k * b
}

/// `J(θ)⁻¹ = I − ½[θ]× + (1/θ²)(1 − (θ/2) sin θ/(1 − cos θ)) [θ]×²`, for |θ| < 2π.
pub fn left_jacobian_inverse<T: Scalar>(theta: &Vector3<T>) -> nalgebra::Matrix3<T> {
    let t2 = theta.norm_squared();
    let c = if t2.re() < JACOBIAN_SERIES_BELOW {
        // series: 1/12 + θ²/720 + θ⁴/30240 (first omitted term θ⁶/1209600)
        T::cst(1.0 / 12.0) + t2 / T::cst(720.0) + t2 * t2 / T::cst(30240.0)
    } else {
        // (θ/2) sin θ/(1 − cos θ) = (θ/2) cot(θ/2)
        let t = t2.sqrt();
        let half = t * T::cst(0.5);
        (T::one() - half * half.cos() / half.sin()) / t2
    };
    let k = hat(theta);
    nalgebra::Matrix3::identity() - k * T::cst(0.5) + k * k * c
}
