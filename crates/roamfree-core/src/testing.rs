//! Test utilities shipped with the crate: the generic checks every domain and every factor must
//! pass (ARCHITECTURE.md, invariant 3), written once so that a new domain or a new sensor model
//! is tested by one call (in the spirit of Ceres' `gradient_checker.h` and factrs'
//! `test_variable!`). Use them in your own tests for custom [`Residual`](crate::solve::Residual)s.
//!
//! # What is checked
//!
//! **Manifold axioms** ([`check_manifold_axioms`]), for points `x, y` and increments `δ`:
//!
//! ```text
//!   x ⊞ (y ⊟ x) ≡ y           x ⊟ x = 0           x ⊞ 0 = x
//!   (x ⊞ δ) ⊟ x = δ           for rotation angles |δθ| < π (= ±δ at exactly π)
//!   |q| = 1 after ⊞            for the quaternion part of SO(3) and SE(3)
//!   θ ∈ (−π, π] after ⊞        for the heading of SE(2)
//! ```
//!
//! where `≡` compares quaternions up to sign (`q` and `−q` are the same rotation). Besides the
//! caller's samples, the edge cases are always included: δ = 0 exactly, |δ| = 1e-9 (inside the
//! small-angle series of `exp`/`log`), increments around the series threshold, and rotation
//! angles π − 1e-6 and exactly π. The `Dual64` evaluation of ⊞ and ⊟ must have the `f64` value as
//! its real part, and its derivative part must match a central difference of ⊞ — so that the
//! automatic Jacobians differentiate the very function that is evaluated.
//!
//! **Group axioms** ([`check_group_axioms`]), with `e` the identity:
//!
//! ```text
//!   e ∘ a = a ∘ e = a        a ∘ a⁻¹ ≡ a⁻¹ ∘ a ≡ e        (a ∘ b) ∘ c ≡ a ∘ (b ∘ c)
//!   e · v = v                (a ∘ b) · v = a · (b · v)    a⁻¹ · (a · v) = v
//! ```
//!
//! **Input validation** ([`check_validate`]): wrong sizes, NaN and ±∞ are refused, a quaternion
//! of zero norm or far from unit norm is refused, one within rounding of unit norm is normalized.
//!
//! **Factor Jacobians** ([`check_factor_jacobians`]): every block `J_i = ∂r/∂δ_i` returned by
//! [`Factor::linearize`] is compared with central finite differences taken *through ⊞*,
//!
//! ```text
//!   J_i[:, c] ≈ ( r(…, x_i ⊞ h e_c, …) − r(…, x_i ⊞ (−h e_c), …) ) / 2h,
//! ```
//!
//! which is the tangent-space derivative the solver's update `x ← x ⊞ δ` needs; the truncation
//! error is O(h²) and the rounding error O(ε |r| / h), so with h = 1e-6 an entry passes when
//! `|J − J_fd| ≤ tol · max(1, |J_fd|)`. Fixed variables must get no block (`None`).
//! The solver's path [`Factor::linearize_into`] (blocks written into one stacked buffer and
//! whitened in place) must give [`Factor::linearize`]'s residual and blocks to rounding
//! (`1e-12` relative): checked on the same call, and with a variable named
//! twice (its blocks must add up) where the factor has two variables of one domain.
//! A factor under a robust kernel is checked through
//! [`Reweighted`](crate::solve::robust::Reweighted) inside the kernel's quadratic region only:
//! elsewhere IRLS deliberately freezes the weight, and the right check is that the reweighted
//! gradient `J̃ᵀr̃` is the gradient of `½ρ(‖r‖²)` (see `tests/pcg_robust_covariance.rs`).
//!
//! Samples come from [`SampleRng`], a small deterministic generator (SplitMix64), so that a
//! failing check reproduces from its seed without any extra dependency.

// `ensure!(a <= b, …)` tests `!(a <= b)` on purpose: a NaN anywhere must fail a check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod sensors;

use std::f64::consts::PI;
use std::fmt;

use nalgebra::{DMatrix, DVector};
use num_dual::Dual64;

use crate::manifold::{Domain, DomainError};
use crate::solve::{AutoDiffFactor, Factor, Linearization, Residual, Variable};

/// A failed check, with a message that names what failed and the values involved.
/// `Debug` prints the message as is, so that `.unwrap()` on a [`CheckResult`] reads well.
#[derive(Clone, PartialEq)]
pub struct CheckError(pub String);

impl fmt::Debug for CheckError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl fmt::Display for CheckError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CheckError {}

pub type CheckResult = Result<(), CheckError>;

macro_rules! ensure {
    ($cond:expr, $($msg:tt)+) => {
        if !$cond {
            return Err(CheckError(format!($($msg)+)));
        }
    };
}

// --- samples ------------------------------------------------------------------------------

