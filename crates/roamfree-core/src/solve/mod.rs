//! The solver layer: variables, factors, and non-linear least squares over them.
//!
//! It knows nothing of sensors, robots or time: a [`Variable`] has a [`Domain`](crate::manifold::Domain)
//! (which provides ⊞ and ⊟), a value and a `fixed` flag; a [`Factor`] has a residual dimension,
//! the variables it touches and a linearization in their tangent spaces. [`FactorGraph`] holds
//! both and [`optimize`] minimises
//!
//! ```text
//!   F(x) = ½ Σ_k ‖ r_k(x) ‖²,      r_k = L_k⁻¹ e_k(x),   Σ_k = L_k L_kᵀ
//! ```
//!
//! (residuals whitened by the Cholesky factor of their covariance) by Gauss-Newton or
//! Levenberg-Marquardt or Powell's dogleg ([`dogleg`]) on the block-sparse normal equations `(JᵀJ + λD) δ = −Jᵀr`, factorized by
//! `faer`'s sparse Cholesky with the symbolic analysis reused while the structure is unchanged,
//! or by Gauss-Newton with block-Jacobi preconditioned conjugate gradients ([`pcg`]), and
//! applies `x ← x ⊞ δ`. For online updates, an incremental Gauss-Newton keeps each factor's
//! linearization until its variables move past a threshold ([`relinearization`]). A factor may carry a robust kernel ([`robust`]): its term becomes
//! `½ ρ(‖r_k‖²)`, minimised by iteratively reweighted least squares. On request, marginal
//! covariances are recovered from the same normal equations ([`covariance`]).

mod block_pattern;
pub mod cholesky;
pub mod covariance;
pub mod dogleg;
pub mod factor;
pub mod graph;
mod hessian_destinations;
pub mod levenberg_marquardt;
pub mod marginalize;
pub mod normal_equations;
pub mod optimizer;
pub mod pcg;
pub mod relinearization;
pub mod robust;
pub mod stopping;
pub mod structure;
mod subtree_schedule;
pub mod supernodal;
pub mod whitener;

pub use covariance::{marginal_covariances, CovarianceRecoveryError};
pub use factor::{AutoDiffFactor, Factor, Linearization, Residual};
pub use graph::{FactorGraph, FactorId, VarId, Variable};
pub use marginalize::{marginalize, marginalize_keeping_first_estimates, LinearPrior, Marginalization};
pub use optimizer::{optimize, SolveError, SolveStats, SolveTimings, SolverMethod, SolverOptions, Termination};
pub use pcg::{PcgOptions, Preconditioner};
pub use relinearization::{LinearizationCache, DEFAULT_RELINEARIZATION_THRESHOLD};
pub use robust::{KernelShape, RobustKernel};
pub use whitener::{CovarianceError, Whitener, WhitenerCache};
