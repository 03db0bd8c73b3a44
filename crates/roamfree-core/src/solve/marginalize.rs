//! Marginalization of variables into a linear prior on their Markov blanket (Carlevaris-Bianco
//! & Eustice 2013, "Generic factor-based node marginalization").
//!
//! To remove the variables M, take the factors F_M that touch them and the other free variables
//! they touch, the blanket B. Linearize F_M at the current estimate x̄ and form its normal
//! equations over [M, B] (tangent coordinates δ, x = x̄ ⊞ δ):
//!
//! ```text
//!   ½‖J δ + r‖²  →  H = JᵀJ,  g = Jᵀr
//!   eliminate M:  H' = H_BB − H_BM H_MM⁺ H_MB,   g' = g_B − H_BM H_MM⁺ g_M
//! ```
//!
//! (H_MM⁺ the pseudo-inverse, so that directions of M no factor determined do not blow up).
//! H' is made positive semi-definite by its eigen-decomposition `H' = U Λ Uᵀ` with eigenvalues
//! below a relative threshold dropped, and the new factor is
//!
//! ```text
//!   r_prior(x_B) = Λ^{½} Uᵀ (x_B ⊟ x̄_B) + Λ^{−½} Uᵀ g'
//! ```
//!
//! whose cost `½‖r_prior‖²` equals, to second order around x̄_B, the cost of F_M minimised over M
//! (up to a constant). Its linearization point x̄_B stays fixed: the prior is always evaluated
//! through `x_B ⊟ x̄_B`, so it keeps the information it had at marginalization time while the
//! other factors are relinearized at every iteration. Its Jacobian is written by hand: with
//! `d_i = x_i ⊟ x̄_i`, `∂r/∂δ_i = A_i ∂d_i/∂δ_i`, and `∂d_i/∂δ_i` is the identity except on
//! rotations, where `d = ω = log(q̄⁻¹ q)` and `q ⊞ δ = q ⊗ exp(δ)` give `J_r⁻¹(ω)`. Fixed
//! variables are never part of δ: a fixed blanket variable is a constant of the prior.
//!
//! *First-estimate Jacobians* (Huang, Mourikis & Roumeliotis 2010, "Observability-based rules
//! for designing consistent EKF SLAM estimators"; Dong-Si & Mourikis 2011 for fixed-lag
//! smoothing). The prior's information `AᵀA` about x_B is `J_Bᵀ J_B` of the removed factors at
//! x̄_B. A factor that stays and also touches x_B is relinearized at the current x_B: as x_B moves
//! away from x̄_B, the two no longer describe the same linearization, and the window may gain
//! information along directions that the readings do not determine (a gauge direction the prior
//! and the remaining factors see at different angles), which makes the covariance too small.
//! With [`marginalize_keeping_first_estimates`], each blanket variable keeps its value at the first
//! marginalization that reached it as its *first estimate* ([`FactorGraph::first_estimates`]);
//! from then on every factor touching it takes its Jacobian there (its residual still at the
//! current values: the cost and its minimum are the same, only the linearization of the
//! directions changes), and so do later marginalizations. The first estimate goes when the
//! variable is removed.

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::{DMatrix, DVector, Vector3};

use crate::manifold::{lift, so3, Domain, Scalar};

use super::factor::{AutoDiffFactor, Residual};
use super::graph::{FactorGraph, FactorId, VarId};
use super::whitener::Whitener;

/// Eigenvalues below this fraction of the largest are treated as zero (no information).
const RELATIVE_EIGENVALUE_FLOOR: f64 = 1e-12;

/// The linear prior left by a marginalization: `r = A (x ⊟ x̄) + b` over the blanket.
#[derive(Clone, Debug)]
pub struct LinearPrior {
    pub domains: Vec<Domain>,
    pub linearization_point: Vec<Vec<f64>>,
    pub a: DMatrix<f64>,
    pub b: DVector<f64>,
}

