//! Poses `[x y z qw qx qy qz]` (position of the body origin in the reference frame, then the
//! body's orientation, quaternion (w, x, y, z)).
//!
//! As a manifold it is R^3 × SO(3): `[p, q] ⊞ [δp, δθ] = [p + δp, q ⊗ exp(δθ)]`. As a group it is
//! SE(3): `a ∘ b = [p_a + R_a p_b, q_a ⊗ q_b]`, `a⁻¹ = [−R_aᵀ p_a, q_a⁻¹]`, `a · v = R_a v + p_a`.

use nalgebra::{Quaternion, Vector3};

use super::{so3, Scalar};

#[inline]
pub fn position<T: Scalar>(x: &[T]) -> Vector3<T> {
    Vector3::new(x[0], x[1], x[2])
}

#[inline]
pub fn orientation<T: Scalar>(x: &[T]) -> Quaternion<T> {
    so3::from_slice(&x[3..7])
}

pub fn from_parts<T: Scalar>(p: &Vector3<T>, q: &Quaternion<T>) -> Vec<T> {
    vec![p.x, p.y, p.z, q.w, q.i, q.j, q.k]
}

pub fn plus<T: Scalar>(x: &[T], delta: &[T]) -> Vec<T> {
    let p = position(x) + Vector3::new(delta[0], delta[1], delta[2]);
    let q = so3::plus(&orientation(x), &delta[3..6]);
    from_parts(&p, &q)
}

pub fn minus<T: Scalar>(y: &[T], x: &[T]) -> Vec<T> {
    let dp = position(y) - position(x);
    let dq = so3::minus(&orientation(y), &orientation(x));
    vec![dp.x, dp.y, dp.z, dq.x, dq.y, dq.z]
}

pub fn compose<T: Scalar>(a: &[T], b: &[T]) -> Vec<T> {
    let qa = orientation(a);
    let p = position(a) + so3::rotate(&qa, &position(b));
    from_parts(&p, &(qa * orientation(b)))
}

pub fn inverse<T: Scalar>(a: &[T]) -> Vec<T> {
    let qi = orientation(a).conjugate();
    let p = -so3::rotate(&qi, &position(a));
    from_parts(&p, &qi)
}

pub fn act<T: Scalar>(a: &[T], v: &Vector3<T>) -> Vector3<T> {
    so3::rotate(&orientation(a), v) + position(a)
}
