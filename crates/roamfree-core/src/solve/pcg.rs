//! Preconditioned conjugate gradients for the Gauss-Newton system `H δ = b`, `H = JᵀJ`,
//! `b = −Jᵀr` — the paper's third solver, for problems where a sparse factorization fills in
//! too much or a rough step is enough.
//!
//! CG builds `δ_i` in the Krylov space of `M⁻¹H`, minimising the quadratic model
//! `½ δᵀHδ − bᵀδ` over it; each iteration costs one product `H p` and one application of the
//! preconditioner `M⁻¹`:
//!
//! ```text
//!   δ₀ = 0,  ρ₀ = b,  z₀ = M⁻¹ρ₀,  p₀ = z₀
//!   α = ρᵀz / pᵀHp,   δ ← δ + α p,   ρ ← ρ − α Hp,   z = M⁻¹ρ,   p ← z + (ρᵀz)_new/(ρᵀz) p
//! ```
//!
//! * **Warm start δ₀ = 0**: the Gauss-Newton step is a correction of the current estimate
//!   (which is itself warm-started from the last solve), and from δ₀ = 0 every CG iterate,
//!   converged or not, lowers the quadratic model — an early stop still gives a descent step.
//! * **Products `H v`** use the lower triangle of `JᵀJ` that [`super::normal_equations`]
//!   assembles anyway (CSC, duplicates summed): `y_i += h_ij v_j` and, off the diagonal,
//!   `y_j += h_ij v_i`. It is the same matrix the Cholesky path factorizes, so both paths
//!   solve the very same system, and a product costs one pass over its non-zeros (about the
//!   size of J's, and cheaper than `Jᵀ(J v)` over dense per-factor blocks).
//! * **Block-Jacobi preconditioner** `M = blockdiag(H_vv)`: the dense tangent block of each
//!   free variable on H's diagonal, inverted once per linearization (by Cholesky; a block that
//!   is not positive definite means that variable alone is undetermined). It removes the
//!   scaling between variables of different units (metres, radians, wheel radii) and the
//!   coupling inside a pose, which is what makes the plain iteration slow.
//! * **Stop** when the recurrence residual `‖ρ‖ ≤ tol ‖b‖` (`relative_tolerance`, default
//!   1e-8), or after `max_iterations` (default 10·n, n = len δ; in exact arithmetic CG ends
//!   within n); `pᵀHp ≤ 0` means H is not positive definite and is an error.

use faer::sparse::SparseColMatRef;
use nalgebra::{DMatrix, DVector};

use super::normal_equations::NotPositiveDefinite;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preconditioner {
    /// Inverse of each free variable's diagonal tangent block of `JᵀJ` (the default).
    BlockJacobi,
    /// No preconditioning (plain CG): for comparison.
    Identity,
}

#[derive(Clone, Debug)]
pub struct PcgOptions {
    /// Stop when `‖b − Hδ‖ ≤ relative_tolerance · ‖b‖`.
    pub relative_tolerance: f64,
    /// Cap on CG iterations per linear solve; `None` is 10·n.
    pub max_iterations: Option<usize>,
    pub preconditioner: Preconditioner,
    /// Factorize the first `JᵀJ` of each solve once by sparse Cholesky, so that an undetermined
    /// variable is an error as with Gauss-Newton (CG alone converges on a singular system; see
    /// [`super::optimizer`]). Turn off where even one factorization is too expensive.
    pub check_definiteness: bool,
}

impl Default for PcgOptions {
    fn default() -> Self {
        Self {
            relative_tolerance: 1e-8,
            max_iterations: None,
            preconditioner: Preconditioner::BlockJacobi,
            check_definiteness: true,
        }
    }
}

/// The result of one linear solve.
#[derive(Clone, Debug)]
pub struct PcgSolution {
    pub delta: DVector<f64>,
    pub iterations: usize,
    /// `‖ρ‖ / ‖b‖` at the end (by the recurrence).
    pub relative_residual: f64,
    /// Whether the tolerance was met (else the cap stopped it).
    pub converged: bool,
}