/// Deterministic pseudo-random samples (SplitMix64; not for cryptography or statistics, only
/// for reproducible test inputs).
#[derive(Clone, Debug)]
pub struct SampleRng {
    state: u64,
}

impl SampleRng {
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // in (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }

    /// `n` independent normals of standard deviation `scale`.
    pub fn normal_vector(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.normal()).collect()
    }

    /// A uniformly distributed unit quaternion (w, x, y, z).
    pub fn unit_quaternion(&mut self) -> [f64; 4] {
        loop {
            let q = [self.normal(), self.normal(), self.normal(), self.normal()];
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if n > 1e-3 {
                return q.map(|v| v / n);
            }
        }
    }

    /// A rotation vector with a uniformly random axis and an angle uniform in [min, max).
    pub fn rotation_vector(&mut self, min_angle: f64, max_angle: f64) -> [f64; 3] {
        let axis = loop {
            let a = [self.normal(), self.normal(), self.normal()];
            let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            if n > 1e-3 {
                break a.map(|v| v / n);
            }
        };
        let angle = self.range(min_angle, max_angle);
        axis.map(|v| v * angle)
    }

    /// A symmetric positive-definite `n×n` matrix with eigenvalues in about [0.1, 2]·scale².
    pub fn spd_matrix(&mut self, n: usize, scale: f64) -> DMatrix<f64> {
        let a = DMatrix::from_fn(n, n, |_, _| self.normal() * 0.5);
        let spd = &a * a.transpose() / n as f64 + DMatrix::identity(n, n) * 0.1;
        spd * (scale * scale)
    }
}

/// A random point of `domain`: normals for R^n and positions, uniform rotations.
pub fn random_point(domain: Domain, rng: &mut SampleRng) -> Vec<f64> {
    match domain {
        Domain::Euclidean(n) => rng.normal_vector(n, 2.0),
        Domain::SO3 => rng.unit_quaternion().to_vec(),
        Domain::SE3 => {
            let mut x = rng.normal_vector(3, 2.0);
            x.extend(rng.unit_quaternion());
            x
        }
        Domain::SE2 => {
            let mut x = rng.normal_vector(2, 2.0);
            x.push(rng.range(-PI, PI));
            x
        }
    }
}

/// A random tangent increment of `domain` whose rotation part (if any) has an angle below
/// `max_angle` (radians).
pub fn random_increment(domain: Domain, rng: &mut SampleRng, max_angle: f64) -> Vec<f64> {
    match domain {
        Domain::Euclidean(n) => rng.normal_vector(n, 1.0),
        Domain::SO3 => rng.rotation_vector(0.0, max_angle).to_vec(),
        Domain::SE3 => {
            let mut d = rng.normal_vector(3, 1.0);
            d.extend(rng.rotation_vector(0.0, max_angle));
            d
        }
        Domain::SE2 => {
            let mut d = rng.normal_vector(2, 1.0);
            d.push(rng.range(-max_angle, max_angle));
            d
        }
    }
}

/// Where the quaternion of a point of `domain` is stored, if it has one.
fn quaternion_range(domain: Domain) -> Option<std::ops::Range<usize>> {
    match domain {
        Domain::Euclidean(_) | Domain::SE2 => None,
        Domain::SO3 => Some(0..4),
        Domain::SE3 => Some(3..7),
    }
}

/// Where the rotation part of an increment of `domain` is stored, if it has one.
fn rotation_increment_range(domain: Domain) -> Option<std::ops::Range<usize>> {
    match domain {
        Domain::Euclidean(_) => None,
        Domain::SO3 => Some(0..3),
        Domain::SE3 => Some(3..6),
        Domain::SE2 => Some(2..3),
    }
}

fn max_abs_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Distance between two stored points of `domain`, element-wise (∞-norm), with the quaternion
/// part compared up to sign and an SE(2) heading modulo 2π. Independent of ⊟, so it can judge ⊟.
pub fn point_distance(domain: Domain, a: &[f64], b: &[f64]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    if domain == Domain::SE2 {
        let turns = (a[2] - b[2]) / (2.0 * PI);
        let heading = (turns - turns.round()).abs() * 2.0 * PI;
        return max_abs_difference(&a[..2], &b[..2]).max(heading);
    }
    match quaternion_range(domain) {
        None => max_abs_difference(a, b),
        Some(q) => {
            let rest = max_abs_difference(&a[..q.start], &b[..q.start]);
            let same = max_abs_difference(&a[q.clone()], &b[q.clone()]);
            let negated: Vec<f64> = b[q.clone()].iter().map(|v| -v).collect();
            let opposite = max_abs_difference(&a[q], &negated);
            rest.max(same.min(opposite))
        }
    }
}

// --- manifold axioms ---------------------------------------------------------------------

