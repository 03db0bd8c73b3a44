//! Assembly and solution of the block-sparse normal equations `(JᵀJ + λD) δ = −Jᵀr`.
//!
//! Only the free variables get columns, laid out one block after the other ([`Layout`]). Every
//! enabled factor contributes `J_aᵀ J_b` for each pair of its free variables; only the lower
//! triangle is assembled (faer's Cholesky reads one side). The entries are produced in a fixed
//! order — factor by factor, pair by pair, then one diagonal entry per column for the damping —
//! so the sparsity pattern and faer's `Argsort` (which sums duplicates into CSC order) can be
//! computed once and reused with new values for as long as the structure stays the same; the
//! symbolic Cholesky (AMD ordering, elimination tree, supernodes) is reused with them. A change of
//! structure is detected by a hash over the factors' column offsets.

use std::collections::hash_map::DefaultHasher;
use std::collections::{BTreeMap, BTreeSet};
use std::hash::{Hash, Hasher};

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{Argsort, Pair, SparseColMat, SymbolicSparseColMat};
use faer::{Mat, Side};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::factor::Linearization;
use super::graph::{FactorGraph, VarId};

/// Column offset of each free variable in the stacked tangent vector δ.
#[derive(Clone, Debug)]
pub struct Layout {
    pub offsets: BTreeMap<VarId, usize>,
    pub dim: usize,
}

impl Layout {
    /// Columns for the free variables that some enabled factor touches. A free variable no
    /// factor touches (a landmark not seen yet, a sensor with no readings) has nothing to be
    /// estimated from: it is left where it is rather than made to break the factorization.
    pub fn new(graph: &FactorGraph) -> Self {
        let touched: BTreeSet<VarId> =
            graph.factors.values().filter(|e| e.enabled).flat_map(|e| e.factor.variables().iter().copied()).collect();
        let mut offsets = BTreeMap::new();
        let mut dim = 0;
        for (&id, var) in &graph.variables {
            if !var.fixed && touched.contains(&id) {
                offsets.insert(id, dim);
                dim += var.domain.tangent_dim();
            }
        }
        Self { offsets, dim }
    }

    /// `(offset, size)` of each free variable's block of δ, in column order.
    pub fn blocks(&self) -> Vec<(usize, usize)> {
        let mut starts: Vec<usize> = self.offsets.values().copied().collect();
        starts.sort_unstable();
        let ends = starts.iter().skip(1).copied().chain(std::iter::once(self.dim));
        starts.iter().zip(ends).map(|(&start, end)| (start, end - start)).collect()
    }
}

/// One factor's share of the normal equations, computed independently of the others.
struct Contribution {
    /// (column offset, Jacobian block) of each free variable touched.
    blocks: Vec<(usize, DMatrix<f64>)>,
    /// Whitened (and reweighted, under a robust kernel) residual.
    residual: DVector<f64>,
    /// The factor's cost term at the linearization point.
    cost: f64,
}

impl Contribution {
    /// Visit the lower-triangle entries of this factor's JᵀJ in the canonical order.
    fn for_each_entry(&self, mut visit: impl FnMut(usize, usize, f64), with_values: bool) {
        for (a, (off_a, ja)) in self.blocks.iter().enumerate() {
            for (off_b, jb) in self.blocks.iter().take(a + 1) {
                // put the block below the diagonal: rows from the larger offset
                let (row0, col0, jr, jc) =
                    if off_a >= off_b { (*off_a, *off_b, ja, jb) } else { (*off_b, *off_a, jb, ja) };
                let block = if with_values { Some(jr.transpose() * jc) } else { None };
                let same = row0 == col0;
                for c in 0..jc.ncols() {
                    for r in 0..jr.ncols() {
                        if same && r < c {
                            continue;
                        }
                        visit(row0 + r, col0 + c, block.as_ref().map_or(0.0, |b| b[(r, c)]));
                    }
                }
            }
        }
    }
}

/// The assembled system at one linearization point.
pub struct LinearSystem {
    /// Entry values in canonical order, the trailing `dim` ones being the damping slots.
    values: Vec<f64>,
    /// `Jᵀr`.
    pub gradient: DVector<f64>,
    /// `diag(JᵀJ)`, for Marquardt's scaling of the damping.
    pub diagonal: DVector<f64>,
    /// `F(x) = ½ Σ ρ(‖r‖²)` at the linearization point.
    pub cost: f64,
}

struct Structure {
    key: u64,
    symbolic: SymbolicSparseColMat<usize>,
    argsort: Argsort<usize>,
    cholesky: SymbolicLlt<usize>,
}

/// Normal-equation builder that keeps the symbolic analysis between solves.
#[derive(Default)]
pub struct NormalEquations {
    structure: Option<Structure>,
    /// How many times the symbolic analysis was (re)computed, for tests and statistics.
    pub symbolic_factorizations: usize,
}

#[derive(Debug)]
pub struct NotPositiveDefinite;

impl NormalEquations {
    pub fn new() -> Self {
        Self::default()
    }

