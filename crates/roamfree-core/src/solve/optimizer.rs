//! Gauss-Newton, Levenberg-Marquardt and preconditioned conjugate gradients over a
//! [`FactorGraph`].
//!
//! **Gauss-Newton** solves `JᵀJ δ = −Jᵀr` and takes the step if it does not raise the cost
//! (rounding aside: a rise below `1e-12 F` is noise, not divergence). A step that raises it is
//! rejected and replaced by a damped one, `(JᵀJ + λD) δ = −Jᵀr` with λ from 1e-3 growing ×10
//! (Marquardt's `D` as below) until the cost goes down; [`SolveStats::damped_steps`] counts
//! them. If no damped step lowers the cost the solve ends with [`Termination::NoDescent`].
//!
//! **PCG** is Gauss-Newton whose linear systems are solved by conjugate gradients with the
//! block-Jacobi preconditioner ([`super::pcg`]), from δ₀ = 0, to the relative residual
//! `options.pcg.relative_tolerance`; CG iterations are counted in [`SolveStats::cg_iterations`].
//! CG on `JᵀJ δ = −Jᵀr` converges even when `JᵀJ` is singular (the right-hand side lies in its
//! range), so it cannot see an undetermined direction: unless `options.pcg.check_definiteness`
//! is off, the first linearization of each solve is factorized once by sparse Cholesky, and a
//! singular `JᵀJ` is the same [`SolveError::NotPositiveDefinite`] as for Gauss-Newton.
//! Block-Jacobi leaves the conditioning of long pose chains alone: there a step takes on the
//! order of n CG iterations (bench/RESULTS.md), so it pays where fill-in is the problem.
//!
//! **Levenberg-Marquardt** is in [`super::levenberg_marquardt`], Powell's **dogleg** in
//! [`super::dogleg`]; **incremental** Gauss-Newton,
//! which keeps each factor's linearization until its variables move past a threshold, in
//! [`super::relinearization`].
//!
//! **Stop rules** ([`super::stopping`]), each with the option that sets it and its default:
//!
//! | rule | option | default | reference |
//! |---|---|---|---|
//! | relative decrease `(F_prev − F)/F_prev ≤ tol` | `function_tolerance` | 1e-5 | GTSAM 1e-5, Ceres 1e-6 |
//! | absolute decrease `F_prev − F ≤ tol` | `absolute_function_tolerance` | 1e-6 | GTSAM 1e-5 |
//! | gradient `‖Jᵀr‖∞ ≤ tol` | `gradient_tolerance` | 1e-10 | Ceres 1e-10 |
//! | step `‖δ‖ ≤ tol (‖x‖ + tol)` | `step_tolerance` | 1e-8 | Ceres 1e-8 |
//! | iteration budget | `max_iterations` | 20 | the online budget `estimate(iterations=k)` |
//!
//! The relative tolerance is GTSAM's: Gauss-Newton converges quadratically near a minimum, so
//! once a step lowers the cost by less than 1e-5 of it, what is left to gain is far smaller
//! still; Ceres' 1e-6 costs one more linearization on some pose graphs (M3500: 6 iterations
//! instead of 5, at the same cost to 7 digits) and no estimate of the calibration benchmarks
//! moves between the two (bench/RESULTS.md "Solver round 3"). The absolute tolerance stays below GTSAM's
//! 1e-5, which on a well-fitted problem of small cost (a few exact readings) would be most of
//! the cost.
//!
//! [`SolveStats::termination`] names the rule that stopped the solve. An iteration is one
//! linearization followed by a step (taken or not), as in GTSAM.
//!
//! **Safety.** The solve works on a copy of the values and writes it back only on success: a
//! solve that fails — a singular system, a non-finite cost, or a final cost above the initial
//! one ([`SolveError::CostIncreased`], which the step rules above should make impossible; not
//! for the incremental method, whose one-solve updates report the costs of its model) —
//! leaves the variables where they were.

use std::time::Instant;