/// The increments every domain is checked with, whatever the caller's samples: zero, tiny,
/// around the small-angle series threshold (|θ| ≈ 1e-5), and rotation angles of π − 1e-6 and π.
/// Returns `(increment, angle_is_exactly_pi)`.
fn edge_case_increments(domain: Domain) -> Vec<(Vec<f64>, bool)> {
    let k = domain.tangent_dim();
    let mut out = vec![(vec![0.0; k], false)];
    let with_rotation = |rotation: [f64; 3], translation: f64| -> Vec<f64> {
        match domain {
            Domain::Euclidean(_) => unreachable!(),
            Domain::SO3 => rotation.to_vec(),
            Domain::SE3 => vec![translation, -translation, 0.5 * translation, rotation[0], rotation[1], rotation[2]],
            Domain::SE2 => vec![translation, -translation, norm(&rotation)],
        }
    };
    match rotation_increment_range(domain) {
        None => {
            out.push(((0..k).map(|i| 1e-9 * (i as f64 + 1.0)).collect(), false));
            out.push(((0..k).map(|i| if i % 2 == 0 { -1e3 } else { 7.5 }).collect(), false));
        }
        Some(_) => {
            let axis = {
                let a = [0.36, -0.48, 0.8];
                let n = norm(&a);
                a.map(|v| v / n)
            };
            for (angle, exactly_pi) in
                [(1e-9, false), (0.9e-5, false), (1.1e-5, false), (1.0, false), (PI - 1e-6, false), (PI, true)]
            {
                out.push((with_rotation(axis.map(|v| v * angle), 1e-9), exactly_pi));
                out.push((with_rotation(axis.map(|v| v * angle), 1.5), exactly_pi));
            }
            // along a coordinate axis (vector part with zeros) at exactly π
            out.push((with_rotation([0.0, 0.0, PI], 0.3), true));
            out.push((with_rotation([1e-9, 0.0, 0.0], 0.0), false));
        }
    }
    out
}

/// Check ⊞/⊟ of `domain` on the given points and increments (plus the built-in edge cases);
/// see the module docs for the list. `tol` bounds absolute errors on values of order 1; a few
/// ulps of the inputs are enough for a correct implementation (use ~1e-9).
pub fn check_manifold_axioms(domain: Domain, points: &[Vec<f64>], increments: &[Vec<f64>], tol: f64) -> CheckResult {
    let (m, k) = (domain.ambient_dim(), domain.tangent_dim());
    ensure!(!points.is_empty(), "{domain:?}: give at least one point");
    for x in points {
        ensure!(x.len() == m, "{domain:?}: sample point {x:?} does not have {m} values");
    }
    for d in increments {
        ensure!(d.len() == k, "{domain:?}: sample increment {d:?} does not have {k} values");
    }
    ensure!(domain.identity().len() == m, "{domain:?}: identity() has the wrong size");
    ensure!(
        domain.validate(&domain.identity()).is_ok(),
        "{domain:?}: the identity {:?} does not validate",
        domain.identity()
    );

    let mut all_increments: Vec<(Vec<f64>, bool)> = edge_case_increments(domain);
    all_increments.extend(increments.iter().map(|d| (d.clone(), false)));

    for x in points {
        let zero = domain.minus(x, x);
        ensure!(zero.len() == k, "{domain:?}: x ⊟ x has {} values, not {k}", zero.len());
        ensure!(norm(&zero) <= tol, "{domain:?}: x ⊟ x = {zero:?} ≠ 0 at x = {x:?}");
        let same = domain.plus(x, &vec![0.0; k]);
        ensure!(point_distance(domain, &same, x) <= tol, "{domain:?}: x ⊞ 0 = {same:?} ≠ x = {x:?}");

        for y in points {
            let d = domain.minus(y, x);
            let back = domain.plus(x, &d);
            ensure!(
                point_distance(domain, &back, y) <= tol,
                "{domain:?}: x ⊞ (y ⊟ x) = {back:?} ≠ y = {y:?} (x = {x:?}, y ⊟ x = {d:?})"
            );
            if let Some(r) = rotation_increment_range(domain) {
                ensure!(
                    norm(&d[r]) <= PI + tol,
                    "{domain:?}: y ⊟ x = {d:?} has a rotation angle above π (x = {x:?}, y = {y:?})"
                );
            }
        }

        for (delta, exactly_pi) in &all_increments {
            check_increment(domain, x, delta, *exactly_pi, tol)?;
        }
    }
    check_dual_evaluation(domain, points, &all_increments, tol)
}

