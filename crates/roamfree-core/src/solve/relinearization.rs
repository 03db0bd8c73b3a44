//! Incremental Gauss-Newton: each factor keeps its linearization until one of its variables
//! moves past a threshold (the relinearization rule of iSAM2: Kaess et al. 2012, "iSAM2:
//! Incremental smoothing and mapping using the Bayes tree", §V.B).
//!
//! Every variable v has a linearization point θ̄_v and the estimate is `x_v = θ̄_v ⊞ Δ_v`.
//! Each factor f is linearized once at the θ̄ of its variables and its share of the normal
//! equations kept ([`LocalSystem`]: `H_f = J̄_fᵀ J̄_f`, `ḡ_f = J̄_fᵀ r̄_f`, its cost term c̄_f,
//! the Jacobian and residual reweighted by its robust kernel at θ̄). The model minimised is
//!
//! ```text
//!   F̃(Δ) = Σ_f c̄_f + ḡᵀ Δ + ½ Δᵀ H Δ,      H = Σ_f H_f,  ḡ = Σ_f ḡ_f
//!   Δ* = −H⁻¹ ḡ,   x = θ̄ ⊞ Δ*,   F̃(Δ*) = Σ_f c̄_f + ½ ḡᵀ Δ*
//! ```
//!
//! An iteration first moves the linearization point of each variable that has drifted from it,
//! `‖x_v ⊟ θ̄_v‖∞ > threshold` (θ̄_v ← x_v; a fixed variable whose value changed at all), and
//! relinearizes only the factors touching those, and the factors new since the last solve; the
//! others are copied from the cache. Then one sparse Cholesky solve of the whole system gives
//! Δ*. The solve stops when every variable's new estimate is within the threshold of its
//! linearization point ([`Termination::LinearizationConverged`]: the next iteration would
//! relinearize nothing, so it would give the same Δ*), or at the iteration cap.
//!
//! **The one-solve update.** When the first solve already settles (new readings on a converged
//! window: the usual case online), the update evaluates no nonlinear cost at all and the costs
//! it reports are those of the model, `F̃` at the start and at Δ*. With a threshold of 0 every
//! factor is relinearized at every iteration and this is Gauss-Newton.
//!
//! **Checked steps.** When it does not settle, a full step of the model can overshoot where the
//! problem is strongly nonlinear (the out-of-plane coordinates of a planar robot's 3-D poses,
//! which only the kinematic constraints hold, were seen to swing between two values, 0.5 m
//! apart, at every relinearization). So from then on each step is checked as Gauss-Newton checks
//! it ([`super::optimizer`]): on the nonlinear cost `F(x)` (the costs reported are then `F`),
//! a step that raises it replaced by damped ones, `(H + λD) δ = −(ḡ + H Δ₀)` from the current
//! `Δ₀ = x ⊟ θ̄`, and the solve stopped by the decrease rules as well.
//!
//! *First estimates* ([`super::marginalize`]): a variable in a marginal prior's blanket that has
//! one keeps it as its linearization point for as long as it has it, and is never relinearized.
//! Every factor on it, the prior included, is then linearized at the same point, so the model
//! is one quadratic and the prior's information is not counted again along directions the
//! others see at another point (Dong-Si & Mourikis 2011; GTSAM's batch fixed-lag smoother keeps
//! the linearization points of its separator the same way). Unlike the Gauss-Newton method's
//! first-estimate Jacobians, whose residuals move while their Jacobians do not, the iteration
//! is that of a fixed model and converges as one.
//!
//! Identity of what is cached: variables and factors keep their id for life (ids are never
//! reused, [`super::graph`]), so a cached factor is valid as long as the *generation* of the
//! linearization point of each of its variables is the one it was linearized at. Generations
//! are handed out in increasing order, so that is when none of them is newer than the factor's
//! linearization: one comparison per variable, and nothing stored per factor but its stamp.

use std::time::Instant;

use nalgebra::DVector;

use super::graph::{FactorId, VarId, Variable};
use super::normal_equations::{LinearSystem, LocalSystem};
use super::optimizer::{damped_retries, Run, SolveError, Termination, ROUNDING_SLACK};
use super::robust::RobustKernel;
use super::stopping::decrease_converged;

