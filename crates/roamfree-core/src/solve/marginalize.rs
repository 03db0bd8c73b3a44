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
//! The new factor is `r_prior(x_B) = A (x_B ⊟ x̄_B) + b` with `AᵀA = H'` and `Aᵀb = g'`, whose
//! cost `½‖r_prior‖²` equals, to second order around x̄_B, the cost of F_M minimised over M (up
//! to a constant). Both steps take a Cholesky factorization where the matrix is positive
//! definite with no pivot below a relative floor (the usual case: the leaving poses are
//! determined by their odometry, the blanket by the prior that reaches it):
//!
//! ```text
//!   H_MM = L Lᵀ:  X = L⁻¹ H_MB,  y = L⁻¹ g_M,  H' = H_BB − XᵀX,  g' = g_B − Xᵀy
//!   H'   = L'L'ᵀ: A = L'ᵀ,  b = L'⁻¹ g'
//! ```
//!
//! and otherwise an eigen-decomposition `U Λ Uᵀ` with the eigenvalues below a relative floor
//! dropped: `H_MM⁺ = U Λ⁻¹ Uᵀ` over the kept ones, and `A = Λ^{½} Uᵀ`, `b = Λ^{−½} Uᵀ g'`, a
//! prior of the rank of H' (a blanket whose gauge only the removed variables fixed). The two
//! give the same quadratic where both apply, and the factorization (n³/3 multiply-adds) costs
//! a fraction of the decomposition (an iteration of several n³): an online window slides, and
//! pays for this, at every update.
//!
//! The prior's linearization point x̄_B stays fixed: the prior is always evaluated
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

use nalgebra::{DMatrix, DMatrixView, DVector, Vector3};

use crate::manifold::{lift, so3, Domain, Scalar};

use super::factor::{AutoDiffFactor, Residual};
use super::graph::{FactorGraph, FactorId, VarId};
use super::whitener::Whitener;