/// `(x ⊞ δ) ⊟ x = δ` (or ±δ at angle π), unit norm kept, and `x ⊞ ((x ⊞ δ) ⊟ x) ≡ x ⊞ δ`.
fn check_increment(domain: Domain, x: &[f64], delta: &[f64], exactly_pi: bool, tol: f64) -> CheckResult {
    let moved = domain.plus(x, delta);
    ensure!(moved.len() == domain.ambient_dim(), "{domain:?}: x ⊞ δ has the wrong size");
    ensure!(moved.iter().all(|v| v.is_finite()), "{domain:?}: x ⊞ δ = {moved:?} is not finite (δ = {delta:?})");
    if let Some(q) = quaternion_range(domain) {
        let n = norm(&moved[q]);
        ensure!((n - 1.0).abs() <= 1e-12, "{domain:?}: |q| = {n} after ⊞ (x = {x:?}, δ = {delta:?})");
    }
    if domain == Domain::SE2 {
        ensure!(
            moved[2] > -PI && moved[2] <= PI,
            "SE2: θ = {} after ⊞ is not in (−π, π] (x = {x:?}, δ = {delta:?})",
            moved[2]
        );
    }
    let recovered = domain.minus(&moved, x);
    // scale the tolerance with the increment: ⊞ then ⊟ costs a few ulps of |δ|
    let scale = 1.0f64.max(norm(delta));
    let error = max_abs_difference(&recovered, delta);
    let ok = if exactly_pi {
        // rotating by π about a or −a is the same rotation: either answer is right
        let r = rotation_increment_range(domain).expect("only rotations have angle π");
        let mut flipped = delta.to_vec();
        flipped[r.clone()].iter_mut().for_each(|v| *v = -*v);
        error <= tol * scale || max_abs_difference(&recovered, &flipped) <= tol * scale
    } else {
        error <= tol * scale
    };
    ensure!(ok, "{domain:?}: (x ⊞ δ) ⊟ x = {recovered:?} ≠ δ = {delta:?} (x = {x:?}, error {error:e})");
    let again = domain.plus(x, &recovered);
    ensure!(
        point_distance(domain, &again, &moved) <= tol * scale,
        "{domain:?}: x ⊞ ((x ⊞ δ) ⊟ x) = {again:?} ≠ x ⊞ δ = {moved:?} (δ = {delta:?})"
    );
    // a tiny rotation must not be lost in the small-angle series: its relative error stays small
    // (a few ulps of the quaternion over |δθ| ≈ 1e-9 is ~1e-6; losing or doubling δθ gives ~1)
    if let Some(r) = rotation_increment_range(domain) {
        let angle = norm(&delta[r.clone()]);
        if angle > 0.0 && angle < 1e-6 {
            let relative = max_abs_difference(&recovered[r.clone()], &delta[r]) / angle;
            ensure!(
                relative <= 1e-4,
                "{domain:?}: tiny δ = {delta:?} came back as {recovered:?} (relative error {relative:e})"
            );
        }
    }
    Ok(())
}

/// The `Dual64` evaluation of ⊞/⊟ has the `f64` result as real part, and the derivative part
/// of `x ⊞ (δ + ε e_c)` matches a central difference of ⊞ in δ.
fn check_dual_evaluation(
    domain: Domain,
    points: &[Vec<f64>],
    increments: &[(Vec<f64>, bool)],
    tol: f64,
) -> CheckResult {
    const H: f64 = 1e-6;
    let lift = |v: &[f64], seed: Option<usize>| -> Vec<Dual64> {
        v.iter().enumerate().map(|(i, &re)| Dual64::new(re, if Some(i) == seed { 1.0 } else { 0.0 })).collect()
    };
    let k = domain.tangent_dim();
    for x in points {
        for (delta, _) in increments {
            let plain = domain.plus(x, delta);
            for c in 0..k {
                let dual = domain.plus(&lift(x, None), &lift(delta, Some(c)));
                let re: Vec<f64> = dual.iter().map(|v| v.re).collect();
                ensure!(
                    max_abs_difference(&re, &plain) <= 1e-14 * 1.0f64.max(norm(&plain)),
                    "{domain:?}: real part of Dual64 x ⊞ δ = {re:?} ≠ f64 value {plain:?} (δ = {delta:?})"
                );
                let (mut up, mut down) = (delta.clone(), delta.clone());
                up[c] += H;
                down[c] -= H;
                let (pu, pd) = (domain.plus(x, &up), domain.plus(x, &down));
                for (j, v) in dual.iter().enumerate() {
                    let fd = (pu[j] - pd[j]) / (2.0 * H);
                    ensure!(
                        (v.eps - fd).abs() <= 1e-6 * 1.0f64.max(fd.abs()),
                        "{domain:?}: ∂(x ⊞ δ)[{j}]/∂δ[{c}] by Dual64 = {} but central difference = {fd} \
                         (x = {x:?}, δ = {delta:?})",
                        v.eps
                    );
                }
            }
            let plain_minus = domain.minus(&plain, x);
            let dual_minus = domain.minus(&lift(&plain, Some(0)), &lift(x, None));
            let re: Vec<f64> = dual_minus.iter().map(|v| v.re).collect();
            ensure!(
                max_abs_difference(&re, &plain_minus) <= tol * 1.0f64.max(norm(&plain_minus)),
                "{domain:?}: real part of Dual64 y ⊟ x = {re:?} ≠ f64 value {plain_minus:?}"
            );
        }
    }
    Ok(())
}

