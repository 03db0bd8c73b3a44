//! Marginal covariances of estimated variables, recovered on request.
//!
//! At the current estimate x̂ the Laplace approximation of the posterior is Gaussian in the
//! tangent spaces of the free variables, `δ ~ N(0, H⁻¹)` with `x = x̂ ⊞ δ` and `H = JᵀJ` the
//! Gauss-Newton information matrix of the whitened (and, under robust kernels, reweighted:
//! `ρ'(s) JᵀJ`) residuals — the very matrix the solver factorizes. The marginal covariance of
//! variable v is the diagonal block `(H⁻¹)_vv`, in v's tangent coordinates (for a pose
//! `[δp world, δθ body]`, see [`crate::manifold`]).
//!
//! It is computed without forming H⁻¹: H is factorized once by faer's sparse Cholesky
//! (`H = L Lᵀ`, the solver's reused symbolic analysis) and solved for the k identity columns
//! `e_j` of the requested blocks, `H X = [e_j …]`; the rows of X at a block's columns are that
//! block. Cost: one factorization plus k pairs of triangular solves.
//!
//! A fixed variable is not estimated: its covariance is zero. A free variable that no enabled
//! factor touches, or a singular H (some direction the readings do not determine), has no
//! finite covariance: that is an error, not a matrix of huge numbers.

use faer::Mat;
use nalgebra::DMatrix;

use super::graph::{FactorGraph, VarId};
use super::normal_equations::{Layout, NormalEquations};

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CovarianceRecoveryError {
    /// This free variable is touched by no enabled factor.
    Unconstrained(VarId),
    /// `JᵀJ` is not positive definite at the current estimate.
    Singular,
}

/// Marginal covariance `(H⁻¹)_vv` of each variable in `ids` (zero for fixed ones), at the
/// current values of `graph`, in the variables' tangent coordinates.
pub fn marginal_covariances(
    normal_equations: &mut NormalEquations,
    graph: &FactorGraph,
    ids: &[VarId],
) -> Result<Vec<DMatrix<f64>>, CovarianceRecoveryError> {
    let layout = Layout::new(graph);
    // (offset, size) of each requested free block, None for a fixed variable
    let mut requested = Vec::with_capacity(ids.len());
    for &id in ids {
        let var = graph.variable(id);
        let k = var.domain.tangent_dim();
        requested.push(match (var.fixed, layout.offsets.get(&id)) {
            (true, _) => None,
            (false, Some(&offset)) => Some((offset, k)),
            (false, None) => return Err(CovarianceRecoveryError::Unconstrained(id)),
        });
    }
    let columns: usize = requested.iter().flatten().map(|(_, k)| k).sum();
    if columns == 0 {
        return Ok(ids.iter().map(|&id| zeros(graph, id)).collect());
    }
    let system = normal_equations.assemble(graph, &layout);
    let no_damping = nalgebra::DVector::zeros(layout.dim);
    let llt = normal_equations.factorize(&system, &no_damping).map_err(|_| CovarianceRecoveryError::Singular)?;

    let mut rhs = Mat::<f64>::zeros(layout.dim, columns);
    let mut column = 0;
    for &(offset, k) in requested.iter().flatten() {
        for c in 0..k {
            rhs[(offset + c, column + c)] = 1.0;
        }
        column += k;
    }
    llt.solve_in_place(rhs.as_mut());

    let mut out = Vec::with_capacity(ids.len());
    let mut column = 0;
    for (&id, block) in ids.iter().zip(&requested) {
        let Some((offset, k)) = *block else {
            out.push(zeros(graph, id));
            continue;
        };
        let raw = DMatrix::from_fn(k, k, |r, c| rhs[(offset + r, column + c)]);
        column += k;
        if !raw.iter().all(|v| v.is_finite()) {
            return Err(CovarianceRecoveryError::Singular);
        }
        // H⁻¹ is symmetric; the two triangular solves leave rounding-level asymmetry
        out.push((&raw + raw.transpose()) * 0.5);
    }
    Ok(out)
}

fn zeros(graph: &FactorGraph, id: VarId) -> DMatrix<f64> {
    let k = graph.variable(id).domain.tangent_dim();
    DMatrix::zeros(k, k)
}
