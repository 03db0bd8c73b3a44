//! Gauss-Newton, Levenberg-Marquardt and preconditioned conjugate gradients over a
//! [`FactorGraph`].
//!
//! Gauss-Newton solves `JᵀJ δ = −Jᵀr` and always takes the step: a fixed, predictable cost per
//! iteration, what online tracking wants.
//!
//! PCG is Gauss-Newton whose linear system is solved iteratively by conjugate gradients with
//! the block-Jacobi preconditioner ([`super::pcg`]), from δ₀ = 0, to the relative residual
//! `options.pcg.relative_tolerance`; the CG iterations are counted in
//! [`SolveStats::cg_iterations`]. It reaches the Cholesky path's solution (each outer iteration
//! shrinks the error by about the CG tolerance) and never factorizes, but block-Jacobi leaves
//! the conditioning of long pose chains alone: there a step takes on the order of n CG
//! iterations (bench/RESULTS.md), so it pays where fill-in, not conditioning, is the problem.
//!
//! Levenberg-Marquardt solves `(JᵀJ + λD) δ = −Jᵀr` with Marquardt's scaling
//! `D = diag(JᵀJ)` (clamped away from 0 so that unobserved directions are damped too) and
//! adapts λ by the gain ratio `ρ = (F(x) − F(x ⊞ δ)) / (½ δᵀ(λDδ − Jᵀr))` (Nielsen's rule:
//! shrink λ by `max(1/3, 1 − (2ρ − 1)³)` on success, grow it by a doubling factor ν on failure);
//! a step that does not lower the cost is undone. Each linearization counts as one iteration;
//! at most [`MAX_RETRIES`] damped re-solves are tried within one.
//!
//! Both stop at the iteration budget, when the relative cost decrease falls below
//! `function_tolerance`, or when the largest step component falls below `step_tolerance`.

use std::time::Instant;

use nalgebra::DVector;
use thiserror::Error;

use super::covariance::{marginal_covariances, CovarianceRecoveryError};
use super::graph::{FactorGraph, VarId};
use super::normal_equations::{Layout, NormalEquations};
use super::pcg::{self, PcgOptions};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolverMethod {
    GaussNewton,
    LevenbergMarquardt,
    /// Gauss-Newton steps solved by block-Jacobi preconditioned conjugate gradients.
    Pcg,
}

#[derive(Clone, Debug)]
pub struct SolverOptions {
    pub method: SolverMethod,
    pub max_iterations: usize,
    /// Stop when `(F_prev − F) / F_prev` falls below this.
    pub function_tolerance: f64,
    /// Stop when `max |δ_i|` falls below this.
    pub step_tolerance: f64,
    /// Initial λ; Marquardt's scaling `D = diag(JᵀJ)` makes it relative to the curvature.
    pub initial_lambda: f64,
    /// Stop rule and preconditioner of the CG solves of [`SolverMethod::Pcg`].
    pub pcg: PcgOptions,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            method: SolverMethod::GaussNewton,
            max_iterations: 20,
            function_tolerance: 1e-12,
            step_tolerance: 1e-12,
            initial_lambda: 1e-5,
            pcg: PcgOptions::default(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// The iteration budget was used up.
    MaxIterations,
    /// The relative cost decrease fell below `function_tolerance`.
    CostConverged,
    /// The step fell below `step_tolerance`.
    StepConverged,
    /// Nothing to estimate: every variable is fixed (or no factor is enabled).
    NothingToSolve,
    /// Levenberg-Marquardt could not find a step lowering the cost (λ grew past its limit).
    NoDescent,
}

/// What one call of the solver did.
#[derive(Clone, Debug)]
pub struct SolveStats {
    pub method: SolverMethod,
    pub iterations: usize,
    pub rejected_steps: usize,
    pub initial_cost: f64,
    pub final_cost: f64,
    pub seconds: f64,
    pub termination: Termination,
    pub factors: usize,
    pub free_variables: usize,
    /// Length of δ.
    pub tangent_dim: usize,
    pub symbolic_factorizations: usize,
    /// Conjugate-gradient iterations, summed over the linear solves (0 unless PCG).
    pub cg_iterations: usize,
}

#[derive(Debug, Error, PartialEq)]
pub enum SolveError {
    #[error(
        "the normal equations are not positive definite: some free variable is not determined by the \
         readings (fix it, add a prior, or use Levenberg-Marquardt)"
    )]
    NotPositiveDefinite,
    #[error("the cost became non-finite; check the readings and the initial guesses")]
    NonFiniteCost,
}