/// Relinearization threshold by default, on `‖x_v ⊟ θ̄_v‖∞` (metres, radians, or the units of a
/// parameter): a tenth of iSAM2's default 0.1, which on the online benchmarks costs accuracy.
pub const DEFAULT_RELINEARIZATION_THRESHOLD: f64 = 0.01;

/// A variable's linearization point, whether it was fixed there, and its generation.
#[derive(Clone, Debug)]
struct Point {
    value: Vec<f64>,
    fixed: bool,
    generation: u64,
}

/// A factor's local system, the last generation handed out when it was computed (its variables'
/// points are at most that new), and the robust kernel it was reweighted by (a kernel changed
/// since makes it stale too).
#[derive(Clone, Debug)]
struct CachedFactor {
    local: LocalSystem,
    linearized_at: u64,
    kernel: Option<RobustKernel>,
}

/// The linearization points and the cached factors, kept by the solver between solves. Both
/// are lists sorted by id, the order of the structure's variables and factors: at each solve a
/// merge walk of the old list with the structure's ids ([`Self::align`]) drops what left the
/// window and leaves every entry at its index in the structure, so that no look-up is hashed.
#[derive(Clone, Debug, Default)]
pub struct LinearizationCache {
    variable_ids: Vec<VarId>,
    points: Vec<Option<Point>>,
    factor_ids: Vec<FactorId>,
    factors: Vec<Option<CachedFactor>>,
    next_generation: u64,
}

/// `entries` (by `old_ids`, sorted) moved to the positions of `new_ids` (sorted): `None` where
/// an id is new, and what is not in `new_ids` dropped.
fn merged<K: Ord + Copy, T>(old_ids: &[K], entries: Vec<Option<T>>, new_ids: &[K]) -> Vec<Option<T>> {
    debug_assert!(new_ids.windows(2).all(|w| w[0] < w[1]), "ids in increasing order");
    let mut old = old_ids.iter().zip(entries).peekable();
    new_ids
        .iter()
        .map(|id| {
            while old.next_if(|(k, _)| *k < id).is_some() {}
            old.next_if(|(k, _)| *k == id).and_then(|(_, entry)| entry)
        })
        .collect()
}

impl LinearizationCache {
    /// Keep the entries of the variables `variable_ids` and factors `factor_ids` (both sorted),
    /// at their positions in these lists.
    fn align(&mut self, variable_ids: &[VarId], factor_ids: Vec<FactorId>) {
        self.points = merged(&self.variable_ids, std::mem::take(&mut self.points), variable_ids);
        self.variable_ids = variable_ids.to_vec();
        self.factors = merged(&self.factor_ids, std::mem::take(&mut self.factors), &factor_ids);
        self.factor_ids = factor_ids;
    }

    /// `point` as the linearization point of the `i`-th variable, under a new generation
    /// (returned).
    fn set_point(&mut self, i: usize, point: &Variable) -> u64 {
        self.next_generation += 1;
        let generation = self.next_generation;
        self.points[i] = Some(Point { value: point.value.clone(), fixed: point.fixed, generation });
        generation
    }

    /// The linearization points of the aligned variables (whose current values are `state`,
    /// their first estimates `first`, in the same order; `first` may be empty) and their
    /// generations: the cached point, or for a variable new to the cache, fixed or freed since,
    /// or whose first estimate is not its point, a new one — its first estimate, else where it
    /// is.
    fn points_of(&mut self, state: &[Variable], first: &[Option<Vec<f64>>]) -> (Vec<Variable>, Vec<u64>) {
        let mut points = state.to_vec();
        let mut generations = vec![0; points.len()];
        for i in 0..points.len() {
            let want = first.get(i).and_then(|f| f.as_ref());
            match &self.points[i] {
                Some(p) if p.fixed == points[i].fixed && want.is_none_or(|w| *w == p.value) => {
                    points[i].value.clone_from(&p.value);
                    generations[i] = p.generation;
                }
                _ => {
                    if let Some(w) = want {
                        points[i].value.clone_from(w);
                    }
                    generations[i] = self.set_point(i, &points[i]);
                }
            }
        }
        (points, generations)
    }