use nalgebra::DVector;
use thiserror::Error;

use super::covariance::{marginal_covariances, CovarianceRecoveryError};
use super::graph::{FactorEntry, FactorGraph, VarId, Variable};
use super::normal_equations::{Layout, LinearSystem, NormalEquations, NotPositiveDefinite};
use super::pcg::{self, PcgOptions};
use super::relinearization::{incremental_gauss_newton, LinearizationCache, DEFAULT_RELINEARIZATION_THRESHOLD};
use super::stopping::{decrease_converged, free_norm, gradient_converged, step_converged};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolverMethod {
    GaussNewton,
    LevenbergMarquardt,
    /// Powell's dogleg trust region: one factorization per linearization ([`super::dogleg`]).
    Dogleg,
    /// Gauss-Newton steps solved by block-Jacobi preconditioned conjugate gradients.
    Pcg,
    /// Gauss-Newton that relinearizes only the factors whose variables moved past
    /// `relinearization_threshold` ([`super::relinearization`]).
    Incremental,
}

#[derive(Clone, Debug)]
pub struct SolverOptions {
    pub method: SolverMethod,
    /// Cap on iterations (linearizations).
    pub max_iterations: usize,
    /// Stop when `(F_prev − F) / F_prev ≤` this after an accepted step.
    pub function_tolerance: f64,
    /// Stop when `F_prev − F ≤` this after an accepted step.
    pub absolute_function_tolerance: f64,
    /// Stop when `max_i |(Jᵀr)_i| ≤` this at a linearization point.
    pub gradient_tolerance: f64,
    /// Stop when `‖δ‖ ≤ step_tolerance · (‖x‖ + step_tolerance)`.
    pub step_tolerance: f64,
    /// Initial λ of Levenberg-Marquardt, relative to the curvature (Marquardt's scaling).
    pub initial_lambda: f64,
    /// Stop rule and preconditioner of the CG solves of [`SolverMethod::Pcg`].
    pub pcg: PcgOptions,
    /// [`SolverMethod::Incremental`]: a variable is relinearized when `‖x ⊟ θ̄‖∞` exceeds this.
    pub relinearization_threshold: f64,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            method: SolverMethod::GaussNewton,
            max_iterations: 20,
            function_tolerance: 1e-5,
            absolute_function_tolerance: 1e-6,
            gradient_tolerance: 1e-10,
            step_tolerance: 1e-8,
            initial_lambda: 1e-8,
            pcg: PcgOptions::default(),
            relinearization_threshold: DEFAULT_RELINEARIZATION_THRESHOLD,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// The iteration budget was used up.
    MaxIterations,
    /// The relative cost decrease fell below `function_tolerance`.
    CostConverged,
    /// The absolute cost decrease fell below `absolute_function_tolerance`.
    AbsoluteCostConverged,
    /// The gradient fell below `gradient_tolerance`.
    GradientConverged,
    /// The step fell below `step_tolerance`.
    StepConverged,
    /// Nothing to estimate: every variable is fixed (or no factor is enabled).
    NothingToSolve,
    /// No step lowered the cost (λ grew past its limit): a minimum to working precision.
    NoDescent,
    /// [`SolverMethod::Incremental`]: every estimate is within the relinearization threshold of
    /// its linearization point.
    LinearizationConverged,
}

/// Where the time of a solve went (seconds, summed over its iterations).
#[derive(Clone, Debug, Default)]
pub struct SolveTimings {
    /// Layout, structure check (and rebuild), copy of the values.
    pub setup: f64,
    /// Pass 1 of the assembly: the factors' residuals, Jacobians and local `JᵀJ`, `Jᵀr`.
    pub linearize: f64,
    /// Pass 2: scattering them into the sparse system.
    pub assembly: f64,
    /// Linear solves: numeric Cholesky and triangular solves, or CG.
    pub factorize: f64,
    /// Cost evaluations at candidate steps.
    pub cost: f64,
}

