//! Planar poses `[x y θ]`: the position of the body origin in the reference frame (m) and the
//! heading θ (rad, counter-clockwise from the reference x axis), kept wrapped to (−π, π].
//!
//! # ⊞ / ⊟: the product manifold R² × SO(2)
//!
//! ```text
//!   [p, θ] ⊞ [δp, δθ] = [p + δp, wrap(θ + δθ)]
//!   [p₁, θ₁] ⊟ [p₀, θ₀] = [p₁ − p₀, wrap(θ₁ − θ₀)]
//! ```
//!
//! the translation increment in the reference (world) frame, the rotation increment an angle.
//! This is how the project's SE(3) is treated (R³ × SO(3), see [`super`]), for the same
//! reason: position and heading blocks of the normal equations stay decoupled, and a factor's
//! Jacobians are the plain derivatives in `p` and `θ`. The SE(2) group retraction
//! `X ⊞ δ = X · Exp(δ)` would be just as valid a first-order retraction (both agree to first
//! order at δ = 0 up to the rotation `R(θ)` of δp and the coupling `V(δθ)`); what matters for
//! Levenberg-Marquardt is that the relative-pose factor's Jacobians are taken with respect to
//! this very ⊞ ([`crate::posegraph::between`]), so that the linear model is exact to first order.
//!
//! As a group it is SE(2): `a ∘ b = [p_a + R(θ_a) p_b, wrap(θ_a + θ_b)]`,
//! `a⁻¹ = [−R(θ_a)ᵀ p_a, wrap(−θ_a)]`, `a · v = R(θ_a) v + p_a` for `v ∈ R²`.
//!
//! `wrap` maps an angle to (−π, π] by subtracting a multiple of 2π chosen on the real part of
//! the scalar, so that with `Dual64` scalars its derivative is exactly 1 (away from the jump).

use std::f64::consts::PI;

use super::Scalar;

/// `θ − 2πk` in (−π, π], with `k` chosen on the real part.
pub fn wrap_angle<T: Scalar>(theta: T) -> T {
    let re = theta.re();
    if re > -PI && re <= PI {
        return theta;
    }
    let turns = ((re + PI) / (2.0 * PI)).floor();
    let mut wrapped = theta - T::cst(2.0 * PI * turns);
    // rounding can land exactly on −π (excluded) or just above π
    if wrapped.re() <= -PI {
        wrapped += T::cst(2.0 * PI);
    } else if wrapped.re() > PI {
        wrapped -= T::cst(2.0 * PI);
    }
    wrapped
}

pub fn plus<T: Scalar>(x: &[T], delta: &[T]) -> Vec<T> {
    vec![x[0] + delta[0], x[1] + delta[1], wrap_angle(x[2] + delta[2])]
}

pub fn minus<T: Scalar>(y: &[T], x: &[T]) -> Vec<T> {
    vec![y[0] - x[0], y[1] - x[1], wrap_angle(y[2] - x[2])]
}

/// `R(θ) v` for `v ∈ R²`.
#[inline]
fn rotate<T: Scalar>(theta: T, v: [T; 2]) -> [T; 2] {
    let (s, c) = (theta.sin(), theta.cos());
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

pub fn compose<T: Scalar>(a: &[T], b: &[T]) -> Vec<T> {
    let t = rotate(a[2], [b[0], b[1]]);
    vec![a[0] + t[0], a[1] + t[1], wrap_angle(a[2] + b[2])]
}

pub fn inverse<T: Scalar>(a: &[T]) -> Vec<T> {
    let t = rotate(-a[2], [a[0], a[1]]);
    vec![-t[0], -t[1], wrap_angle(-a[2])]
}

pub fn act<T: Scalar>(a: &[T], v: &[T]) -> Vec<T> {
    let t = rotate(a[2], [v[0], v[1]]);
    vec![t[0] + a[0], t[1] + a[1]]
}