impl Residual for LinearPrior {
    fn dim(&self) -> usize {
        self.a.nrows()
    }

    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let mut delta: Vec<T> = Vec::with_capacity(self.a.ncols());
        for ((domain, xi), x0) in self.domains.iter().zip(x).zip(&self.linearization_point) {
            delta.extend(domain.minus(xi, &lift(x0)));
        }
        DVector::from_fn(self.a.nrows(), |r, _| {
            let mut v = T::cst(self.b[r]);
            for (c, d) in delta.iter().enumerate() {
                v += *d * T::cst(self.a[(r, c)]);
            }
            v
        })
    }

    /// `∂r/∂δ_i = A_i ∂(x_i ⊞ δ ⊟ x̄_i)/∂δ` at δ = 0, `A_i` the columns of variable i: the
    /// identity on Euclidean coordinates, on SE(2) (the angle's wrap has no derivative) and on
    /// positions, `J_r⁻¹(ω)` on rotations, `ω = log(q̄⁻¹ q)` (see the module docs).
    fn jacobian_into(&self, x: &[&[f64]], columns: &[Option<usize>], error: &mut [f64], jacobian: &mut [f64]) -> bool {
        let n = self.a.nrows();
        error.copy_from_slice(self.b.as_slice());
        let mut first = 0;
        for (i, ((domain, xi), x0)) in self.domains.iter().zip(x).zip(&self.linearization_point).enumerate() {
            let delta = domain.minus(xi, x0);
            let width = delta.len();
            // r += A_i (x_i ⊟ x̄_i)
            for (c, d) in delta.iter().enumerate() {
                for (e, a) in error.iter_mut().zip(self.a.column(first + c).iter()) {
                    *e += a * d;
                }
            }
            if let Some(out) = columns[i] {
                let rotation = match domain {
                    Domain::SO3 => Some((0, Vector3::new(delta[0], delta[1], delta[2]))),
                    Domain::SE3 => Some((3, Vector3::new(delta[3], delta[4], delta[5]))),
                    Domain::Euclidean(_) | Domain::SE2 => None,
                };
                // column c of the factor's Jacobian block += `values`
                let mut add_column = |c: usize, values: nalgebra::DVectorView<'_, f64>| {
                    for (o, a) in jacobian[(out + c) * n..(out + c + 1) * n].iter_mut().zip(values.iter()) {
                        *o += a;
                    }
                };
                let identity_columns = rotation.map_or(width, |(start, _)| start);
                for c in 0..identity_columns {
                    add_column(c, self.a.column(first + c));
                }
                if let Some((start, omega)) = rotation {
                    // J_r⁻¹(ω) = J_l⁻¹(−ω)
                    let jr_inv = so3::left_jacobian_inverse(&(-omega));
                    let a_rotation = self.a.columns(first + start, 3) * jr_inv;
                    for c in 0..3 {
                        add_column(start + c, a_rotation.column(c));
                    }
                }
            }
            first += width;
        }
        true
    }

    fn name(&self) -> &'static str {
        "MARGINAL_PRIOR"
    }
}

/// What a marginalization did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Marginalization {
    pub removed_variables: usize,
    /// The factors removed (those that touched the marginalized variables), in id order (a
    /// window's report of several groups lists each group's in turn).
    pub removed_factors: Vec<FactorId>,
    /// The new prior factor (none if the removed factors touched no other free variable).
    pub prior: Option<FactorId>,
    pub blanket: Vec<VarId>,
    /// Rank of the prior's information.
    pub rank: usize,
}

/// Remove `variables` and every factor touching them, adding the equivalent linear prior on
/// their Markov blanket. Disabled factors touching them are dropped (they carry no information).
/// The factors are linearized as the solver does (at the first estimates where there are some).
pub fn marginalize(graph: &mut FactorGraph, variables: &BTreeSet<VarId>) -> Marginalization {
    marginalize_impl(graph, variables, false)
}

/// [`marginalize`], and the blanket variables that have no first estimate yet get their current
/// value as one: the factors touching them take their Jacobians there from now on (see the
/// module docs).
pub fn marginalize_keeping_first_estimates(graph: &mut FactorGraph, variables: &BTreeSet<VarId>) -> Marginalization {
    marginalize_impl(graph, variables, true)
}