/// What one call of the solver did.
#[derive(Clone, Debug)]
pub struct SolveStats {
    pub method: SolverMethod,
    pub iterations: usize,
    pub rejected_steps: usize,
    /// Gauss-Newton steps replaced by damped ones because the full step raised the cost.
    pub damped_steps: usize,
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
    /// Factors linearized ([`SolverMethod::Incremental`]: the others were reused; 0 for the
    /// other methods, which linearize every factor at every iteration).
    pub relinearized_factors: usize,
    pub timings: SolveTimings,
}

#[derive(Debug, Error, PartialEq)]
pub enum SolveError {
    #[error(
        "the normal equations are not positive definite: {} is not determined by the readings (fix it, add a \
         prior, or use Levenberg-Marquardt)",
        variable.map_or_else(|| "some free variable".to_string(), |id| format!("variable {id}"))
    )]
    NotPositiveDefinite {
        /// The variable where the Cholesky factorization broke down, when it did.
        variable: Option<VarId>,
    },
    #[error("the cost became non-finite; check the readings and the initial guesses")]
    NonFiniteCost,
    #[error("the solve ended at a higher cost ({final_cost}) than it began ({initial}); the values were kept")]
    CostIncreased { initial: f64, final_cost: f64 },
}

/// A rise of the cost below this fraction is rounding, not a worse point.
pub(super) const ROUNDING_SLACK: f64 = 1e-12;
/// Damped re-solves per iteration before giving up.
pub const MAX_RETRIES: usize = 10;
/// Smallest entry of Marquardt's scaling `D`, relative to the largest.
const MIN_SCALING: f64 = 1e-9;
/// λ of Gauss-Newton's first damped re-solve, and its growth per retry.
const FALLBACK_LAMBDA: f64 = 1e-3;
const FALLBACK_GROWTH: f64 = 10.0;

/// Marquardt's scaling `D = diag(JᵀJ)`, clamped away from 0 so that unobserved directions are
/// damped too.
pub(super) fn marquardt_scaling(system: &LinearSystem) -> DVector<f64> {
    let max_diag = system.diagonal.max().max(f64::MIN_POSITIVE);
    system.diagonal.map(|d| d.max(MIN_SCALING * max_diag))
}

/// What the iterations work on: the factors, the structure's dense copy of the values.
pub(super) struct Run<'a> {
    pub normal_equations: &'a mut NormalEquations,
    pub factors: Vec<&'a FactorEntry>,
    pub state: Vec<Variable>,
    /// First estimates of the variables of `state` (empty if none has one).
    pub first: Vec<Option<Vec<f64>>>,
    pub blocks: Vec<(usize, usize)>,
    pub options: &'a SolverOptions,
    pub stats: &'a mut SolveStats,
}

