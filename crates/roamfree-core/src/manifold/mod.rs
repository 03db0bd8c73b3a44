//! State-variable domains: Euclidean R^n, SO(3) as a unit quaternion, SE(3) as R^3 × SO(3) and
//! planar SE(2) poses `[x y θ]` as R² × SO(2) ([`se2`]).
//!
//! # The one convention
//!
//! Every domain exposes the two operators of manifold encapsulation (the paper's section 4.1):
//!
//! * `x ⊞ δ` ([`Domain::plus`]): move from the point `x` along the tangent increment `δ`;
//! * `y ⊟ x` ([`Domain::minus`]): the tangent increment that takes `x` to `y`,
//!
//! with `x ⊞ (y ⊟ x) = y` and `x ⊟ x = 0`. Rotations are perturbed on the **right**, in the
//! body frame:
//!
//! ```text
//!   q ⊞ δ = q ⊗ exp(δ)            exp(δ) = [cos(|δ|/2), sin(|δ|/2) δ/|δ|]
//!   p ⊟ q = log(q⁻¹ ⊗ p)          δ ∈ R^3 is a rotation vector (axis · angle, radians)
//! ```
//!
//! SE(3) is treated as the product manifold R^3 × SO(3): a pose `[x y z qw qx qy qz]` is
//! perturbed by `[δp δθ]` as `(p + δp, q ⊗ exp(δθ))`, i.e. the translation increment is in the
//! world frame and the rotation increment in the body frame. This keeps the position block of
//! the normal equations decoupled from the rotation block, which is what a fusion problem with
//! GPS-like absolute positions wants. The group operations (`compose`, `inverse`, `act`) are
//! the ones of SE(3) proper.
//!
//! Quaternions are stored **(w, x, y, z)** (Hamilton product, `q` rotates vectors of the body
//! frame into the reference frame: `v_ref = q ⊗ v_body ⊗ q⁻¹`) everywhere in the core.
//!
//! All operators are generic over the scalar ([`Scalar`]) so that error functions written with
//! them can be differentiated by forward-mode automatic differentiation (`num-dual`).

pub mod euclidean;
pub mod se2;
pub mod se3;
pub mod so3;

use nalgebra::RealField;
use num_dual::Dual64;
use thiserror::Error;

/// A real scalar the error functions are generic over: `f64` to evaluate, `Dual64` to
/// differentiate. `re` gives the real part, for the branches (small-angle series) whose choice
/// must not depend on the derivative part.
pub trait Scalar: RealField + Copy + Send + Sync {
    fn re(&self) -> f64;
    fn cst(v: f64) -> Self;
}

impl Scalar for f64 {
    #[inline]
    fn re(&self) -> f64 {
        *self
    }
    #[inline]
    fn cst(v: f64) -> Self {
        v
    }
}

impl Scalar for Dual64 {
    #[inline]
    fn re(&self) -> f64 {
        self.re
    }
    #[inline]
    fn cst(v: f64) -> Self {
        Dual64::from_re(v)
    }
}

/// Lift a slice of `f64` to scalars of type `T` (constants: zero derivative part).
pub fn lift<T: Scalar>(x: &[f64]) -> Vec<T> {
    x.iter().map(|&v| T::cst(v)).collect()
}

/// The domain of a state variable. The solver only ever calls `plus`/`minus` through it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Domain {
    /// R^n under addition.
    Euclidean(usize),
    /// 3-D rotations as unit quaternions (w, x, y, z).
    SO3,
    /// Poses `[x y z qw qx qy qz]`: R^3 × SO(3).
    SE3,
    /// Planar poses `[x y θ]`, θ in (−π, π]: R² × SO(2) (see [`se2`]).
    SE2,
}

#[derive(Debug, Error, PartialEq)]
pub enum DomainError {
    #[error("expected {expected} values, got {got}")]
    WrongSize { expected: usize, got: usize },
    #[error("value {index} is not finite ({value})")]
    NotFinite { index: usize, value: f64 },
    #[error("quaternion has zero norm; expected a unit quaternion (w, x, y, z)")]
    ZeroNormQuaternion,
    #[error("quaternion norm is {norm}, not 1; expected a unit quaternion (w, x, y, z)")]
    NonUnitQuaternion { norm: f64 },
}

/// How far from 1 a quaternion's norm may be before we refuse it rather than normalize it:
/// typed-in values such as (0.7071, 0, 0, 0.7071) must pass, garbage must not.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

impl Domain {
    /// Number of stored values (the ambient representation).
    pub fn ambient_dim(&self) -> usize {
        match self {
            Domain::Euclidean(n) => *n,
            Domain::SO3 => 4,
            Domain::SE3 => 7,
            Domain::SE2 => 3,
        }
    }

    /// Degrees of freedom (length of a tangent increment).
    pub fn tangent_dim(&self) -> usize {
        match self {
            Domain::Euclidean(n) => *n,
            Domain::SO3 => 3,
            Domain::SE3 => 6,
            Domain::SE2 => 3,
        }
    }

