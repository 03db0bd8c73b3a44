//! Assembly and solution of the block-sparse normal equations `(JᵀJ + λD) δ = −Jᵀr`.
//!
//! Only the free variables get columns, laid out one block after the other ([`Layout`]); only
//! the lower triangle of `H = JᵀJ` is stored (faer's Cholesky reads one side). Everything that
//! depends on the structure alone — pattern, destinations, symbolic Cholesky — is computed once
//! per structure ([`super::structure`]) and reused while the structure stays the same.
//!
//! One assembly ([`NormalEquations::linearize`]) is two passes:
//!
//! 1. **linearize** every enabled factor f at the current values — in parallel over chunks of
//!    factors when the graph is large — into its stacked Jacobian `J_f` (n_f × m_f), its
//!    whitened residual `r_f` and cost term `½ρ(‖r_f‖²)`; under a robust kernel both are
//!    reweighted by `√ρ'` ([`super::robust`]); then its local `J_fᵀJ_f` (lower triangle) and
//!    `J_fᵀr_f` go to the factor's own slice of flat buffers;
//! 2. **scatter** those buffers, in factor order on one thread, into the CSC values and the
//!    gradient through the precomputed destinations.
//!
//! Each factor's numbers are computed the same way whatever the chunking, and pass 2 sums in a
//! fixed order, so the system is bit-for-bit the same with any number of threads.
//!
//! The solve works on a dense copy of the variables it reads ([`NormalEquations::state`]):
//! no map look-up per factor per iteration, and a rejected step is undone by dropping a copy.
//! Beside it, the first estimates of those that have one ([`NormalEquations::first_estimates`]):
//! a factor touching such a variable takes its Jacobian there and its residual at the state
//! (first-estimate Jacobians, [`super::marginalize`]).

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::time::Instant;

use faer::sparse::{SparseColMat, SparseColMatRef, Triplet};
use faer::Mat;
use nalgebra::DVector;
use rayon::prelude::*;
// hashed per slot of the window at every update: SipHash's resistance to chosen keys buys
// nothing for ids the graph hands out, and costs as much as the look-up
use rustc_hash::FxHashSet as HashSet;

pub use super::cholesky::NotPositiveDefinite;
use super::cholesky::{CholeskyFactor, CholeskyWorkspace};
use super::graph::{FactorEntry, FactorGraph, VarId, Variable};
use super::structure::{enabled_factors, Structure};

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
        // a set of the ~500 variables a window's ~5000 slots name, rather than a sort of the slots
        let touched: HashSet<VarId> =
            graph.factors.values().filter(|e| e.enabled).flat_map(|e| e.factor.variables().iter().copied()).collect();
        let mut dim = 0;
        // collected in id order, which std's map builds in one pass rather than by insertions
        let offsets = graph
            .variables
            .iter()
            .filter(|(id, var)| !var.fixed && touched.contains(id))
            .map(|(&id, var)| {
                let offset = dim;
                dim += var.domain.tangent_dim();
                (id, offset)
            })
            .collect();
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

/// The assembled system at one linearization point.
pub struct LinearSystem {
    /// CSC values of the lower triangle of `JᵀJ` (the structure's pattern, no damping).
    values: Vec<f64>,
    /// `Jᵀr`.
    pub gradient: DVector<f64>,
    /// `diag(JᵀJ)`, for Marquardt's scaling of the damping.
    pub diagonal: DVector<f64>,
    /// `F(x) = ½ Σ ρ(‖r‖²)` at the linearization point.
    pub cost: f64,
    /// Wall time of the two passes (see the module docs).
    pub linearize_seconds: f64,
    pub assembly_seconds: f64,
}

/// One factor's share of the normal equations at its linearization point: the lower triangle
/// of `J_fᵀJ_f` (in the order `for q in 0..m { for p in q..m }`), `J_fᵀr_f` and its cost term,
/// its Jacobian and residual reweighted by its robust kernel there.
#[derive(Clone, Debug)]
pub struct LocalSystem {
    pub hessian: Vec<f64>,
    pub gradient: Vec<f64>,
    pub cost: f64,
}