    /// The cached system of the `f`-th factor.
    fn factor(&self, f: usize) -> Option<&CachedFactor> {
        self.factors[f].as_ref()
    }
}

/// Each factor's variables (their indices in the run's state), as the structure lists them: one
/// copy of its flat list, so that the solver can be borrowed mutably while they are read.
struct Slots {
    variables: Vec<usize>,
    of: Vec<std::ops::Range<usize>>,
}

impl Slots {
    fn of(&self, factor: usize) -> &[usize] {
        &self.variables[self.of[factor].clone()]
    }
}

/// Incremental Gauss-Newton over the run's factors (see the module docs).
pub(super) fn incremental_gauss_newton(run: &mut Run<'_>, cache: &mut LinearizationCache) -> Result<(), SolveError> {
    let threshold = run.options.relinearization_threshold;
    let (offsets, factor_count, slots) = {
        let s = run.normal_equations.structure();
        // what left the graph leaves the cache (both id lists are sorted)
        cache.align(&s.variable_ids, s.factors.iter().map(|p| p.id).collect());
        let slots =
            Slots { variables: s.slot_variables.clone(), of: s.factors.iter().map(|p| p.slots.clone()).collect() };
        (s.variable_offsets.clone(), s.factors.len(), slots)
    };

    let dim = run.normal_equations.structure().dim;
    let pinned: Vec<bool> = (0..run.state.len()).map(|i| run.first.get(i).is_some_and(|f| f.is_some())).collect();
    let (mut points, mut generations) = cache.points_of(&run.state, &run.first);

    for iteration in 0..run.options.max_iterations {
        // move the points the estimate has drifted from; the model's start, Δ₀ = x ⊟ θ̄, from
        // the same differences
        let mut at_start = DVector::zeros(dim);
        for i in 0..points.len() {
            let (x, point) = (&run.state[i], &mut points[i]);
            let Some(o) = offsets[i] else {
                if !pinned[i] && x.value != point.value {
                    point.value.clone_from(&x.value);
                    generations[i] = cache.set_point(i, point);
                }
                continue;
            };
            let mut d = x.domain.minus(&x.value, &point.value);
            if !pinned[i] && beyond(&d, threshold) {
                point.value.clone_from(&x.value);
                generations[i] = cache.set_point(i, point);
                d = x.domain.minus(&x.value, &point.value);
            }
            at_start.rows_mut(o, d.len()).copy_from_slice(&d);
        }
        let reuse: Vec<Option<&LocalSystem>> = (0..factor_count)
            .zip(&run.factors)
            .map(|(f, entry)| {
                let cached = cache.factor(f)?;
                let points_unmoved = slots.of(f).iter().all(|&i| generations[i] <= cached.linearized_at);
                let valid = points_unmoved && cached.kernel == entry.robust;
                valid.then_some(&cached.local)
            })
            .collect();
        let stale: Vec<usize> = (0..reuse.len()).filter(|&f| reuse[f].is_none()).collect();
        // the points hold the first estimates already: no first-estimate pass of its own
        let system = run.normal_equations.linearize_reusing(&run.factors, &points, &[], &reuse);
        run.stats.timings.linearize += system.linearize_seconds;
        run.stats.timings.assembly += system.assembly_seconds;
        drop(reuse);
        for &f in &stale {
            let local = run.normal_equations.local_system(f);
            let linearized_at = cache.next_generation;
            cache.factors[f] = Some(CachedFactor { local, linearized_at, kernel: run.factors[f].robust });
        }
        if !system.cost.is_finite() {
            return Err(SolveError::NonFiniteCost);
        }
        run.stats.relinearized_factors += stale.len();

        // the model's full step, and x there
        // `H Δ₀` on the other core while the factorization runs: the start's model cost needs
        // it if this solve settles, and a damped retry shifts the gradient by it if it does not
        let start = Instant::now();
        let equations = &*run.normal_equations;
        let (delta, h_start) = rayon::join(
            || equations.solve(&system, &DVector::zeros(dim)),
            || equations.hessian_product(&system, &at_start),
        );
        run.stats.timings.factorize += start.elapsed().as_secs_f64();
        let delta = delta.map_err(|e| run.not_positive_definite(e))?;
        run.stats.iterations += 1;
        let mut moved = points.clone();
        run.normal_equations.apply(&mut moved, &delta);
        let settled = |state: &[Variable]| {
            (0..points.len()).all(|i| pinned[i] || !drifted(&state[i], &points[i], offsets[i].is_some(), threshold))
        };
        if iteration == 0 && settled(&moved) {
            // the one-solve update: the costs are the model's
            run.stats.initial_cost = system.cost + system.gradient.dot(&at_start) + 0.5 * at_start.dot(&h_start);
            run.stats.final_cost = system.cost + 0.5 * system.gradient.dot(&delta);
            run.state = moved;
            run.stats.termination = Termination::LinearizationConverged;
            return Ok(());
        }
        // a second solve is needed: from here on each step is checked on the cost
        let start = Instant::now();
        let locals: Vec<Option<&LocalSystem>> = (0..factor_count)
            .map(|f| {
                let cached = || &cache.factor(f).expect("every factor is cached after its linearization").local;
                slots.of(f).iter().any(|&i| pinned[i]).then(cached)
            })
            .collect();
        let checked = CheckedCost { run: &*run, locals: &locals, points: &points };
        let cost = checked.at(&run.state);
        let new_cost = checked.at(&moved);
        if iteration == 0 {
            run.stats.initial_cost = cost;
        }
        run.stats.timings.cost += start.elapsed().as_secs_f64();
        let (moved, new_cost) = if new_cost.is_finite() && new_cost <= cost + ROUNDING_SLACK * cost.abs() {
            (moved, new_cost)
        } else {
            run.stats.rejected_steps += 1;
            match damped_step(run, system, &locals, &points, (&at_start, &h_start), cost) {
                Some(step) => step,
                None => {
                    run.stats.final_cost = cost;
                    run.stats.termination = Termination::NoDescent;
                    return Ok(());
                }
            }
        };
        run.state = moved;
        run.stats.final_cost = new_cost;
        if settled(&run.state) {
            run.stats.termination = Termination::LinearizationConverged;
            return Ok(());
        }
        if let Some(rule) = decrease_converged(cost, new_cost, run.options) {
            run.stats.termination = rule;
            return Ok(());
        }
    }
    run.stats.termination = Termination::MaxIterations;
    Ok(())
}