impl Run<'_> {
    pub fn linearize(&mut self) -> LinearSystem {
        let system = self.normal_equations.linearize(&self.factors, &self.state, &self.first);
        self.stats.timings.linearize += system.linearize_seconds;
        self.stats.timings.assembly += system.assembly_seconds;
        system
    }

    /// The error for a failed factorization, naming the variable at fault.
    pub fn not_positive_definite(&self, error: NotPositiveDefinite) -> SolveError {
        SolveError::NotPositiveDefinite { variable: error.column.and_then(|c| self.normal_equations.variable_at(c)) }
    }

    /// Solve `(JᵀJ + diag(damping)) δ = −Jᵀr`, by CG for [`SolverMethod::Pcg`].
    pub fn solve(
        &mut self,
        system: &LinearSystem,
        damping: &DVector<f64>,
    ) -> Result<DVector<f64>, NotPositiveDefinite> {
        let start = Instant::now();
        let result = if self.options.method == SolverMethod::Pcg {
            let lower = self.normal_equations.lower_triangle(system, damping);
            pcg::solve(lower.as_ref(), &(-&system.gradient), &self.blocks, &self.options.pcg).map(|solution| {
                self.stats.cg_iterations += solution.iterations;
                solution.delta
            })
        } else {
            self.normal_equations.solve(system, damping)
        };
        self.stats.timings.factorize += start.elapsed().as_secs_f64();
        result
    }

    /// `x ⊞ δ` and the cost there.
    pub fn candidate(&mut self, delta: &DVector<f64>) -> (Vec<Variable>, f64) {
        let start = Instant::now();
        let mut moved = self.state.clone();
        self.normal_equations.apply(&mut moved, delta);
        let cost = self.normal_equations.cost(&self.factors, &moved);
        self.stats.timings.cost += start.elapsed().as_secs_f64();
        (moved, cost)
    }

    /// Take an accepted step to `moved`, of cost `new_cost` (`cost` becomes it), and the stop
    /// rule it satisfies, if any: the step rule on δ, else the decrease rules.
    pub fn accept(
        &mut self,
        moved: Vec<Variable>,
        cost: &mut f64,
        new_cost: f64,
        delta: &DVector<f64>,
        x_norm: f64,
    ) -> Option<Termination> {
        self.state = moved;
        let previous = std::mem::replace(cost, new_cost);
        self.stats.final_cost = new_cost;
        if step_converged(delta, x_norm, self.options) {
            Some(Termination::StepConverged)
        } else {
            decrease_converged(previous, new_cost, self.options)
        }
    }

    pub fn x_norm(&self) -> f64 {
        free_norm(&self.state, &self.normal_equations.structure().variable_offsets)
    }
}

/// A solver that keeps its structure and symbolic factorization between calls, and the
/// linearizations of [`SolverMethod::Incremental`].
#[derive(Default)]
pub struct Solver {
    normal_equations: NormalEquations,
    linearizations: LinearizationCache,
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
            damped_steps: 0,
            initial_cost: 0.0,
            final_cost: 0.0,
            seconds: 0.0,
            termination: Termination::MaxIterations,
            factors: graph.factors.values().filter(|e| e.enabled).count(),
            free_variables: layout.offsets.len(),
            tangent_dim: layout.dim,
            symbolic_factorizations: 0,
            cg_iterations: 0,
            relinearized_factors: 0,
            timings: SolveTimings::default(),
        };
        if layout.dim == 0 || stats.factors == 0 {
            let cost = graph.cost();
            if !cost.is_finite() {
                return Err(SolveError::NonFiniteCost);
            }
            (stats.initial_cost, stats.final_cost) = (cost, cost);
            stats.termination = Termination::NothingToSolve;
            stats.seconds = start.elapsed().as_secs_f64();
            return Ok(stats);
        }
        let factors = self.normal_equations.prepare(graph, &layout);
        let state = self.normal_equations.state(graph);
        let first = self.normal_equations.first_estimates(graph);
        let mut run = Run {
            normal_equations: &mut self.normal_equations,
            factors,
            state,
            first,
            blocks: layout.blocks(),
            options,
            stats: &mut stats,
        };
        let incremental = options.method == SolverMethod::Incremental;
        // the incremental method evaluates no nonlinear cost: it reports its model's
        let cost = if incremental { 0.0 } else { run.normal_equations.cost(&run.factors, &run.state) };
        run.stats.timings.setup = start.elapsed().as_secs_f64();
        if !cost.is_finite() {
            return Err(SolveError::NonFiniteCost);
        }
        (run.stats.initial_cost, run.stats.final_cost) = (cost, cost);
        let result = match options.method {
            SolverMethod::GaussNewton | SolverMethod::Pcg => gauss_newton(&mut run),
            SolverMethod::LevenbergMarquardt => super::levenberg_marquardt::levenberg_marquardt(&mut run),
            SolverMethod::Dogleg => super::dogleg::dogleg(&mut run),
            SolverMethod::Incremental => incremental_gauss_newton(&mut run, &mut self.linearizations),
        };
        let state = std::mem::take(&mut run.state);
        drop(run);
        stats.symbolic_factorizations = self.normal_equations.symbolic_factorizations - symbolic_before;
        stats.seconds = start.elapsed().as_secs_f64();
        result?;
        if !stats.final_cost.is_finite() {
            return Err(SolveError::NonFiniteCost);
        }
        if !incremental && stats.final_cost > stats.initial_cost * (1.0 + 1e-9) {
            return Err(SolveError::CostIncreased { initial: stats.initial_cost, final_cost: stats.final_cost });
        }
        self.normal_equations.write_back(&state, graph);
        Ok(stats)
    }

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

