//! How a problem is set up: the first pose, the window, the solver.

use crate::manifold::Domain;
use crate::solve::SolverOptions;

/// How a problem is set up.
#[derive(Clone, Debug)]
pub struct ProblemConfig {
    /// Timestamp of the first pose (s).
    pub t0: f64,
    /// The first pose `[x y z qw qx qy qz]`.
    pub x0: Vec<f64>,
    /// Whether the first pose is held fixed (it anchors the otherwise free gauge).
    pub x0_fixed: bool,
    /// Window length (s); `None` keeps everything (batch).
    pub fixed_lag_length: Option<f64>,
    /// Keep the last estimate of the poses that leave the window (memory grows with the log)
    /// or drop them (memory bounded by the window).
    pub keep_history: bool,
    /// Readings further than this ahead of the newest pose are rejected as a clock jump (s);
    /// `None`: the default, [`ProblemConfig::default_max_time_gap`].
    pub max_time_gap: Option<f64>,
    pub solver: SolverOptions,
}

impl ProblemConfig {
    /// A minute in batch; three window lengths (at least a minute) for a fixed-lag smoother: a
    /// gap that long means a clock jump, not a pause, and must not move the window.
    pub fn default_max_time_gap(fixed_lag_length: Option<f64>) -> f64 {
        fixed_lag_length.map_or(60.0, |lag| (3.0 * lag).max(60.0))
    }
}

impl Default for ProblemConfig {
    fn default() -> Self {
        Self {
            t0: 0.0,
            x0: Domain::SE3.identity(),
            x0_fixed: true,
            fixed_lag_length: None,
            keep_history: true,
            max_time_gap: None,
            solver: SolverOptions::default(),
        }
    }
}