// --- group axioms ------------------------------------------------------------------------

/// Length of the vectors the group acts on.
fn action_dim(domain: Domain) -> usize {
    match domain {
        Domain::Euclidean(n) => n,
        Domain::SO3 | Domain::SE3 => 3,
        Domain::SE2 => 2,
    }
}

/// Check compose/inverse/act of `domain` on the given elements and vectors (of length n for
/// R^n, 3 for rotations and poses).
pub fn check_group_axioms(domain: Domain, elements: &[Vec<f64>], vectors: &[Vec<f64>], tol: f64) -> CheckResult {
    let e = domain.identity();
    let n = action_dim(domain);
    for v in vectors {
        ensure!(v.len() == n, "{domain:?}: vector {v:?} does not have {n} values");
        let same = domain.act(&e, v);
        ensure!(max_abs_difference(&same, v) <= tol, "{domain:?}: e · v = {same:?} ≠ v = {v:?}");
    }
    for a in elements {
        let ai = domain.inverse(a);
        for (what, got, want) in [
            ("e ∘ a", domain.compose(&e, a), a.clone()),
            ("a ∘ e", domain.compose(a, &e), a.clone()),
            ("a ∘ a⁻¹", domain.compose(a, &ai), e.clone()),
            ("a⁻¹ ∘ a", domain.compose(&ai, a), e.clone()),
            ("(a⁻¹)⁻¹", domain.inverse(&ai), a.clone()),
        ] {
            ensure!(
                point_distance(domain, &got, &want) <= tol * 1.0f64.max(norm(a)),
                "{domain:?}: {what} = {got:?} ≠ {want:?} (a = {a:?})"
            );
        }
        for v in vectors {
            let moved = domain.act(a, v);
            let back = domain.act(&ai, &moved);
            let scale = 1.0f64.max(norm(v)).max(norm(a));
            ensure!(
                max_abs_difference(&back, v) <= tol * scale,
                "{domain:?}: a⁻¹ · (a · v) = {back:?} ≠ v = {v:?} (a = {a:?})"
            );
            if domain == Domain::SO3 {
                ensure!(
                    (norm(&moved) - norm(v)).abs() <= tol * scale,
                    "SO3: |R v| = {} ≠ |v| = {} (a = {a:?})",
                    norm(&moved),
                    norm(v)
                );
            }
        }
        for b in elements {
            let ab = domain.compose(a, b);
            if let Some(q) = quaternion_range(domain) {
                let nq = norm(&ab[q]);
                ensure!((nq - 1.0).abs() <= 1e-12, "{domain:?}: |q| = {nq} after compose (a = {a:?}, b = {b:?})");
            }
            for v in vectors {
                let lhs = domain.act(&ab, v);
                let rhs = domain.act(a, &domain.act(b, v));
                let scale = 1.0f64.max(norm(v)).max(norm(a)).max(norm(b));
                ensure!(
                    max_abs_difference(&lhs, &rhs) <= tol * scale,
                    "{domain:?}: (a ∘ b) · v = {lhs:?} ≠ a · (b · v) = {rhs:?} (a = {a:?}, b = {b:?}, v = {v:?})"
                );
            }
            for c in elements.iter().take(3) {
                let left = domain.compose(&ab, c);
                let right = domain.compose(a, &domain.compose(b, c));
                let scale = 1.0f64.max(norm(a)).max(norm(b)).max(norm(c));
                ensure!(
                    point_distance(domain, &left, &right) <= tol * scale,
                    "{domain:?}: (a ∘ b) ∘ c = {left:?} ≠ a ∘ (b ∘ c) = {right:?}"
                );
            }
        }
    }
    Ok(())
}

// --- validation --------------------------------------------------------------------------

