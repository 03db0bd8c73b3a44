//! Diagnostics for tuning the solver on pose graphs, measured from outside the solver layer
//! (through its public `Solver::solve` and the factors only, so that they survive a rewrite of
//! its internals).
//!
//! * [`trace`]: the cost and step after each iteration. The solver reports only its final
//!   state, so iteration k is obtained by solving again from the start with a budget of k
//!   iterations (the solver is deterministic, so the k-th run's path is the prefix of the
//!   longest one). That costs O(n²) iterations for n: a tool for one file, not a benchmark.
//!   The damping λ is not visible this way.
//! * [`time_parts`]: wall time of one linearization of every factor (the factors alone,
//!   in parallel as the solver does), one cost evaluation, and one complete warm iteration of
//!   Gauss-Newton (symbolic analysis cached), whose remainder is assembly, factorization and
//!   back-substitution.

use std::time::Instant;

use rayon::prelude::*;

use crate::solve::{SolveError, SolverMethod, SolverOptions, Termination};

use super::problem::PoseGraph;

/// The state after one more iteration.
#[derive(Clone, Debug)]
pub struct TraceRow {
    pub iteration: usize,
    pub cost: f64,
    /// Largest tangent component of the step from the previous iterate (the solver's
    /// `step_tolerance` measures this).
    pub step_max: f64,
    /// Euclidean norm of the stacked tangent step.
    pub step_norm: f64,
    /// Rejected (undone) trial steps, cumulated since the start.
    pub rejected_steps: usize,
    pub termination: Termination,
}

/// Replay `options` from the current poses with budgets 1, 2, … until the solver stops by
/// another rule than the budget or `options.max_iterations` is reached; the poses are left at
/// the start.
pub fn trace(problem: &mut PoseGraph, options: &SolverOptions) -> Result<Vec<TraceRow>, SolveError> {
    let start = problem.current_values();
    let mut previous = start.clone();
    let mut rows = Vec::new();
    for budget in 1..=options.max_iterations {
        problem.set_values(&start);
        let stats = problem.optimize(&SolverOptions { max_iterations: budget, ..options.clone() })?;
        let now = problem.current_values();
        let domain = problem.kind().domain();
        let step: Vec<f64> = now.iter().zip(&previous).flat_map(|(y, x)| domain.minus(y, x)).collect();
        rows.push(TraceRow {
            iteration: stats.iterations,
            cost: stats.final_cost,
            step_max: step.iter().fold(0.0, |m, v| m.max(v.abs())),
            step_norm: step.iter().map(|v| v * v).sum::<f64>().sqrt(),
            rejected_steps: stats.rejected_steps,
            termination: stats.termination,
        });
        previous = now;
        if stats.termination != Termination::MaxIterations || stats.iterations < budget {
            break;
        }
    }
    problem.set_values(&start);
    Ok(rows)
}

/// Seconds spent in the parts of an iteration (medians over `repeats`).
#[derive(Clone, Debug)]
pub struct IterationTimes {
    /// Every factor's residual and Jacobians, in parallel.
    pub linearize: f64,
    /// `F(x)`, which Levenberg-Marquardt evaluates once per trial step.
    pub cost: f64,
    /// One warm Gauss-Newton iteration of the solver (linearize, assemble, factorize, solve,
    /// update, cost).
    pub iteration: f64,
}

pub fn time_parts(problem: &mut PoseGraph, repeats: usize) -> Result<IterationTimes, SolveError> {
    let repeats = repeats.max(1);
    let start = problem.current_values();
    let graph = problem.factor_graph();
    let entries: Vec<_> = graph.factors.values().filter(|e| e.enabled).collect();
    let linearize = median(repeats, || {
        let n: usize =
            entries.par_iter().map(|e| e.factor.linearize(&graph.variables_of(e.factor.as_ref())).residual.len()).sum();
        std::hint::black_box(n);
    });
    let cost = median(repeats, || {
        std::hint::black_box(graph.cost());
    });
    let options = SolverOptions { method: SolverMethod::GaussNewton, max_iterations: 1, ..SolverOptions::default() };
    problem.optimize(&options)?; // symbolic analysis, cached from here on
    let mut failure = None;
    let iteration = median(repeats, || {
        problem.set_values(&start);
        if let Err(e) = problem.optimize(&options) {
            failure = Some(e);
        }
    });
    problem.set_values(&start);
    match failure {
        Some(e) => Err(e),
        None => Ok(IterationTimes { linearize, cost, iteration }),
    }
}

fn median(repeats: usize, mut run: impl FnMut()) -> f64 {
    let mut times: Vec<f64> = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            run();
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}