/// Normal-equation builder that keeps the structure (and its buffers) between solves.
#[derive(Default)]
pub struct NormalEquations {
    structure: Option<Structure>,
    /// How many times the symbolic analysis was (re)computed, for tests and statistics.
    pub symbolic_factorizations: usize,
    hessian: Vec<f64>,
    gradient: Vec<f64>,
    costs: Vec<f64>,
    /// The Cholesky buffers, kept across changes of structure.
    workspace: CholeskyWorkspace,
}

/// One rayon task's share of the flat per-factor buffers.
struct Task<'a> {
    factors: std::ops::Range<usize>,
    hessian: &'a mut [f64],
    gradient: &'a mut [f64],
    costs: &'a mut [f64],
}

impl NormalEquations {
    pub fn new() -> Self {
        Self::default()
    }

    pub(crate) fn structure(&self) -> &Structure {
        self.structure.as_ref().expect("prepare before assembling")
    }

    /// The enabled factors of `graph` in the structure's order, (re)building the structure if
    /// the graph's structure changed since the last call.
    pub fn prepare<'g>(&mut self, graph: &'g FactorGraph, layout: &Layout) -> Vec<&'g FactorEntry> {
        let factors = enabled_factors(graph);
        if !self.structure.as_ref().is_some_and(|s| s.describes(layout, &factors)) {
            let structure = Structure::build(graph, layout, &factors, &self.workspace, self.structure.take());
            // the buffers keep their capacity (and their pages) from the structure before
            for (buffer, len) in [
                (&mut self.hessian, structure.hessian_len()),
                (&mut self.gradient, structure.gradient_destination.len()),
                (&mut self.costs, structure.factors.len()),
            ] {
                buffer.clear();
                buffer.resize(len, 0.0);
            }
            self.structure = Some(structure);
            self.symbolic_factorizations += 1;
        }
        factors.into_iter().map(|(_, e)| e).collect()
    }

    /// A copy of the variables the structure reads, in its dense order.
    pub fn state(&self, graph: &FactorGraph) -> Vec<Variable> {
        self.structure().variable_ids.iter().map(|id| graph.variables[id].clone()).collect()
    }

    /// The first estimates of the variables of [`Self::state`], in the same order (empty if no
    /// variable has one).
    pub fn first_estimates(&self, graph: &FactorGraph) -> Vec<Option<Vec<f64>>> {
        if graph.first_estimates.is_empty() {
            return Vec::new();
        }
        self.structure().variable_ids.iter().map(|id| graph.first_estimates.get(id).cloned()).collect()
    }

    /// Write the free values of `state` back into `graph`.
    pub fn write_back(&self, state: &[Variable], graph: &mut FactorGraph) {
        let s = self.structure();
        for ((id, offset), var) in s.variable_ids.iter().zip(&s.variable_offsets).zip(state) {
            if offset.is_some() {
                graph.variable_mut(*id).value.clone_from(&var.value);
            }
        }
    }

    /// `x ← x ⊞ δ` on the free variables of `state` (quaternions renormalized).
    pub fn apply(&self, state: &mut [Variable], delta: &DVector<f64>) {
        for (var, offset) in state.iter_mut().zip(&self.structure().variable_offsets) {
            let Some(off) = *offset else { continue };
            let k = var.domain.tangent_dim();
            let mut value = var.domain.plus(&var.value, &delta.as_slice()[off..off + k]);
            var.domain.renormalize(&mut value);
            var.value = value;
        }
    }

    /// Split the per-factor buffers into one task per chunk of the structure (`hessian` and
    /// `gradient` may be empty, for cost-only passes).
    fn tasks<'a>(
        structure: &Structure,
        hessian: &'a mut [f64],
        gradient: &'a mut [f64],
        costs: &'a mut [f64],
    ) -> Vec<Task<'a>> {
        let with_system = !hessian.is_empty() || !gradient.is_empty();
        let (mut hessian, mut gradient, mut costs) = (hessian, gradient, costs);
        let mut tasks = Vec::with_capacity(structure.chunks.len());
        for range in &structure.chunks {
            let first = structure.factors.get(range.start);
            let last = range.end.checked_sub(1).and_then(|l| structure.factors.get(l));
            let (h_len, g_len) = match last {
                Some(l) if with_system && range.end > range.start => (
                    l.hessian_at + l.local_dim * (l.local_dim + 1) / 2 - first.map_or(0, |f| f.hessian_at),
                    l.gradient_at + l.local_dim - first.map_or(0, |f| f.gradient_at),
                ),
                _ => (0, 0),
            };
            let (h, rest) = std::mem::take(&mut hessian).split_at_mut(h_len);
            hessian = rest;
            let (g, rest) = std::mem::take(&mut gradient).split_at_mut(g_len);
            gradient = rest;
            let (c, rest) = std::mem::take(&mut costs).split_at_mut(range.len());
            costs = rest;
            tasks.push(Task { factors: range.clone(), hessian: h, gradient: g, costs: c });
        }
        tasks
    }

    /// Linearize every enabled factor at `state` and assemble the system (see the module docs);
    /// `first`: [`Self::first_estimates`], where the Jacobians of the variables that have one
    /// are taken.
    pub fn linearize(
        &mut self,
        factors: &[&FactorEntry],
        state: &[Variable],
        first: &[Option<Vec<f64>>],
    ) -> LinearSystem {
        self.linearize_reusing(factors, state, first, &[])
    }

    /// [`Self::linearize`], except that the factors with `Some` in `reuse` (in the structure's
    /// order; an empty slice reuses nothing) are not linearized: their local system is
    /// assembled from it ([`super::relinearization`]), and [`Self::local_system`] holds only
    /// the others.
    pub fn linearize_reusing(
        &mut self,
        factors: &[&FactorEntry],
        state: &[Variable],
        first: &[Option<Vec<f64>>],
        reuse: &[Option<&LocalSystem>],
    ) -> LinearSystem {
        let start = Instant::now();
        let structure = self.structure.as_ref().expect("prepare before assembling");
        let tasks = Self::tasks(structure, &mut self.hessian, &mut self.gradient, &mut self.costs);
        let run = |task: Task<'_>| linearize_task(structure, factors, state, first, reuse, task);
        if tasks.len() == 1 {
            tasks.into_iter().for_each(run);
        } else {
            tasks.into_par_iter().for_each(run);
        }
        let linearize_seconds = start.elapsed().as_secs_f64();

        let start = Instant::now();
        // one entry past the pattern takes the products of unread coordinates (identically zero)
        let mut values = vec![0.0; structure.nnz() + 1];
        let mut gradient = DVector::zeros(structure.dim);
        for (f, plan) in structure.factors.iter().enumerate() {
            let h = plan.hessian_at..plan.hessian_at + plan.local_dim * (plan.local_dim + 1) / 2;
            let g = plan.gradient_at..plan.gradient_at + plan.local_dim;
            // a reused factor is scattered from where it is kept, not copied into the buffers
            // first: on an online window nearly every factor is reused
            let (local_h, local_g) = match reuse.get(f) {
                Some(Some(local)) => (&local.hessian[..], &local.gradient[..]),
                _ => (&self.hessian[h.clone()], &self.gradient[g.clone()]),
            };
            for (&d, &v) in structure.hessian_destination[h].iter().zip(local_h) {
                values[d as usize] += v;
            }
            for (&d, &v) in structure.gradient_destination[g].iter().zip(local_g) {
                gradient[d] += v;
            }
        }
        values.truncate(structure.nnz());
        let cost = self.costs.iter().sum();
        let diagonal = DVector::from_iterator(structure.dim, structure.diagonal_at.iter().map(|&i| values[i]));
        let assembly_seconds = start.elapsed().as_secs_f64();
        LinearSystem { values, gradient, diagonal, cost, linearize_seconds, assembly_seconds }
    }

    /// The local system of the `f`-th factor of the structure, as the last
    /// [`Self::linearize`] left it.
    pub fn local_system(&self, f: usize) -> LocalSystem {
        let plan = &self.structure().factors[f];
        let m = plan.local_dim;
        LocalSystem {
            hessian: self.hessian[plan.hessian_at..plan.hessian_at + m * (m + 1) / 2].to_vec(),
            gradient: self.gradient[plan.gradient_at..plan.gradient_at + m].to_vec(),
            cost: self.costs[f],
        }
    }

    /// `H v` for the `H = JᵀJ` of `system` (one triangle stored, in elimination order: each
    /// entry off the diagonal stands for itself and its mirror).
    pub fn hessian_product(&self, system: &LinearSystem, v: &DVector<f64>) -> DVector<f64> {
        let s = self.structure();
        let (col_ptr, row_idx) = (s.symbolic.col_ptr(), s.symbolic.row_idx());
        let rows = &s.eliminated;
        let mut out = DVector::zeros(v.len());
        for (k, &c) in rows.iter().enumerate() {
            let entries = col_ptr[k]..col_ptr[k + 1];
            for (&i, &h) in row_idx[entries.clone()].iter().zip(&system.values[entries]) {
                let r = rows[i];
                out[r] += h * v[c];
                if i != k {
                    out[c] += h * v[r];
                }
            }
        }
        out
    }

    /// `F(x) = ½ Σ ρ(‖r‖²)` at `state`, the factors evaluated as in [`Self::linearize`].
    pub fn cost(&mut self, factors: &[&FactorEntry], state: &[Variable]) -> f64 {
        let structure = self.structure.as_ref().expect("prepare before evaluating");
        let tasks = Self::tasks(structure, &mut [], &mut [], &mut self.costs);
        let run = |task: Task<'_>| {
            let mut refs: Vec<&Variable> = Vec::with_capacity(8);
            for (f, cost) in task.factors.zip(task.costs.iter_mut()) {
                let plan = &structure.factors[f];
                refs.clear();
                refs.extend(structure.slot_variables[plan.slots.clone()].iter().map(|&i| &state[i]));
                *cost = factors[f].cost(&refs);
            }
        };
        if tasks.len() == 1 {
            tasks.into_iter().for_each(run);
        } else {
            tasks.into_par_iter().for_each(run);
        }
        self.costs.iter().sum()
    }

    /// Linearize and assemble at the graph's values (for one-off uses such as covariances).
    pub fn assemble(&mut self, graph: &FactorGraph, layout: &Layout) -> LinearSystem {
        let factors = self.prepare(graph, layout);
        let state = self.state(graph);
        let first = self.first_estimates(graph);
        self.linearize(&factors, &state, &first)
    }

    fn damped_values(&self, system: &LinearSystem, damping: &DVector<f64>) -> Vec<f64> {
        let s = self.structure();
        let mut values = system.values.clone();
        for (k, &i) in s.diagonal_at.iter().enumerate() {
            values[i] += damping[k];
        }
        values
    }

    /// The lower triangle of `JᵀJ + diag(damping)` in CSC form, rows and columns in the order
    /// of δ (the solver stores it in elimination order; this is a copy, for iterative solvers).
    pub fn lower_triangle(&self, system: &LinearSystem, damping: &DVector<f64>) -> SparseColMat<usize, f64> {
        let s = self.structure();
        let values = self.damped_values(system, damping);
        let (col_ptr, row_idx) = (s.symbolic.col_ptr(), s.symbolic.row_idx());
        let rows = &s.eliminated;
        let mut triplets = Vec::with_capacity(values.len());
        for (k, &c) in rows.iter().enumerate() {
            for at in col_ptr[k]..col_ptr[k + 1] {
                let r = rows[row_idx[at]];
                triplets.push(Triplet::new(r.max(c), r.min(c), values[at]));
            }
        }
        SparseColMat::try_new_from_triplets(s.dim, s.dim, &triplets).expect("the pattern's entries, each once")
    }

    /// Sparse Cholesky factor of `JᵀJ + diag(damping)`, with the reused symbolic analysis.
    pub fn factorize(
        &self,
        system: &LinearSystem,
        damping: &DVector<f64>,
    ) -> Result<CholeskyFactor, NotPositiveDefinite> {
        let s = self.structure();
        // undamped (Gauss-Newton, the incremental solves): the assembled values as they are,
        // rather than a copy of a few hundred kilobytes to add zeros to
        let values = if damping.iter().all(|&d| d == 0.0) {
            Cow::Borrowed(&system.values[..])
        } else {
            Cow::Owned(self.damped_values(system, damping))
        };
        s.cholesky.factorize(SparseColMatRef::new(s.symbolic.as_ref(), &values))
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
            Err(NotPositiveDefinite::SOMEWHERE)
        }
    }

    /// The free variable whose block of δ holds `column`.
    pub fn variable_at(&self, column: usize) -> Option<VarId> {
        let s = self.structure();
        let block = s.variable_offsets.iter().enumerate().filter_map(|(i, o)| o.map(|o| (o, i)));
        block.filter(|&(offset, _)| offset <= column).max().map(|(_, i)| s.variable_ids[i])
    }
}