    /// Linearize every enabled factor (in parallel) and assemble the system.
    pub fn assemble(&mut self, graph: &FactorGraph, layout: &Layout) -> LinearSystem {
        let entries: Vec<_> = graph.factors.values().filter(|e| e.enabled).collect();
        let contributions: Vec<Contribution> = entries
            .par_iter()
            .map(|entry| {
                let factor = entry.factor.as_ref();
                // the reweighted residual's ½‖r̃‖² = ½ρ'(s)s is not the cost term ½ρ(s): keep both
                let (Linearization { residual, jacobians }, cost) = entry.linearize(&graph.variables_of(factor));
                let mut blocks: Vec<(usize, DMatrix<f64>)> = Vec::new();
                for (id, j) in factor.variables().iter().zip(jacobians) {
                    let (Some(&offset), Some(j)) = (layout.offsets.get(id), j) else { continue };
                    // a factor may name one variable twice: its derivative is the sum of the blocks
                    match blocks.iter_mut().find(|(o, _)| *o == offset) {
                        Some((_, sum)) => *sum += j,
                        None => blocks.push((offset, j)),
                    }
                }
                Contribution { blocks, residual, cost }
            })
            .collect();

        let key = structure_key(layout.dim, &contributions);
        if self.structure.as_ref().map(|s| s.key) != Some(key) {
            self.structure = Some(build_structure(key, layout.dim, &contributions));
            self.symbolic_factorizations += 1;
        }

        let per_factor: Vec<Vec<f64>> = contributions
            .par_iter()
            .map(|c| {
                let mut v = Vec::new();
                c.for_each_entry(|_, _, x| v.push(x), true);
                v
            })
            .collect();
        let mut values: Vec<f64> = per_factor.into_iter().flatten().collect();
        values.extend(std::iter::repeat_n(0.0, layout.dim));

        let mut gradient = DVector::zeros(layout.dim);
        let mut diagonal = DVector::zeros(layout.dim);
        let mut cost = 0.0;
        for c in &contributions {
            cost += c.cost;
            for (off, j) in &c.blocks {
                let g = j.transpose() * &c.residual;
                let mut rows = gradient.rows_mut(*off, j.ncols());
                rows += &g;
                for k in 0..j.ncols() {
                    diagonal[off + k] += j.column(k).norm_squared();
                }
            }
        }
        LinearSystem { values, gradient, diagonal, cost }
    }

    /// The lower triangle of `JᵀJ + diag(damping)` in CSC form (duplicates summed).
    pub fn lower_triangle(&self, system: &LinearSystem, damping: &DVector<f64>) -> SparseColMat<usize, f64> {
        let s = self.structure.as_ref().expect("assemble before solve");
        let n = damping.len();
        let mut values = system.values.clone();
        let base = values.len() - n;
        for k in 0..n {
            values[base + k] = damping[k];
        }
        SparseColMat::new_from_argsort(s.symbolic.clone(), &s.argsort, &values)
            .expect("the values are laid out for this structure")
    }

    /// Sparse Cholesky factor of `JᵀJ + diag(damping)`, with the reused symbolic analysis.
    pub fn factorize(
        &self,
        system: &LinearSystem,
        damping: &DVector<f64>,
    ) -> Result<Llt<usize, f64>, NotPositiveDefinite> {
        let s = self.structure.as_ref().expect("assemble before solve");
        let h = self.lower_triangle(system, damping);
        Llt::try_new_with_symbolic(s.cholesky.clone(), h.as_ref(), Side::Lower).map_err(|_| NotPositiveDefinite)
    }

    /// Solve `(JᵀJ + diag(damping)) δ = −Jᵀr`.
    pub fn solve(&self, system: &LinearSystem, damping: &DVector<f64>) -> Result<DVector<f64>, NotPositiveDefinite> {
        let n = damping.len();
        let llt = self.factorize(system, damping)?;
        let mut rhs = Mat::<f64>::from_fn(n, 1, |i, _| -system.gradient[i]);
        llt.solve_in_place(rhs.as_mut());
        let delta = DVector::from_fn(n, |i, _| rhs[(i, 0)]);
        if delta.iter().all(|v| v.is_finite()) {
            Ok(delta)
        } else {
            Err(NotPositiveDefinite)
        }
    }
}

fn structure_key(dim: usize, contributions: &[Contribution]) -> u64 {
    let mut h = DefaultHasher::new();
    dim.hash(&mut h);
    for c in contributions {
        c.blocks.len().hash(&mut h);
        for (off, j) in &c.blocks {
            (off, j.ncols()).hash(&mut h);
        }
    }
    h.finish()
}

fn build_structure(key: u64, dim: usize, contributions: &[Contribution]) -> Structure {
    let mut pairs = Vec::new();
    for c in contributions {
        c.for_each_entry(|r, col, _| pairs.push(Pair { row: r, col }), false);
    }
    pairs.extend((0..dim).map(|k| Pair { row: k, col: k }));
    let (symbolic, argsort) =
        SymbolicSparseColMat::try_new_from_indices(dim, dim, &pairs).expect("indices are within the layout");
    let cholesky = SymbolicLlt::try_new(symbolic.as_ref(), Side::Lower).expect("symbolic Cholesky");
    Structure { key, symbolic, argsort, cholesky }
}