/// Check [`Domain::validate`]: wrong size, NaN and ±∞ at every index are refused; quaternions of
/// zero norm or far from unit norm are refused; a near-unit one is normalized; a valid point is
/// returned unchanged (up to the normalization of its quaternion).
pub fn check_validate(domain: Domain, valid: &[f64]) -> CheckResult {
    let m = domain.ambient_dim();
    ensure!(valid.len() == m, "{domain:?}: the valid sample must have {m} values");
    let accepted =
        domain.validate(valid).map_err(|e| CheckError(format!("{domain:?}: valid {valid:?} refused: {e}")))?;
    ensure!(
        max_abs_difference(&accepted, valid) <= 1e-12,
        "{domain:?}: validate changed the valid point {valid:?} into {accepted:?}"
    );
    for len in [0, m.saturating_sub(1), m + 1] {
        let wrong: Vec<f64> = (0..len).map(|i| valid.get(i).copied().unwrap_or(0.5)).collect();
        let got = domain.validate(&wrong);
        ensure!(
            got == Err(DomainError::WrongSize { expected: m, got: len }),
            "{domain:?}: {len} values gave {got:?}, not WrongSize"
        );
    }
    for index in 0..m {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut x = valid.to_vec();
            x[index] = bad;
            let got = domain.validate(&x);
            ensure!(
                matches!(got, Err(DomainError::NotFinite { index: i, .. }) if i == index),
                "{domain:?}: {bad} at index {index} gave {got:?}, not NotFinite {{ index: {index} }}"
            );
        }
    }
    let Some(q) = quaternion_range(domain) else {
        return Ok(());
    };
    let with_quaternion = |quat: [f64; 4]| {
        let mut x = valid.to_vec();
        x[q.clone()].copy_from_slice(&quat);
        x
    };
    let got = domain.validate(&with_quaternion([0.0; 4]));
    ensure!(got == Err(DomainError::ZeroNormQuaternion), "{domain:?}: zero quaternion gave {got:?}");
    let unit = &valid[q.clone()];
    for factor in [2.0, 0.5, 1.01, 0.99, 1e-3] {
        let scaled = [unit[0] * factor, unit[1] * factor, unit[2] * factor, unit[3] * factor];
        let got = domain.validate(&with_quaternion(scaled));
        ensure!(
            matches!(got, Err(DomainError::NonUnitQuaternion { .. })),
            "{domain:?}: quaternion of norm {factor} gave {got:?}, not NonUnitQuaternion"
        );
    }
    // so small that its norm underflows: refused either way
    let tiny =
        domain.validate(&with_quaternion([unit[0] * 1e-200, unit[1] * 1e-200, unit[2] * 1e-200, unit[3] * 1e-200]));
    ensure!(tiny.is_err(), "{domain:?}: quaternion of norm 1e-200 accepted as {tiny:?}");
    // typed-in values such as (0.7071, 0, 0, 0.7071) are accepted and normalized
    for factor in [1.0 + 5e-4, 1.0 - 5e-4] {
        let scaled = [unit[0] * factor, unit[1] * factor, unit[2] * factor, unit[3] * factor];
        let got = domain
            .validate(&with_quaternion(scaled))
            .map_err(|e| CheckError(format!("{domain:?}: near-unit quaternion (norm {factor}) refused: {e}")))?;
        ensure!(
            (norm(&got[q.clone()]) - 1.0).abs() <= 1e-14,
            "{domain:?}: near-unit quaternion not normalized: {got:?}"
        );
        ensure!(
            max_abs_difference(&got[q.clone()], unit) <= 1e-12,
            "{domain:?}: normalizing {scaled:?} gave {got:?}, not {unit:?}"
        );
    }
    Ok(())
}

/// Everything above on `samples` random points and increments drawn from `seed`.
pub fn check_domain(domain: Domain, seed: u64, samples: usize) -> CheckResult {
    let mut rng = SampleRng::new(seed);
    let points: Vec<Vec<f64>> = (0..samples).map(|_| random_point(domain, &mut rng)).collect();
    let increments: Vec<Vec<f64>> = (0..samples).map(|_| random_increment(domain, &mut rng, PI - 1e-3)).collect();
    let vectors: Vec<Vec<f64>> = (0..samples).map(|_| rng.normal_vector(action_dim(domain), 3.0)).collect();
    check_manifold_axioms(domain, &points, &increments, 1e-9)?;
    check_group_axioms(domain, &points, &vectors, 1e-9)?;
    for p in &points {
        check_validate(domain, p)?;
    }
    Ok(())
}

// --- factor Jacobians --------------------------------------------------------------------

/// Step of the central differences in [`check_factor_jacobians`].
pub const JACOBIAN_FD_STEP: f64 = 1e-6;

/// Central finite-difference Jacobian of `factor`'s whitened residual with respect to the
/// tangent coordinates of variable `index`, perturbing through ⊞.
pub fn numerical_jacobian(factor: &dyn Factor, variables: &[&Variable], index: usize, step: f64) -> DMatrix<f64> {
    let k = variables[index].domain.tangent_dim();
    let mut jacobian = DMatrix::zeros(factor.residual_dim(), k);
    let evaluate_at = |delta: &[f64]| -> DVector<f64> {
        let var = variables[index];
        let moved = Variable { domain: var.domain, value: var.domain.plus(&var.value, delta), fixed: var.fixed };
        let perturbed: Vec<&Variable> =
            variables.iter().enumerate().map(|(i, v)| if i == index { &moved } else { *v }).collect();
        factor.residual(&perturbed)
    };
    for c in 0..k {
        let mut delta = vec![0.0; k];
        delta[c] = step;
        let up = evaluate_at(&delta);
        delta[c] = -step;
        let down = evaluate_at(&delta);
        jacobian.set_column(c, &((up - down) / (2.0 * step)));
    }
    jacobian
}