/// Upper limit of λ before Levenberg-Marquardt gives up on a linearization point.
const MAX_LAMBDA: f64 = 1e16;
/// Damped re-solves per iteration before giving up.
pub const MAX_RETRIES: usize = 10;
/// Smallest entry of Marquardt's scaling `D`, relative to the largest.
const MIN_SCALING: f64 = 1e-9;

/// A solver that keeps its symbolic factorization (and LM's λ) between calls.
#[derive(Default)]
pub struct Solver {
    normal_equations: NormalEquations,
}

impl Solver {
    pub fn new() -> Self {
        Self::default()
    }

    /// Move the solver (and its cached symbolic analysis) out, leaving a fresh one.
    pub fn take(&mut self) -> Self {
        std::mem::take(self)
    }

    /// Minimise `F(x)` over the free variables of `graph`; on error they are left as they were.
    pub fn solve(&mut self, graph: &mut FactorGraph, options: &SolverOptions) -> Result<SolveStats, SolveError> {
        let start = Instant::now();
        let layout = Layout::new(graph);
        let symbolic_before = self.normal_equations.symbolic_factorizations;
        let mut stats = SolveStats {
            method: options.method,
            iterations: 0,
            rejected_steps: 0,
            initial_cost: 0.0,
            final_cost: 0.0,
            seconds: 0.0,
            termination: Termination::MaxIterations,
            factors: graph.factors.values().filter(|e| e.enabled).count(),
            free_variables: layout.offsets.len(),
            tangent_dim: layout.dim,
            symbolic_factorizations: 0,
            cg_iterations: 0,
        };
        let cost = graph.cost();
        if !cost.is_finite() {
            return Err(SolveError::NonFiniteCost);
        }
        stats.initial_cost = cost;
        stats.final_cost = cost;
        if layout.dim == 0 || stats.factors == 0 {
            stats.termination = Termination::NothingToSolve;
            stats.seconds = start.elapsed().as_secs_f64();
            return Ok(stats);
        }
        let start_values = snapshot(graph, &layout);
        let result = match options.method {
            SolverMethod::GaussNewton | SolverMethod::Pcg => self.gauss_newton(graph, &layout, options, &mut stats),
            SolverMethod::LevenbergMarquardt => self.levenberg_marquardt(graph, &layout, options, &mut stats),
        };
        if result.is_err() {
            // a failed solve must not leave the variables at a diverged (possibly non-finite)
            // iterate, from which every later solve would fail too
            restore(graph, start_values);
        }
        stats.symbolic_factorizations = self.normal_equations.symbolic_factorizations - symbolic_before;
        stats.seconds = start.elapsed().as_secs_f64();
        result.map(|_| stats)
    }

    fn gauss_newton(
        &mut self,
        graph: &mut FactorGraph,
        layout: &Layout,
        options: &SolverOptions,
        stats: &mut SolveStats,
    ) -> Result<(), SolveError> {
        let mut previous_cost = stats.initial_cost;
        let zero = DVector::zeros(layout.dim);
        let blocks = layout.blocks();
        for _ in 0..options.max_iterations {
            let system = self.normal_equations.assemble(graph, layout);
            let delta = if options.method == SolverMethod::Pcg {
                let lower = self.normal_equations.lower_triangle(&system, &zero);
                let solution = pcg::solve(lower.as_ref(), &(-&system.gradient), &blocks, &options.pcg)
                    .map_err(|_| SolveError::NotPositiveDefinite)?;
                stats.cg_iterations += solution.iterations;
                solution.delta
            } else {
                self.normal_equations.solve(&system, &zero).map_err(|_| SolveError::NotPositiveDefinite)?
            };
            apply(graph, layout, &delta);
            stats.iterations += 1;
            let cost = graph.cost();
            if !cost.is_finite() {
                return Err(SolveError::NonFiniteCost);
            }
            stats.final_cost = cost;
            if step_converged(&delta, options) {
                stats.termination = Termination::StepConverged;
                return Ok(());
            }
            if cost_converged(previous_cost, cost, options) {
                stats.termination = Termination::CostConverged;
                return Ok(());
            }
            previous_cost = cost;
        }
        stats.termination = Termination::MaxIterations;
        Ok(())
    }

