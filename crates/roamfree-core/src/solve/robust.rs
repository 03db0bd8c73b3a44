//! Robust kernels: bounded influence of gross outliers, by iteratively reweighted least squares.
//!
//! A factor with a kernel ρ contributes `½ ρ(s)` to the cost instead of `½ s`, where
//! `s = ‖r‖²` is the squared norm of its *whitened* residual (the squared Mahalanobis distance
//! of the reading), so the kernel's scale `k` is in standard deviations whatever the sensor:
//!
//! ```text
//!   Huber:   ρ(s) = s                   (s ≤ k²)      ρ'(s) = 1
//!            ρ(s) = 2k√s − k²           (s > k²)      ρ'(s) = k/√s
//!   Cauchy:  ρ(s) = k² ln(1 + s/k²)                   ρ'(s) = 1 / (1 + s/k²)
//! ```
//!
//! Both have ρ(0) = 0, ρ'(0) = 1 (a small residual is treated as by least squares) and are
//! continuous with their first derivative. Huber's influence `√s ρ'(s)` is bounded by k (an
//! outlier pulls as one residual of k σ would); Cauchy's goes back to zero (a far outlier is
//! all but ignored, at the price of a non-convex cost).
//!
//! **Weighting.** The solver is given `r̃ = w r`, `J̃ = w J` with `w = √ρ'(s)` at the
//! linearization point: *plain IRLS weighting*, not the Triggs correction. The gradient
//! `J̃ᵀr̃ = ρ'(s) Jᵀr` is then exactly the gradient of `½ ρ(s)`, so the fixed points of the
//! iteration are the stationary points of the robust cost; the Hessian is approximated by
//! `ρ'(s) JᵀJ`, dropping the `2ρ''(s) Jᵀr rᵀJ` term. That term is negative for both kernels
//! (ρ'' ≤ 0), so leaving it out keeps the normal equations positive (semi-)definite — which the
//! Cholesky and PCG paths both rely on — at the cost of slower (linear) convergence where an
//! outlier sits near the kernel's knee. Least squares is the special case w = 1.
//!
//! A multi-dimensional residual is judged as a whole (one weight per factor, from its
//! Mahalanobis distance), so for an m-dimensional residual of inliers `s` follows χ²(m): pick k
//! accordingly (e.g. k ≈ √χ²ₘ(0.95), 2.8 for a 3-D position) if inliers should stay unweighted.

use nalgebra::DVector;
use thiserror::Error;

use super::factor::{Factor, Linearization};
use super::graph::{VarId, Variable};

/// The shape of a robust kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelShape {
    Huber,
    Cauchy,
}

impl KernelShape {
    pub fn name(self) -> &'static str {
        match self {
            KernelShape::Huber => "HUBER",
            KernelShape::Cauchy => "CAUCHY",
        }
    }
}

#[derive(Debug, Error, PartialEq)]
#[error("robust kernel {shape}: the scale k must be a finite positive number of standard deviations, got {k}")]
pub struct InvalidKernelScale {
    pub shape: &'static str,
    pub k: f64,
}

/// A kernel ρ with its scale k (in whitened units, i.e. standard deviations). Only valid
/// kernels can be built: k is finite and positive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobustKernel {
    shape: KernelShape,
    k: f64,
}

impl RobustKernel {
    pub fn new(shape: KernelShape, k: f64) -> Result<Self, InvalidKernelScale> {
        if k.is_finite() && k > 0.0 {
            Ok(Self { shape, k })
        } else {
            Err(InvalidKernelScale { shape: shape.name(), k })
        }
    }

    pub fn huber(k: f64) -> Result<Self, InvalidKernelScale> {
        Self::new(KernelShape::Huber, k)
    }

    pub fn cauchy(k: f64) -> Result<Self, InvalidKernelScale> {
        Self::new(KernelShape::Cauchy, k)
    }

    pub fn shape(&self) -> KernelShape {
        self.shape
    }

    pub fn scale(&self) -> f64 {
        self.k
    }

    /// ρ(s) for a squared whitened residual norm `s ≥ 0`.
    pub fn rho(&self, s: f64) -> f64 {
        let k2 = self.k * self.k;
        match self.shape {
            KernelShape::Huber if s <= k2 => s,
            KernelShape::Huber => 2.0 * self.k * s.sqrt() - k2,
            // ln_1p keeps ρ(s) ≈ s accurate for s ≪ k²
            KernelShape::Cauchy => k2 * (s / k2).ln_1p(),
        }
    }

    /// ρ'(s): the weight IRLS gives the factor's squared residual.
    pub fn weight(&self, s: f64) -> f64 {
        let k2 = self.k * self.k;
        match self.shape {
            KernelShape::Huber if s <= k2 => 1.0,
            KernelShape::Huber => self.k / s.sqrt(),
            KernelShape::Cauchy => 1.0 / (1.0 + s / k2),
        }
    }

    /// Scale a linearization by `√ρ'(s)` (see the module docs): the residual and every block.
    pub fn reweight(&self, linearization: &mut Linearization) {
        let w = self.weight(linearization.residual.norm_squared()).sqrt();
        linearization.residual *= w;
        for block in linearization.jacobians.iter_mut().flatten() {
            *block *= w;
        }
    }
}

/// The cost term `½ ρ(‖r‖²)` of a whitened residual (`½ ‖r‖²` without a kernel).
pub fn cost_term(kernel: Option<&RobustKernel>, residual: &DVector<f64>) -> f64 {
    let s = residual.norm_squared();
    0.5 * kernel.map_or(s, |k| k.rho(s))
}

/// A factor seen through a kernel as the solver sees it: residual `√ρ'(s) r` and the reweighted
/// linearization. For checks and reports (e.g. [`crate::testing::check_factor_jacobians`]): in
/// Huber's quadratic region `s ≤ k²` the weight is 1 and the blocks must be the derivatives of
/// the residual; elsewhere the weight depends on x and the blocks are deliberately *not* the
/// derivatives of `√ρ'(s) r` (IRLS freezes the weight), so there check the gradient instead:
/// `J̃ᵀr̃ = ∇ ½ρ(s)`.
pub struct Reweighted<'a> {
    pub factor: &'a dyn Factor,
    pub kernel: RobustKernel,
}

impl Factor for Reweighted<'_> {
    fn residual_dim(&self) -> usize {
        self.factor.residual_dim()
    }

    fn variables(&self) -> &[VarId] {
        self.factor.variables()
    }

    fn residual(&self, variables: &[&Variable]) -> DVector<f64> {
        let r = self.factor.residual(variables);
        let w = self.kernel.weight(r.norm_squared()).sqrt();
        r * w
    }

    fn linearize(&self, variables: &[&Variable]) -> Linearization {
        let mut linearization = self.factor.linearize(variables);
        self.kernel.reweight(&mut linearization);
        linearization
    }

    fn kind(&self) -> &str {
        self.factor.kind()
    }
}