/// The answer to a full step that raised the cost, as Gauss-Newton's: steps of the model
/// damped by a growing λ, from the current estimate (its `Δ₀ = x ⊟ θ̄` is `at_start`, `H Δ₀`
/// `h_start`),
/// `(H + λD) δ = −(ḡ + H Δ₀)`, until one lowers the cost (`None` if none does).
fn damped_step(
    run: &mut Run<'_>,
    mut system: LinearSystem,
    locals: &[Option<&LocalSystem>],
    points: &[Variable],
    (at_start, h_start): (&DVector<f64>, &DVector<f64>),
    cost: f64,
) -> Option<(Vec<Variable>, f64)> {
    system.gradient += h_start;
    let step = damped_retries(run, &system, cost, |run, delta| {
        let mut moved = points.to_vec();
        run.normal_equations.apply(&mut moved, &(at_start + delta));
        let start = Instant::now();
        let new_cost = CheckedCost { run: &*run, locals, points }.at(&moved);
        run.stats.timings.cost += start.elapsed().as_secs_f64();
        (moved, new_cost)
    });
    step.map(|(moved, new_cost, _)| (moved, new_cost))
}

/// The cost the checked steps compare. A factor on a pinned variable enters through its model,
/// `c̄_f + ḡ_fᵀ d + ½ dᵀ H_f d` with `d = x ⊟ θ̄` over its variables: that is the cost the
/// iteration minimises for it (its linearization stays at the first estimates), and the
/// nonlinear one has another minimum, so no step of the model might lower it. Every other
/// factor enters with its nonlinear cost term.
struct CheckedCost<'a, 'r> {
    run: &'a Run<'r>,
    /// The model of each factor on a pinned variable (structure order; `None`: the others).
    locals: &'a [Option<&'a LocalSystem>],
    points: &'a [Variable],
}