/// Compare every Jacobian block of [`Factor::linearize`] with central differences through ⊞;
/// check the residual it returns is [`Factor::residual`]'s and that fixed variables get `None`.
/// An entry passes when `|J − J_fd| ≤ tol · max(1, |J_fd|)` (use ~1e-6 with whitened residuals
/// of moderate size).
pub fn check_factor_jacobians(factor: &dyn Factor, variables: &[&Variable], tol: f64) -> CheckResult {
    let kind = factor.kind().to_string();
    ensure!(
        variables.len() == factor.variables().len(),
        "{kind}: {} variables given, the factor touches {}",
        variables.len(),
        factor.variables().len()
    );
    let n = factor.residual_dim();
    let residual = factor.residual(variables);
    ensure!(residual.len() == n, "{kind}: residual has {} entries, residual_dim() says {n}", residual.len());
    ensure!(residual.iter().all(|v| v.is_finite()), "{kind}: residual {residual} is not finite");
    let linearization = factor.linearize(variables);
    ensure!(
        linearization.residual.len() == n
            && max_abs_difference(linearization.residual.as_slice(), residual.as_slice())
                <= 1e-12 * 1.0f64.max(residual.amax()),
        "{kind}: linearize() residual {} ≠ residual() {}",
        linearization.residual,
        residual
    );
    ensure!(
        linearization.jacobians.len() == variables.len(),
        "{kind}: {} Jacobian blocks for {} variables",
        linearization.jacobians.len(),
        variables.len()
    );
    for (i, (var, block)) in variables.iter().zip(&linearization.jacobians).enumerate() {
        let k = var.domain.tangent_dim();
        let block = match (var.fixed, block) {
            (true, None) => continue,
            (true, Some(_)) => {
                return Err(CheckError(format!("{kind}: variable {i} is fixed but has a Jacobian block")))
            }
            (false, None) => return Err(CheckError(format!("{kind}: variable {i} is free but has no Jacobian block"))),
            (false, Some(b)) => b,
        };
        ensure!(
            block.nrows() == n && block.ncols() == k,
            "{kind}: Jacobian of variable {i} ({:?}) is {}×{}, expected {n}×{k}",
            var.domain,
            block.nrows(),
            block.ncols()
        );
        let numerical = numerical_jacobian(factor, variables, i, JACOBIAN_FD_STEP);
        for c in 0..k {
            for r in 0..n {
                let (analytic, fd) = (block[(r, c)], numerical[(r, c)]);
                ensure!(
                    analytic.is_finite() && (analytic - fd).abs() <= tol * 1.0f64.max(fd.abs()),
                    "{kind}: variable {i} ({:?}), entry ({r}, {c}): Jacobian {analytic} but central difference \
                     {fd} (difference {:e}, tolerance {tol:e}; value {:?})",
                    var.domain,
                    analytic - fd,
                    var.value
                );
            }
        }
    }
    for (i, c) in factor.unread_coordinates() {
        ensure!(i < variables.len(), "{kind}: unread coordinate of variable {i}, the factor has {}", variables.len());
        let k = variables[i].domain.tangent_dim();
        ensure!(c < k, "{kind}: unread coordinate {c} of variable {i}, whose tangent has {k}");
        let numerical = numerical_jacobian(factor, variables, i, JACOBIAN_FD_STEP);
        let analytic = linearization.jacobians[i].as_ref().map_or(0.0, |b| b.column(c).amax());
        ensure!(
            analytic == 0.0 && numerical.column(c).amax() <= tol,
            "{kind}: coordinate {c} of variable {i} is declared unread, but its Jacobian column is {analytic:e} \
             (central difference {:e})",
            numerical.column(c).amax()
        );
    }
    check_fast_linearization(factor, variables, &linearization)
}