fn gauss_newton(run: &mut Run<'_>) -> Result<(), SolveError> {
    let options = run.options;
    let mut cost = run.stats.initial_cost;
    let dim = run.blocks.iter().map(|(_, k)| k).sum();
    let zero = DVector::zeros(dim);
    for iteration in 0..options.max_iterations {
        let system = run.linearize();
        if iteration == 0 && options.method == SolverMethod::Pcg && options.pcg.check_definiteness {
            // CG cannot see a singular JᵀJ (see the module docs): ask the Cholesky once
            let start = Instant::now();
            run.normal_equations.factorize(&system, &zero).map_err(|e| run.not_positive_definite(e))?;
            run.stats.timings.factorize += start.elapsed().as_secs_f64();
        }
        // solved before the gradient test, so that an undetermined variable is an error even
        // where the gradient happens to vanish
        let delta = run.solve(&system, &zero).map_err(|e| run.not_positive_definite(e))?;
        if gradient_converged(&system.gradient, options) {
            run.stats.termination = Termination::GradientConverged;
            return Ok(());
        }
        run.stats.iterations += 1;
        let x_norm = run.x_norm();
        let (moved, new_cost) = run.candidate(&delta);
        let step = if new_cost.is_finite() && new_cost <= cost + ROUNDING_SLACK * cost.abs() {
            Some((moved, new_cost, delta))
        } else {
            run.stats.rejected_steps += 1;
            if step_converged(&delta, x_norm, options) {
                // a step this small changes nothing: x is a minimum to working precision
                run.stats.termination = Termination::StepConverged;
                return Ok(());
            }
            damped_retries(run, &system, cost, |run, delta| run.candidate(delta))
        };
        let Some((moved, new_cost, delta)) = step else {
            run.stats.termination = Termination::NoDescent;
            return Ok(());
        };
        run.state = moved;
        let previous = std::mem::replace(&mut cost, new_cost);
        run.stats.final_cost = cost;
        if step_converged(&delta, x_norm, options) {
            run.stats.termination = Termination::StepConverged;
            return Ok(());
        }
        if let Some(rule) = decrease_converged(previous, cost, options) {
            run.stats.termination = rule;
            return Ok(());
        }
    }
    run.stats.termination = Termination::MaxIterations;
    Ok(())
}

/// A step taken: the moved values, their cost, and δ.
pub(super) type Step = (Vec<Variable>, f64, DVector<f64>);

/// Gauss-Newton's answer to a full step that raised the cost: damped steps of growing λ,
/// `(JᵀJ + λD) δ = −g` with g `system`'s gradient, until one lowers it (`None` if none does).
/// `candidate` maps δ to the values it moves to and their cost.
pub(super) fn damped_retries(
    run: &mut Run<'_>,
    system: &LinearSystem,
    cost: f64,
    mut candidate: impl FnMut(&mut Run<'_>, &DVector<f64>) -> (Vec<Variable>, f64),
) -> Option<Step> {
    let scaling = marquardt_scaling(system);
    let mut lambda = FALLBACK_LAMBDA;
    for _ in 0..MAX_RETRIES {
        let damping = &scaling * lambda;
        lambda *= FALLBACK_GROWTH;
        let Ok(delta) = run.solve(system, &damping) else { continue };
        let (moved, new_cost) = candidate(run, &delta);
        if new_cost.is_finite() && new_cost < cost {
            run.stats.damped_steps += 1;
            return Some((moved, new_cost, delta));
        }
        run.stats.rejected_steps += 1;
    }
    None
}