impl CheckedCost<'_, '_> {
    fn at(&self, state: &[Variable]) -> f64 {
        let s = self.run.normal_equations.structure();
        // x ⊟ θ̄ once per variable; a factor's d is its local columns of it
        let delta = tangent_offsets(state, self.points, &s.variable_offsets, s.dim);
        let mut refs: Vec<&Variable> = Vec::with_capacity(8);
        let mut total = 0.0;
        for (f, plan) in s.factors.iter().enumerate() {
            let Some(local) = self.locals[f] else {
                refs.clear();
                refs.extend(s.slot_variables[plan.slots.clone()].iter().map(|&i| &state[i]));
                total += self.run.factors[f].cost(&refs);
                continue;
            };
            let rows = &s.gradient_destination[plan.gradient_at..plan.gradient_at + plan.local_dim];
            let d: Vec<f64> = rows.iter().map(|&row| delta[row]).collect();
            let mut quadratic = 0.0;
            let mut at = 0;
            for q in 0..plan.local_dim {
                for p in q..plan.local_dim {
                    let h = local.hessian[at] * d[p] * d[q];
                    quadratic += if p == q { h } else { 2.0 * h };
                    at += 1;
                }
            }
            total += local.cost + local.gradient.iter().zip(&d).map(|(g, v)| g * v).sum::<f64>() + 0.5 * quadratic;
        }
        total
    }
}

/// Whether `x` has moved from its linearization point past the threshold (`‖x ⊟ θ̄‖∞`); a fixed
/// variable, at any change of its value.
fn drifted(x: &Variable, point: &Variable, free: bool, threshold: f64) -> bool {
    if !free {
        return x.value != point.value;
    }
    beyond(&x.domain.minus(&x.value, &point.value), threshold)
}

/// Whether a tangent offset `x ⊟ θ̄` is past the threshold (`‖·‖∞`), or not finite.
fn beyond(delta: &[f64], threshold: f64) -> bool {
    delta.iter().any(|d| d.abs() > threshold || !d.is_finite())
}

/// `x ⊟ θ̄` of the free variables, stacked in the layout's columns.
fn tangent_offsets(state: &[Variable], points: &[Variable], offsets: &[Option<usize>], dim: usize) -> DVector<f64> {
    let mut out = DVector::zeros(dim);
    for ((x, point), offset) in state.iter().zip(points).zip(offsets) {
        if let Some(o) = *offset {
            for (k, d) in x.domain.minus(&x.value, &point.value).into_iter().enumerate() {
                out[o + k] = d;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use proptest::prelude::*;

    use super::merged;

    proptest! {
        /// Every id of the new list gets the entry the old list had for it, and nothing else.
        #[test]
        fn a_merge_keeps_each_kept_entry_at_its_new_position(
            old in prop::collection::btree_map(0u64..60, prop::option::weighted(0.8, 0u32..1000), 0..40),
            new in prop::collection::btree_set(0u64..60, 0..40),
        ) {
            let old_ids: Vec<u64> = old.keys().copied().collect();
            let entries: Vec<Option<u32>> = old.values().copied().collect();
            let new_ids: Vec<u64> = new.iter().copied().collect();
            let out = merged(&old_ids, entries, &new_ids);
            prop_assert_eq!(out.len(), new_ids.len());
            let expected: BTreeMap<u64, Option<u32>> = old.clone();
            for (id, entry) in new_ids.iter().zip(&out) {
                prop_assert_eq!(*entry, expected.get(id).copied().flatten(), "id {}", id);
            }
        }
    }

    #[test]
    fn a_merge_drops_what_left_and_leaves_new_ids_empty() {
        let out = merged(&[1, 3, 5, 7], vec![Some('a'), Some('b'), None, Some('d')], &[0, 3, 4, 5, 7, 9]);
        assert_eq!(out, vec![None, Some('b'), None, None, Some('d'), None]);
    }
}