/// Pass 1 for one chunk of factors: linearize, reweight, and form the local `JᵀJ`, `Jᵀr`.
fn linearize_task(
    structure: &Structure,
    factors: &[&FactorEntry],
    state: &[Variable],
    first_estimates: &[Option<Vec<f64>>],
    reuse: &[Option<&LocalSystem>],
    task: Task<'_>,
) {
    let mut refs: Vec<&Variable> = Vec::with_capacity(8);
    let mut at_first: Vec<Variable> = Vec::with_capacity(8);
    let mut residual = vec![0.0; structure.max_residual_dim];
    let mut jacobian = vec![0.0; structure.max_jacobian_len];
    let Some(first) = structure.factors.get(task.factors.start) else { return };
    let (h0, g0) = (first.hessian_at, first.gradient_at);
    for (f, cost) in task.factors.clone().zip(task.costs.iter_mut()) {
        let plan = &structure.factors[f];
        let entry = factors[f];
        let (n, m) = (plan.residual_dim, plan.local_dim);
        if let Some(Some(local)) = reuse.get(f) {
            // its Hessian and gradient are scattered from `local` at assembly
            *cost = local.cost;
            continue;
        }
        refs.clear();
        refs.extend(structure.slot_variables[plan.slots.clone()].iter().map(|&i| &state[i]));
        let r = &mut residual[..n];
        let j = &mut jacobian[..n * m];
        j.fill(0.0);
        let slots = &structure.slot_variables[plan.slots.clone()];
        let columns = &structure.slot_columns[plan.slots.clone()];
        if !first_estimates.is_empty() && slots.iter().any(|&i| first_estimates[i].is_some()) {
            // first-estimate Jacobians: J at the first estimates, r at the state
            at_first.clear();
            at_first.extend(slots.iter().map(|&i| match &first_estimates[i] {
                Some(value) => Variable { value: value.clone(), ..state[i].clone() },
                None => state[i].clone(),
            }));
            let point: Vec<&Variable> = at_first.iter().collect();
            entry.factor.linearize_into(&point, columns, r, j);
            r.copy_from_slice(entry.factor.residual(&refs).as_slice());
        } else {
            entry.factor.linearize_into(&refs, columns, r, j);
        }
        let s: f64 = r.iter().map(|v| v * v).sum();
        // the reweighted residual's ½‖r̃‖² = ½ρ'(s)s is not the cost term ½ρ(s): keep the latter
        *cost = 0.5 * entry.robust.as_ref().map_or(s, |k| k.rho(s));
        if let Some(kernel) = &entry.robust {
            let w = kernel.weight(s).sqrt();
            r.iter_mut().for_each(|v| *v *= w);
            j.iter_mut().for_each(|v| *v *= w);
        }
        let h = &mut task.hessian[plan.hessian_at - h0..];
        let g = &mut task.gradient[plan.gradient_at - g0..plan.gradient_at - g0 + m];
        let mut at = 0;
        for q in 0..m {
            let jq = &j[q * n..(q + 1) * n];
            for p in q..m {
                h[at] = dot(&j[p * n..(p + 1) * n], jq);
                at += 1;
            }
            g[q] = dot(jq, r);
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