    /// The identity element (zero vector, identity rotation, identity pose).
    pub fn identity(&self) -> Vec<f64> {
        match self {
            Domain::Euclidean(n) => vec![0.0; *n],
            Domain::SO3 => vec![1.0, 0.0, 0.0, 0.0],
            Domain::SE3 => vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            Domain::SE2 => vec![0.0; 3],
        }
    }

    /// `x ⊞ δ`.
    pub fn plus<T: Scalar>(&self, x: &[T], delta: &[T]) -> Vec<T> {
        debug_assert_eq!(x.len(), self.ambient_dim());
        debug_assert_eq!(delta.len(), self.tangent_dim());
        match self {
            Domain::Euclidean(_) => euclidean::plus(x, delta),
            Domain::SO3 => so3::to_slice(&so3::plus(&so3::from_slice(x), delta)),
            Domain::SE3 => se3::plus(x, delta),
            Domain::SE2 => se2::plus(x, delta),
        }
    }

    /// `y ⊟ x`: the increment δ with `x ⊞ δ = y`.
    pub fn minus<T: Scalar>(&self, y: &[T], x: &[T]) -> Vec<T> {
        match self {
            Domain::Euclidean(_) => euclidean::minus(y, x),
            Domain::SO3 => so3::minus(&so3::from_slice(y), &so3::from_slice(x)).as_slice().to_vec(),
            Domain::SE3 => se3::minus(y, x),
            Domain::SE2 => se2::minus(y, x),
        }
    }

    /// Group composition `a ∘ b` (sum, rotation product, rigid-transform product).
    pub fn compose<T: Scalar>(&self, a: &[T], b: &[T]) -> Vec<T> {
        match self {
            Domain::Euclidean(_) => euclidean::plus(a, b),
            Domain::SO3 => so3::to_slice(&(so3::from_slice(a) * so3::from_slice(b))),
            Domain::SE3 => se3::compose(a, b),
            Domain::SE2 => se2::compose(a, b),
        }
    }

    /// Group inverse.
    pub fn inverse<T: Scalar>(&self, a: &[T]) -> Vec<T> {
        match self {
            Domain::Euclidean(_) => a.iter().map(|&v| -v).collect(),
            Domain::SO3 => so3::to_slice(&so3::from_slice(a).conjugate()),
            Domain::SE3 => se3::inverse(a),
            Domain::SE2 => se2::inverse(a),
        }
    }

    /// The group's action on a point: `x + v`, `R v`, `R v + p` (`v ∈ R²` for SE(2)).
    pub fn act<T: Scalar>(&self, a: &[T], v: &[T]) -> Vec<T> {
        match self {
            Domain::Euclidean(_) => euclidean::plus(a, v),
            Domain::SO3 => {
                let r = so3::rotate(&so3::from_slice(a), &nalgebra::Vector3::from_column_slice(v));
                r.as_slice().to_vec()
            }
            Domain::SE3 => se3::act(a, &nalgebra::Vector3::from_column_slice(v)).as_slice().to_vec(),
            Domain::SE2 => se2::act(a, v),
        }
    }

    /// Check (and canonicalize) a user-given value: size, finiteness, unit quaternion. A
    /// quaternion within [`QUATERNION_NORM_TOLERANCE`] of unit norm is normalized; an SE(2)
    /// heading is wrapped to (−π, π].
    pub fn validate(&self, x: &[f64]) -> Result<Vec<f64>, DomainError> {
        if x.len() != self.ambient_dim() {
            return Err(DomainError::WrongSize { expected: self.ambient_dim(), got: x.len() });
        }
        if let Some((index, &value)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(DomainError::NotFinite { index, value });
        }
        let mut out = x.to_vec();
        let quaternion_start = match self {
            Domain::Euclidean(_) => return Ok(out),
            Domain::SO3 => 0,
            Domain::SE3 => 3,
            Domain::SE2 => {
                out[2] = se2::wrap_angle(out[2]);
                return Ok(out);
            }
        };
        let q = &mut out[quaternion_start..quaternion_start + 4];
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm == 0.0 {
            return Err(DomainError::ZeroNormQuaternion);
        }
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(DomainError::NonUnitQuaternion { norm });
        }
        q.iter_mut().for_each(|v| *v /= norm);
        Ok(out)
    }
}

impl Domain {
    /// Undo the rounding drift of repeated ⊞ on a stored value: rescale quaternions to unit norm.
    pub fn renormalize(&self, x: &mut [f64]) {
        let q = match self {
            // SE(2)'s ⊞ wraps the heading itself: nothing drifts
            Domain::Euclidean(_) | Domain::SE2 => return,
            Domain::SO3 => &mut x[0..4],
            Domain::SE3 => &mut x[3..7],
        };
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        q.iter_mut().for_each(|v| *v /= norm);
    }
}