/// Eigenvalues below this fraction of the largest are treated as zero (no information).
const RELATIVE_EIGENVALUE_FLOOR: f64 = 1e-12;
/// A Cholesky factorization is taken when no squared pivot is below this fraction of the
/// largest diagonal entry. Above the eigenvalue floor, so that a matrix the decomposition would
/// cut (whose smallest pivot is within a small factor of its smallest eigenvalue) goes to it.
const RELATIVE_PIVOT_FLOOR: f64 = 1e-10;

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
        accumulate(&mut h, &mut g, &blocks, &lin.residual);
    }
    let blanket: Vec<VarId> = blanket.into_iter().collect();
    let mut result = Marginalization { blanket: blanket.clone(), ..Default::default() };
    if dim > dim_m {
        let (h_schur, g_schur) = schur_complement(&h, &g, dim_m);
        let scale = largest_diagonal(h.view((dim_m, dim_m), (dim - dim_m, dim - dim_m)));
        if let Some((a, b)) = square_root(h_schur, &g_schur, scale) {
            result.rank = a.nrows();
            let prior = LinearPrior {
                domains: blanket.iter().map(|v| graph.variable(*v).domain).collect(),
                linearization_point: blanket.iter().map(|v| graph.variable(*v).value.clone()).collect(),
                a,
                b,
            };
            let whitener = Whitener::identity(result.rank);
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

/// `H += J_cᵀ J_c`, `g += J_cᵀ r` for one linearized factor, `J_c` its Jacobian blocks side by
/// side (`blocks`: each block's first row and column in H): one product per factor, scattered
/// by blocks (a variable named twice adds both of its blocks).
fn accumulate(h: &mut DMatrix<f64>, g: &mut DVector<f64>, blocks: &[(usize, &DMatrix<f64>)], residual: &DVector<f64>) {
    let width = blocks.iter().map(|(_, j)| j.ncols()).sum();
    let mut stacked = DMatrix::zeros(residual.len(), width);
    let mut at = 0;
    for (_, j) in blocks {
        stacked.columns_mut(at, j.ncols()).copy_from(j);
        at += j.ncols();
    }
    let (local_h, local_g) = (stacked.tr_mul(&stacked), stacked.tr_mul(residual));
    let mut a0 = 0;
    for (oa, ja) in blocks {
        let mut rows = g.rows_mut(*oa, ja.ncols());
        rows += local_g.rows(a0, ja.ncols());
        let mut b0 = 0;
        for (ob, jb) in blocks {
            let mut view = h.view_mut((*oa, *ob), (ja.ncols(), jb.ncols()));
            view += local_h.view((a0, b0), (ja.ncols(), jb.ncols()));
            b0 += jb.ncols();
        }
        a0 += ja.ncols();
    }
}

/// The largest diagonal entry of `m`: the scale the floors are relative to.
fn largest_diagonal(m: DMatrixView<'_, f64>) -> f64 {
    m.diagonal().iter().fold(0.0f64, |a, v| a.max(*v))
}

/// The Cholesky factor of a symmetric `m` if it is positive definite with every squared pivot
/// above [`RELATIVE_PIVOT_FLOOR`] of `scale`.
fn well_conditioned_cholesky(m: DMatrix<f64>, scale: f64) -> Option<DMatrix<f64>> {
    let largest = scale.max(largest_diagonal(m.as_view()));
    let l = m.cholesky()?.unpack();
    let smallest = l.diagonal().iter().fold(f64::INFINITY, |a, v| a.min(v * v));
    (largest > 0.0 && smallest > RELATIVE_PIVOT_FLOOR * largest).then_some(l)
}

/// `(H_BB − H_BM H_MM⁺ H_MB, g_B − H_BM H_MM⁺ g_M)` over the blanket B, the last rows and
/// columns of `h` after the `dim_m` of M (see the module docs), symmetrized.
fn schur_complement(h: &DMatrix<f64>, g: &DVector<f64>, dim_m: usize) -> (DMatrix<f64>, DVector<f64>) {
    let n = h.nrows() - dim_m;
    let h_bb = h.view((dim_m, dim_m), (n, n));
    let g_b = g.rows(dim_m, n);
    let h_mm = h.view((0, 0), (dim_m, dim_m)).into_owned();
    let (h_schur, g_schur) = if dim_m == 0 {
        (h_bb.into_owned(), g_b.into_owned())
    } else if let Some(l) = well_conditioned_cholesky(h_mm.clone(), 0.0) {
        let mut x = h.view((0, dim_m), (dim_m, n)).into_owned();
        let mut y = g.rows(0, dim_m).into_owned();
        l.solve_lower_triangular_mut(&mut x);
        l.solve_lower_triangular_mut(&mut y);
        (h_bb - x.tr_mul(&x), g_b - x.tr_mul(&y))
    } else {
        let h_bm = h.view((dim_m, 0), (n, dim_m));
        let h_mm_pinv = pseudo_inverse(&h_mm);
        (h_bb - h_bm * &h_mm_pinv * h_bm.transpose(), g_b - h_bm * &h_mm_pinv * g.rows(0, dim_m))
    };
    ((&h_schur + h_schur.transpose()) * 0.5, g_schur)
}

/// `(A, b)` with `AᵀA = h`, `Aᵀb = g`: `A = Lᵀ` of a well-conditioned Cholesky factor `L`,
/// else `Λ^{½} Uᵀ` over the eigenvalues above the floor (see the module docs); `None` if
/// `h` carries no information. The floors are relative to `scale` where it is larger than
/// `h`'s own: the information the blanket had before the elimination, so that what a
/// subtraction left of it in rounding errors is not taken for information.
fn square_root(h: DMatrix<f64>, g: &DVector<f64>, scale: f64) -> Option<(DMatrix<f64>, DVector<f64>)> {
    if let Some(l) = well_conditioned_cholesky(h.clone(), scale) {
        let mut b = g.clone();
        l.solve_lower_triangular_mut(&mut b);
        return Some((l.transpose(), b));
    }
    let n = h.nrows();
    let eig = h.symmetric_eigen();
    let largest = eig.eigenvalues.iter().fold(scale, |m, v| m.max(*v));
    let keep: Vec<usize> = (0..n).filter(|&i| informative(eig.eigenvalues[i], largest)).collect();
    if keep.is_empty() {
        return None;
    }
    let a = DMatrix::from_fn(keep.len(), n, |r, c| eig.eigenvalues[keep[r]].sqrt() * eig.eigenvectors[(c, keep[r])]);
    let b =
        DVector::from_fn(keep.len(), |r, _| eig.eigenvectors.column(keep[r]).dot(g) / eig.eigenvalues[keep[r]].sqrt());
    Some((a, b))
}

/// Whether an eigenvalue carries information: above [`RELATIVE_EIGENVALUE_FLOOR`] of `largest`
/// (the largest eigenvalue, or a larger scale), which is positive.
fn informative(eigenvalue: f64, largest: f64) -> bool {
    largest > 0.0 && eigenvalue > RELATIVE_EIGENVALUE_FLOOR * largest
}

/// Pseudo-inverse of a symmetric positive semi-definite matrix by eigen-decomposition.
fn pseudo_inverse(m: &DMatrix<f64>) -> DMatrix<f64> {
    if m.nrows() == 0 {
        return m.clone();
    }
    let eig = ((m + m.transpose()) * 0.5).symmetric_eigen();
    let largest = eig.eigenvalues.iter().fold(0.0f64, |a, v| a.max(*v));
    let inv = eig.eigenvalues.map(|l| if informative(l, largest) { 1.0 / l } else { 0.0 });
    &eig.eigenvectors * DMatrix::from_diagonal(&inv) * eig.eigenvectors.transpose()
}

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, DVector};

    use super::{largest_diagonal, schur_complement, square_root};
    use crate::testing::SampleRng;

    /// `JᵀJ` and `Jᵀr` of a random `rows × dim` Jacobian: positive definite for rows ≥ dim, of
    /// rank `rows` below.
    fn normal_equations(rng: &mut SampleRng, rows: usize, dim: usize) -> (DMatrix<f64>, DVector<f64>) {
        let j = DMatrix::from_vec(rows, dim, rng.normal_vector(rows * dim, 1.0));
        let r = DVector::from_vec(rng.normal_vector(rows, 1.0));
        (j.tr_mul(&j), j.tr_mul(&r))
    }

    /// The Schur complement of a reference computed apart from the code: SVD's pseudo-inverse.
    fn reference_schur(h: &DMatrix<f64>, g: &DVector<f64>, dim_m: usize) -> (DMatrix<f64>, DVector<f64>) {
        let n = h.nrows() - dim_m;
        if dim_m == 0 {
            return (h.clone(), g.clone());
        }
        let h_bm = h.view((dim_m, 0), (n, dim_m));
        let pinv = h.view((0, 0), (dim_m, dim_m)).into_owned().pseudo_inverse(1e-9).unwrap();
        let h_schur = h.view((dim_m, dim_m), (n, n)) - h_bm * &pinv * h_bm.transpose();
        (h_schur, g.rows(dim_m, n) - h_bm * &pinv * g.rows(0, dim_m))
    }

    fn assert_close(got: &DMatrix<f64>, want: &DMatrix<f64>, what: &str) {
        let error = (got - want).norm();
        // rounding of products of O(rows) terms of O(1): far below 1e-9 of the entries' scale
        assert!(error <= 1e-9 * want.norm().max(1.0), "{what}: error {error:e}\n{got}\n{want}");
    }

    #[test]
    fn the_schur_complement_and_the_prior_square_root_match_a_reference_at_full_and_low_rank() {
        let mut rng = SampleRng::new(11);
        // (rows, dim_m, blanket): positive definite; H_MM singular (rows < dim_m); H' singular
        for (rows, dim_m, n) in [(40, 12, 9), (30, 6, 18), (7, 12, 9), (14, 6, 12), (10, 0, 10)] {
            let (h, g) = normal_equations(&mut rng, rows, dim_m + n);
            let (h_schur, g_schur) = schur_complement(&h, &g, dim_m);
            let (want_h, want_g) = reference_schur(&h, &g, dim_m);
            let case = format!("rows {rows}, M {dim_m}, B {n}");
            assert_close(&h_schur, &want_h, &format!("{case}: H'"));
            assert_close(
                &DMatrix::from_column_slice(n, 1, g_schur.as_slice()),
                &DMatrix::from_column_slice(n, 1, want_g.as_slice()),
                &format!("{case}: g'"),
            );
            let scale = largest_diagonal(h.view((dim_m, dim_m), (n, n)));
            // the rank of H': H is of rank min(rows, dim), and eliminating M takes min(rows, dim_m)
            let rank = rows.min(dim_m + n) - rows.min(dim_m);
            let Some((a, b)) = square_root(h_schur, &g_schur, scale) else {
                assert_eq!(rank, 0, "{case}: no prior");
                continue;
            };
            assert_eq!(a.nrows(), rank, "{case}: rows of A");
            assert_close(&a.tr_mul(&a), &want_h, &format!("{case}: AᵀA"));
            let atb = a.tr_mul(&b);
            assert_close(
                &DMatrix::from_column_slice(n, 1, atb.as_slice()),
                &DMatrix::from_column_slice(n, 1, want_g.as_slice()),
                &format!("{case}: Aᵀb"),
            );
        }
    }
}
