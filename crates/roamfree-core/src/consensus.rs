//! Consensus between sensors (the paper's section 2.1, outlier rejection): find the edges of a
//! sensor that disagree with what the other sensors say, and take them out of the cost until
//! they agree again — the wheel-slip case, where the encoders report motion that the laser
//! odometry and the IMU do not see.
//!
//! For each sensor under consensus, after the regular solve:
//!
//! 1. its recent edges (readings within `window` seconds of the newest) and its edges currently
//!    disabled by consensus are taken out, and the problem is solved again: the estimate of the
//!    *others*;
//! 2. each of those edges is evaluated there: an edge whose squared whitened residual per
//!    dimension exceeds the sensor's threshold disagrees and stays out; the others come back;
//! 3. if anything is out, the problem is solved once more with the final set.
//!
//! Step 1 needs the other sensors to determine the motion over the recent span without this
//! one (e.g. laser odometry or an IMU at the master's rate, when the master is checked); where
//! they do not, Levenberg-Marquardt keeps the solve defined but the check is weak.

use std::collections::BTreeSet;

use crate::solve::optimizer::Solver;
use crate::solve::{FactorGraph, FactorId, SolveError, SolveStats, SolverOptions};

/// An edge under consensus.
#[derive(Clone, Debug)]
pub struct ConsensusEdge {
    pub factor: FactorId,
    pub sensor: usize,
    /// Reading time.
    pub t: f64,
    pub threshold: f64,
    pub window: f64,
    /// Currently out of the cost by consensus.
    pub disabled: bool,
}

/// One change of state, for the report.
#[derive(Clone, Debug, PartialEq)]
pub struct ConsensusChange {
    pub factor: FactorId,
    pub sensor: usize,
    pub t: f64,
    pub disabled: bool,
}

fn set_enabled(graph: &mut FactorGraph, factor: FactorId, enabled: bool) {
    if let Some(e) = graph.factors.get_mut(&factor) {
        e.enabled = enabled;
    }
}

fn residual_per_dim(graph: &FactorGraph, factor: FactorId) -> Option<f64> {
    let e = graph.factors.get(&factor)?;
    let r = e.factor.residual(&graph.variables_of(e.factor.as_ref()));
    Some(r.norm_squared() / r.len() as f64)
}

/// Steps 1-3 on `graph` (already solved once); returns the changes and the stats of the last
/// solve, if one was needed.
pub fn check(
    graph: &mut FactorGraph,
    solver: &mut Solver,
    options: &SolverOptions,
    edges: &[ConsensusEdge],
    newest: f64,
) -> Result<(Vec<ConsensusChange>, Option<SolveStats>), SolveError> {
    let sensors: BTreeSet<usize> = edges.iter().map(|e| e.sensor).collect();
    let mut changes = Vec::new();
    let mut last = None;
    for sensor in sensors {
        let suspects: Vec<&ConsensusEdge> =
            edges.iter().filter(|e| e.sensor == sensor && (e.disabled || e.t >= newest - e.window)).collect();
        if suspects.is_empty() {
            continue;
        }
        for e in &suspects {
            set_enabled(graph, e.factor, false);
        }
        let saved: Vec<(usize, Vec<f64>)> = graph.variables.iter().map(|(k, v)| (*k, v.value.clone())).collect();
        solver.solve(graph, options)?;
        let mut out = Vec::new();
        for e in &suspects {
            let disagrees = residual_per_dim(graph, e.factor).is_some_and(|r| r > e.threshold);
            if disagrees {
                out.push(e.factor);
            }
            if disagrees != e.disabled {
                changes.push(ConsensusChange { factor: e.factor, sensor, t: e.t, disabled: disagrees });
            }
        }
        for e in &suspects {
            set_enabled(graph, e.factor, !out.contains(&e.factor));
        }
        if out.is_empty() {
            // everyone agrees: back to the regular solution, as if nothing had been checked
            for (k, v) in saved {
                if let Some(var) = graph.variables.get_mut(&k) {
                    var.value = v;
                }
            }
        } else {
            last = Some(solver.solve(graph, options)?);
        }
    }
    Ok((changes, last))
}
