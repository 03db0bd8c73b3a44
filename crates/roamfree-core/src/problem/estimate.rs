//! The estimate cycle: prepare the window, solve on a snapshot (so that readings keep coming
//! in while the solver runs, outside the problem's lock), write the solution back.
//!
//! ```text
//!   begin_estimate   (under the lock)  attach the waiting readings, marginalize what left the
//!                                      window, snapshot the variables and factors
//!   EstimateJob::run (no lock)         solve; then the consensus check of the sensors that have one
//!   finish_estimate  (under the lock)  write the estimates back (not over a value the user set
//!                                      meanwhile), re-anchor the poses that arrived during the
//!                                      solve, record what consensus decided
//! ```

use super::{Error, FusionProblem, Result};
use crate::consensus::{self, ConsensusChange, ConsensusEdge};
use crate::graph::SnapshotAnchor;
use crate::solve::optimizer::Solver;
use crate::solve::{FactorGraph, SolveError, SolveStats, SolverOptions, Termination};

/// A solve in progress on a snapshot of the graph (see [`FusionProblem::begin_estimate`]).
pub struct EstimateJob {
    graph: FactorGraph,
    solver: Solver,
    options: SolverOptions,
    consensus: Vec<ConsensusEdge>,
    anchor: SnapshotAnchor,
    changes: Vec<ConsensusChange>,
}

impl EstimateJob {
    /// The solve, then the consensus check of the sensors that have one.
    pub fn run(&mut self) -> Result<SolveStats> {
        let stats = self.solver.solve(&mut self.graph, &self.options)?;
        if self.consensus.is_empty() {
            return Ok(stats);
        }
        let (changes, last) =
            consensus::check(&mut self.graph, &mut self.solver, &self.options, &self.consensus, self.anchor.t)?;
        self.changes = changes;
        Ok(match last {
            Some(last) => SolveStats {
                iterations: stats.iterations + last.iterations,
                seconds: stats.seconds + last.seconds,
                initial_cost: stats.initial_cost,
                ..last
            },
            None => stats,
        })
    }
}

/// The most iterations one estimate may run: a cap on a typo's cost (each iteration is a
/// linearization and a sparse solve of the whole window).
pub const MAX_ITERATIONS: usize = 1_000_000;

/// How many consensus decisions the report keeps (memory stays bounded while streaming).
pub const MAX_CONSENSUS_EVENTS: usize = 100_000;

/// A consensus decision, for the report: the edge of `sensor`'s reading at `t` was disabled
/// (or enabled again) by the estimate at `estimate_time`.
#[derive(Clone, Debug, PartialEq)]
pub struct ConsensusEvent {
    pub sensor: String,
    pub t: f64,
    pub disabled: bool,
    pub estimate_time: f64,
}

impl FusionProblem {
    /// Run the solver for at most `iterations` iterations; returns the newest pose.
    pub fn estimate(&mut self, iterations: usize) -> Result<Vec<f64>> {
        let mut job = self.begin_estimate(iterations)?;
        let result = job.run();
        self.finish_estimate(job, result)
    }

    /// Prepare the window and freeze the graph for a solve that may run without the problem
    /// (e.g. outside its lock, while other threads keep adding readings): a snapshot of the graph
    /// (factors are shared, values copied) and the solver with its cached symbolic analysis.
    /// One estimate at a time: the caller finishes a job before beginning the next.
    pub fn begin_estimate(&mut self, iterations: usize) -> Result<EstimateJob> {
        if !(1..=MAX_ITERATIONS).contains(&iterations) {
            return Err(Error::InvalidIterations { iterations });
        }
        self.graph.prepare_estimate();
        let mut options = self.options.clone();
        options.max_iterations = iterations;
        let consensus = self
            .graph
            .consensus_factors()
            .into_iter()
            .map(|(factor, sensor, t, threshold)| ConsensusEdge {
                factor,
                sensor,
                t,
                threshold,
                window: self.consensus_window,
                disabled: self.graph.is_outlier(factor),
            })
            .collect();
        Ok(EstimateJob {
            graph: self.graph.factors().clone(),
            solver: self.solver.take(),
            options,
            consensus,
            anchor: self.graph.snapshot_anchor(),
            changes: Vec::new(),
        })
    }

    /// Publish a solve begun by [`Self::begin_estimate`]: the estimates of the variables that
    /// still exist are written back and the poses added meanwhile re-anchored on the solution
    /// (see [`crate::graph::PoseGraph::apply_solution`]); consensus decisions are recorded.
    pub fn finish_estimate(&mut self, job: EstimateJob, result: Result<SolveStats>) -> Result<Vec<f64>> {
        self.solver = job.solver;
        // a failed solve moved nothing: its poses have not converged either
        let converged = result.as_ref().is_ok_and(|s| s.termination != Termination::MaxIterations);
        self.graph.set_last_update_converged(converged);
        let stats = result.map_err(|error| match error {
            Error::Solve(SolveError::NotPositiveDefinite { variable: Some(id) }) => {
                Error::NotDetermined { what: self.graph.describe_variable(id) }
            }
            other => other,
        })?;
        self.graph.apply_solution(&job.graph, &job.anchor);
        for change in &job.changes {
            self.graph.set_outlier(change.factor, change.disabled);
            self.consensus_events.push(ConsensusEvent {
                sensor: self.graph.sensors().get(change.sensor).name().to_string(),
                t: change.t,
                disabled: change.disabled,
                estimate_time: job.anchor.t,
            });
        }
        // the report is bounded too: the latest MAX_CONSENSUS_EVENTS decisions
        let excess = self.consensus_events.len().saturating_sub(MAX_CONSENSUS_EVENTS);
        self.consensus_events.drain(..excess);
        self.last_stats = Some(stats);
        Ok(self.graph.newest_pose())
    }

    /// Hold back from marginalization the poses that read a parameter the readings do not
    /// determine yet (its standard deviation given the other variables above `std_threshold`),
    /// at most `max_poses` of them; `None`: marginalize every pose as it leaves the window
    /// ([`crate::graph::deferred`]).
    pub fn set_deferred_marginalization(&mut self, std_threshold: Option<f64>, max_poses: usize) -> Result<()> {
        if let Some(s) = std_threshold.filter(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(Error::OutOfRange {
                what: "deferred marginalization std_threshold".into(),
                expected: "a positive, finite standard deviation (None: never defer)".into(),
                value: s,
            });
        }
        self.graph.set_deferred_marginalization(std_threshold, max_poses);
        Ok(())
    }

    /// First-estimate Jacobians for the factors touching a marginal prior's variables
    /// ([`crate::solve::marginalize`]).
    pub fn set_first_estimate_jacobians(&mut self, on: bool) {
        self.graph.set_first_estimate_jacobians(on);
    }

    /// What consensus disabled and enabled, oldest first.
    pub fn consensus_events(&self) -> &[ConsensusEvent] {
        &self.consensus_events
    }
}