/// `y = H v` for a symmetric H of which `lower` holds the lower triangle (CSC).
pub fn symmetric_product(lower: SparseColMatRef<'_, usize, f64>, v: &DVector<f64>) -> DVector<f64> {
    let symbolic = lower.symbolic();
    let (rows, values) = (symbolic.row_idx(), lower.val());
    let mut y = DVector::zeros(v.len());
    for j in 0..lower.ncols() {
        let vj = v[j];
        let mut yj = 0.0;
        for idx in symbolic.col_range(j) {
            let (i, h) = (rows[idx], values[idx]);
            y[i] += h * vj;
            if i != j {
                yj += h * v[i];
            }
        }
        y[j] += yj;
    }
    y
}

/// `M⁻¹` of the block-Jacobi preconditioner: the inverse of each diagonal block.
pub struct BlockJacobi {
    /// (first column, inverse of the block).
    inverses: Vec<(usize, DMatrix<f64>)>,
}

impl BlockJacobi {
    /// From the lower triangle of H and the (offset, size) of each variable's block.
    pub fn new(lower: SparseColMatRef<'_, usize, f64>, blocks: &[(usize, usize)]) -> Result<Self, NotPositiveDefinite> {
        let symbolic = lower.symbolic();
        let (rows, values) = (symbolic.row_idx(), lower.val());
        let mut inverses = Vec::with_capacity(blocks.len());
        for &(offset, size) in blocks {
            let mut block = DMatrix::zeros(size, size);
            for c in 0..size {
                for idx in symbolic.col_range(offset + c) {
                    let i = rows[idx];
                    if i >= offset && i < offset + size {
                        block[(i - offset, c)] = values[idx];
                        block[(c, i - offset)] = values[idx];
                    }
                }
            }
            let inverse = block.cholesky().ok_or(NotPositiveDefinite { column: Some(offset) })?.inverse();
            inverses.push((offset, inverse));
        }
        Ok(Self { inverses })
    }

    pub fn apply(&self, r: &DVector<f64>) -> DVector<f64> {
        let mut z = DVector::zeros(r.len());
        for (offset, inverse) in &self.inverses {
            let n = inverse.nrows();
            z.rows_mut(*offset, n).copy_from(&(inverse * r.rows(*offset, n)));
        }
        z
    }
}

/// Solve `H δ = b` by PCG from δ₀ = 0; `blocks` are the (offset, size) of the variables.
pub fn solve(
    lower: SparseColMatRef<'_, usize, f64>,
    b: &DVector<f64>,
    blocks: &[(usize, usize)],
    options: &PcgOptions,
) -> Result<PcgSolution, NotPositiveDefinite> {
    let n = b.len();
    let preconditioner = match options.preconditioner {
        Preconditioner::BlockJacobi => Some(BlockJacobi::new(lower, blocks)?),
        Preconditioner::Identity => None,
    };
    let precondition = |r: &DVector<f64>| preconditioner.as_ref().map_or_else(|| r.clone(), |m| m.apply(r));
    let max_iterations = options.max_iterations.unwrap_or(10 * n.max(1));
    let b_norm = b.norm();
    let mut delta = DVector::zeros(n);
    if b_norm == 0.0 {
        return Ok(PcgSolution { delta, iterations: 0, relative_residual: 0.0, converged: true });
    }
    let target = options.relative_tolerance * b_norm;
    let mut residual = b.clone();
    let mut z = precondition(&residual);
    let mut p = z.clone();
    let mut rz = residual.dot(&z);
    let mut iterations = 0;
    while residual.norm() > target && iterations < max_iterations {
        let hp = symmetric_product(lower, &p);
        let curvature = p.dot(&hp);
        if curvature.is_nan() || curvature <= 0.0 || !rz.is_finite() {
            return Err(NotPositiveDefinite::SOMEWHERE);
        }
        let alpha = rz / curvature;
        delta.axpy(alpha, &p, 1.0);
        residual.axpy(-alpha, &hp, 1.0);
        z = precondition(&residual);
        let rz_next = residual.dot(&z);
        p = &z + &p * (rz_next / rz);
        rz = rz_next;
        iterations += 1;
    }
    let relative_residual = residual.norm() / b_norm;
    if !delta.iter().all(|v| v.is_finite()) {
        return Err(NotPositiveDefinite::SOMEWHERE);
    }
    Ok(PcgSolution { delta, iterations, relative_residual, converged: relative_residual <= options.relative_tolerance })
}