fn marginalize_impl(graph: &mut FactorGraph, variables: &BTreeSet<VarId>, keep_first: bool) -> Marginalization {
    // the ids' range first: a window's factors mostly read none of the few leaving poses, and
    // the comparison costs less than a look-up in the set
    let (Some(&lowest), Some(&highest)) = (variables.first(), variables.last()) else {
        return Marginalization::default();
    };
    let touching: Vec<FactorId> = graph
        .factors
        .iter()
        .filter(|(_, e)| e.factor.variables().iter().any(|v| (lowest..=highest).contains(v) && variables.contains(v)))
        .map(|(&id, _)| id)
        .collect();
    // column layout: free marginalized variables first, then the free blanket
    let mut blanket: BTreeSet<VarId> = BTreeSet::new();
    for id in &touching {
        let e = &graph.factors[id];
        if e.enabled {
            blanket
                .extend(e.factor.variables().iter().filter(|v| !variables.contains(v) && !graph.variable(**v).fixed));
        }
    }
    let mut offsets: BTreeMap<VarId, usize> = BTreeMap::new();
    let mut dim_m = 0;
    for &v in variables {
        if graph.variables.get(&v).is_some_and(|x| !x.fixed) {
            offsets.insert(v, dim_m);
            dim_m += graph.variable(v).domain.tangent_dim();
        }
    }
    let mut dim = dim_m;
    for &v in &blanket {
        offsets.insert(v, dim);
        dim += graph.variable(v).domain.tangent_dim();
    }
    let mut h = DMatrix::<f64>::zeros(dim, dim);
    let mut g = DVector::<f64>::zeros(dim);
    for id in &touching {
        let e = &graph.factors[id];
        if !e.enabled {
            continue;
        }
        // with its robust kernel's weight, and first-estimate Jacobians, as the solver sees it
        let (lin, _) = graph.linearize_factor(e);
        let blocks: Vec<(usize, &DMatrix<f64>)> = e
            .factor
            .variables()
            .iter()
            .zip(&lin.jacobians)
            .filter_map(|(v, j)| Some((*offsets.get(v)?, j.as_ref()?)))
            .collect();
        for (oa, ja) in &blocks {
            let mut rows = g.rows_mut(*oa, ja.ncols());
            rows += ja.transpose() * &lin.residual;
            for (ob, jb) in &blocks {
                let mut view = h.view_mut((*oa, *ob), (ja.ncols(), jb.ncols()));
                view += ja.transpose() * *jb;
            }
        }
    }
    let blanket: Vec<VarId> = blanket.into_iter().collect();
    let mut result = Marginalization { blanket: blanket.clone(), ..Default::default() };
    if dim > dim_m {
        let n = dim - dim_m;
        let h_mm = h.view((0, 0), (dim_m, dim_m)).into_owned();
        let h_bm = h.view((dim_m, 0), (n, dim_m)).into_owned();
        let h_mm_pinv = pseudo_inverse(&h_mm);
        let h_schur = h.view((dim_m, dim_m), (n, n)).into_owned() - &h_bm * &h_mm_pinv * h_bm.transpose();
        let g_schur = g.rows(dim_m, n).into_owned() - &h_bm * &h_mm_pinv * g.rows(0, dim_m);
        let h_schur = (&h_schur + h_schur.transpose()) * 0.5;
        let eig = h_schur.symmetric_eigen();
        let largest = eig.eigenvalues.iter().fold(0.0f64, |m, v| m.max(*v));
        let keep: Vec<usize> =
            (0..n).filter(|&i| eig.eigenvalues[i] > RELATIVE_EIGENVALUE_FLOOR * largest && largest > 0.0).collect();
        if !keep.is_empty() {
            let a = DMatrix::from_fn(keep.len(), n, |r, c| {
                eig.eigenvalues[keep[r]].sqrt() * eig.eigenvectors[(c, keep[r])]
            });
            let b = DVector::from_fn(keep.len(), |r, _| {
                let u = eig.eigenvectors.column(keep[r]);
                u.dot(&g_schur) / eig.eigenvalues[keep[r]].sqrt()
            });
            let prior = LinearPrior {
                domains: blanket.iter().map(|v| graph.variable(*v).domain).collect(),
                linearization_point: blanket.iter().map(|v| graph.variable(*v).value.clone()).collect(),
                a,
                b,
            };
            result.rank = keep.len();
            let whitener = Whitener::identity(keep.len());
            result.prior = Some(graph.add_factor(Box::new(AutoDiffFactor::new(prior, blanket.clone(), whitener))));
        }
    }
    if keep_first && result.prior.is_some() {
        for v in &blanket {
            let value = graph.variable(*v).value.clone();
            graph.first_estimates.entry(*v).or_insert(value);
        }
    }
    for id in &touching {
        graph.factors.remove(id);
    }
    for v in variables {
        graph.remove_variable(*v);
    }
    result.removed_variables = variables.len();
    result.removed_factors = touching;
    result
}

/// Pseudo-inverse of a symmetric positive semi-definite matrix by eigen-decomposition.
fn pseudo_inverse(m: &DMatrix<f64>) -> DMatrix<f64> {
    if m.nrows() == 0 {
        return m.clone();
    }
    let eig = ((m + m.transpose()) * 0.5).symmetric_eigen();
    let largest = eig.eigenvalues.iter().fold(0.0f64, |a, v| a.max(*v));
    let inv = eig.eigenvalues.map(|l| if l > RELATIVE_EIGENVALUE_FLOOR * largest && l > 0.0 { 1.0 / l } else { 0.0 });
    &eig.eigenvectors * DMatrix::from_diagonal(&inv) * eig.eigenvectors.transpose()
}