/// [`Factor::linearize_into`] against [`Factor::linearize`] (see the module docs).
fn check_fast_linearization(factor: &dyn Factor, variables: &[&Variable], reference: &Linearization) -> CheckResult {
    let kind = factor.kind().to_string();
    let n = factor.residual_dim();
    let mut columns = Vec::with_capacity(variables.len());
    let mut m = 0;
    for var in variables {
        columns.push((!var.fixed).then_some(m));
        if !var.fixed {
            m += var.domain.tangent_dim();
        }
    }
    let mut residual = vec![0.0; n];
    let mut jacobian = vec![0.0; n * m];
    factor.linearize_into(variables, &columns, &mut residual, &mut jacobian);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * 1.0f64.max(b.abs());
    for (r, (&fast, &want)) in residual.iter().zip(reference.residual.iter()).enumerate() {
        ensure!(close(fast, want), "{kind}: fast-path residual[{r}] = {fast} but linearize() gives {want}");
    }
    for (i, (column, block)) in columns.iter().zip(&reference.jacobians).enumerate() {
        let (Some(first), Some(block)) = (column, block) else { continue };
        for c in 0..block.ncols() {
            for r in 0..n {
                let fast = jacobian[(first + c) * n + r];
                ensure!(
                    close(fast, block[(r, c)]),
                    "{kind}: variable {i}, entry ({r}, {c}): fast-path Jacobian {fast} but linearize() gives {}",
                    block[(r, c)]
                );
            }
        }
    }
    // a variable named twice: give the first two free variables of one domain the same
    // columns; the fast path must return the sum of their two blocks
    let free: Vec<usize> = (0..variables.len()).filter(|&i| !variables[i].fixed).collect();
    let pair = free.iter().enumerate().find_map(|(a, &i)| {
        free[a + 1..].iter().find(|&&j| variables[j].domain == variables[i].domain).map(|&j| (i, j))
    });
    if let Some((i, j)) = pair {
        let mut shared = columns.clone();
        shared[j] = shared[i];
        let mut jacobian = vec![0.0; n * m];
        factor.linearize_into(variables, &shared, &mut residual, &mut jacobian);
        let (bi, bj) = (reference.jacobians[i].as_ref(), reference.jacobians[j].as_ref());
        let (Some(bi), Some(bj), Some(first)) = (bi, bj, shared[i]) else { return Ok(()) };
        // the derivative along a shared direction is at x_i ⊞ δ and x_j ⊞ δ together: that is
        // the sum of the two blocks only at δ = 0, which is where it is taken
        for c in 0..bi.ncols() {
            for r in 0..n {
                let (fast, want) = (jacobian[(first + c) * n + r], bi[(r, c)] + bj[(r, c)]);
                ensure!(
                    (fast - want).abs() <= 1e-12 * 1.0f64.max(bi[(r, c)].abs()).max(bj[(r, c)].abs()),
                    "{kind}: variables {i} and {j} sharing columns, entry ({r}, {c}): fast path {fast} but the sum \
                     of the blocks is {want}"
                );
            }
        }
    }
    Ok(())
}

/// A hand-written [`Residual::jacobian_into`] against the automatic derivative of the same
/// residual ([`AutoDiffFactor::linearize_autodiff`]): the hand-written path must be taken (it
/// returns `true`) and agree with the dual numbers entry by entry, `|J − J_AD| ≤ tol ·
/// max(1, |J_AD|)`, residual included. Run it beside [`check_factor_jacobians`], which checks
/// the same factor against central differences.
pub fn check_hand_written_jacobian<R: Residual>(
    factor: &AutoDiffFactor<R>,
    variables: &[&Variable],
    tol: f64,
) -> CheckResult {
    let kind = factor.kind().to_string();
    let n = factor.residual_dim();
    let mut columns = Vec::with_capacity(variables.len());
    let mut m = 0;
    for var in variables {
        columns.push((!var.fixed).then_some(m));
        m += if var.fixed { 0 } else { var.domain.tangent_dim() };
    }
    let values: Vec<&[f64]> = variables.iter().map(|v| v.value.as_slice()).collect();
    let (mut error, mut jacobian) = (vec![0.0; n], vec![0.0; n * m]);
    ensure!(
        factor.residual.jacobian_into(&values, &columns, &mut error, &mut jacobian),
        "{kind}: no hand-written Jacobian for this case (the automatic one would be used)"
    );
    let (hand, automatic) = (factor.linearize(variables), factor.linearize_autodiff(variables));
    let close = |a: f64, b: f64| a.is_finite() && (a - b).abs() <= tol * 1.0f64.max(b.abs());
    for (r, (&h, &a)) in hand.residual.iter().zip(automatic.residual.iter()).enumerate() {
        ensure!(close(h, a), "{kind}: hand-written residual[{r}] = {h}, automatic {a}");
    }
    for (i, (h, a)) in hand.jacobians.iter().zip(&automatic.jacobians).enumerate() {
        match (h, a) {
            (None, None) => {}
            (Some(h), Some(a)) => {
                for c in 0..a.ncols() {
                    for r in 0..n {
                        ensure!(
                            close(h[(r, c)], a[(r, c)]),
                            "{kind}: variable {i} ({:?}), entry ({r}, {c}): hand-written {} but automatic {}",
                            variables[i].domain,
                            h[(r, c)],
                            a[(r, c)]
                        );
                    }
                }
            }
            _ => return Err(CheckError(format!("{kind}: variable {i}: a block on one side only"))),
        }
    }
    Ok(())
}