    fn levenberg_marquardt(
        &mut self,
        graph: &mut FactorGraph,
        layout: &Layout,
        options: &SolverOptions,
        stats: &mut SolveStats,
    ) -> Result<(), SolveError> {
        let mut cost = stats.initial_cost;
        let mut lambda: Option<f64> = None;
        let mut nu = 2.0;
        for _ in 0..options.max_iterations {
            let system = self.normal_equations.assemble(graph, layout);
            let max_diag = system.diagonal.max().max(f64::MIN_POSITIVE);
            let scaling = system.diagonal.map(|d| d.max(MIN_SCALING * max_diag));
            let lam = *lambda.get_or_insert(options.initial_lambda);
            stats.iterations += 1;
            let mut lam = lam;
            let mut accepted = false;
            for _ in 0..MAX_RETRIES {
                let damping = &scaling * lam;
                let delta = match self.normal_equations.solve(&system, &damping) {
                    Ok(d) => d,
                    Err(_) => {
                        // not positive definite even with damping: damp harder
                        lam *= nu;
                        nu *= 2.0;
                        stats.rejected_steps += 1;
                        continue;
                    }
                };
                let saved = snapshot(graph, layout);
                apply(graph, layout, &delta);
                let new_cost = graph.cost();
                let predicted = 0.5 * delta.dot(&(damping.component_mul(&delta) - &system.gradient));
                let rho = if predicted > 0.0 { (cost - new_cost) / predicted } else { -1.0 };
                if new_cost.is_finite() && rho > 0.0 {
                    lam *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
                    nu = 2.0;
                    let previous = cost;
                    cost = new_cost;
                    stats.final_cost = cost;
                    accepted = true;
                    lambda = Some(lam);
                    if step_converged(&delta, options) {
                        stats.termination = Termination::StepConverged;
                        return Ok(());
                    }
                    if cost_converged(previous, cost, options) {
                        stats.termination = Termination::CostConverged;
                        return Ok(());
                    }
                    break;
                }
                restore(graph, saved);
                stats.rejected_steps += 1;
                if step_converged(&delta, options) {
                    // a step this small changes nothing: x is a minimum to working precision,
                    // whether or not rounding let it lower the cost
                    stats.termination = Termination::StepConverged;
                    return Ok(());
                }
                lam *= nu;
                nu *= 2.0;
                if lam > MAX_LAMBDA {
                    break;
                }
            }
            if !accepted {
                // no step lowered the cost: we are at a (local) minimum to working precision
                stats.termination = Termination::NoDescent;
                return Ok(());
            }
        }
        stats.termination = Termination::MaxIterations;
        Ok(())
    }
}

impl Solver {
    /// Marginal covariances of the variables `ids` at the current estimate (see
    /// [`super::covariance`]), reusing this solver's symbolic analysis.
    pub fn marginal_covariances(
        &mut self,
        graph: &FactorGraph,
        ids: &[VarId],
    ) -> Result<Vec<nalgebra::DMatrix<f64>>, CovarianceRecoveryError> {
        marginal_covariances(&mut self.normal_equations, graph, ids)
    }
}

/// Solve once with fresh symbolic analysis (convenience for one-off problems).
pub fn optimize(graph: &mut FactorGraph, options: &SolverOptions) -> Result<SolveStats, SolveError> {
    Solver::new().solve(graph, options)
}

fn apply(graph: &mut FactorGraph, layout: &Layout, delta: &DVector<f64>) {
    for (&id, &off) in &layout.offsets {
        let var = graph.variable_mut(id);
        let k = var.domain.tangent_dim();
        let mut value = var.domain.plus(&var.value, &delta.as_slice()[off..off + k]);
        var.domain.renormalize(&mut value);
        var.value = value;
    }
}

fn snapshot(graph: &FactorGraph, layout: &Layout) -> Vec<(VarId, Vec<f64>)> {
    layout.offsets.keys().map(|&id| (id, graph.variable(id).value.clone())).collect()
}

fn restore(graph: &mut FactorGraph, saved: Vec<(VarId, Vec<f64>)>) {
    for (id, value) in saved {
        graph.variable_mut(id).value = value;
    }
}

fn step_converged(delta: &DVector<f64>, options: &SolverOptions) -> bool {
    delta.amax() < options.step_tolerance
}

fn cost_converged(previous: f64, cost: f64, options: &SolverOptions) -> bool {
    let decrease = previous - cost;
    decrease >= 0.0 && decrease <= options.function_tolerance * previous.max(f64::MIN_POSITIVE)
}
