//! [`FusionProblem`]: the one façade over graph, sensors and solver.
//!
//! Every input is validated before anything changes, so a call that returns an error leaves
//! the problem exactly as it was (nothing added, nothing lost). Errors ([`Error`]) name the
//! sensor, parameter, field or timestamp at fault.
//!
//! Frames and units: world frame W (z up, e.g. ENU), robot frame O (x forward, y left, z up,
//! REP 103); poses `[x y z qw qx qy qz]`, metres and a unit quaternion (w, x, y, z) rotating O
//! into W; times in seconds; angles in radians.
//!
//! The façade's jobs, one module each: sensors (here), [`parameters`], [`readings`] (readings
//! and set-points), [`estimate`] (the estimate cycle and outlier consensus), [`query`]
//! (prediction, trajectories, covariances).

pub mod config;
pub mod diagnostics;
pub mod error;
pub mod estimate;
pub mod parameters;
pub mod query;
pub mod readings;

use std::collections::HashMap;

use crate::graph::{PoseGraph, SensorCounts, SensorId};
use crate::manifold::Domain;
use crate::sensors::{registry, SensorKindRef};
use crate::solve::optimizer::Solver;
use crate::solve::{RobustKernel, SolveStats, SolverMethod, SolverOptions};

pub use config::ProblemConfig;
pub use error::{Error, Result, CONSTRAINT_STD_RANGE};
pub use estimate::{ConsensusEvent, EstimateJob, MAX_CONSENSUS_EVENTS, MAX_ITERATIONS};

use error::positive;

/// Window lengths (s): below a millisecond every pose but the newest would be marginalized at
/// each estimate; above 1e9 s (30 years) the window is batch estimation, which `None` asks for.
pub const WINDOW_RANGE: (f64, f64) = (1e-3, 1e9);
/// The smallest maximum time gap (s): a master reading further ahead of the newest pose than
/// the gap is rejected, so a gap shorter than the master's period (1 ms at 1 kHz) rejects them all.
pub const MIN_TIME_GAP: f64 = 1e-3;

pub struct FusionProblem {
    /// Timestamp of the first pose (the window may have marginalized it since).
    t0: f64,
    graph: PoseGraph,
    solver: Solver,
    options: SolverOptions,
    last_stats: Option<SolveStats>,
    /// Sensor models defined at run time (e.g. in Python), by name, beside the built-in ones.
    custom_kinds: HashMap<String, SensorKindRef>,
    /// What consensus disabled and enabled, and when.
    consensus_events: Vec<ConsensusEvent>,
    /// How far back (s) a consensus check looks for suspects among the enabled edges.
    consensus_window: f64,
}

impl FusionProblem {
    pub fn new(config: ProblemConfig) -> Result<Self> {
        if !config.t0.is_finite() {
            return Err(Error::InvalidStartTime { t0: config.t0 });
        }
        if let Some(lag) = config.fixed_lag_length {
            if !(WINDOW_RANGE.0..=WINDOW_RANGE.1).contains(&lag) {
                return Err(Error::InvalidWindow { lag });
            }
        }
        let gap = match config.max_time_gap {
            Some(gap) if gap.is_nan() || gap < MIN_TIME_GAP => {
                return Err(Error::OutOfRange {
                    what: "max_time_gap (s)".into(),
                    expected: format!(
                        "at least {MIN_TIME_GAP:e} s, more than the master's reading period (inf: no limit)"
                    ),
                    value: gap,
                })
            }
            Some(gap) => gap,
            None => ProblemConfig::default_max_time_gap(config.fixed_lag_length),
        };
        let x0 =
            Domain::SE3.validate(&config.x0).map_err(|source| Error::InvalidValue { what: "x0".into(), source })?;
        let mut graph = PoseGraph::new(config.t0, x0, config.x0_fixed);
        graph.set_window(config.fixed_lag_length);
        graph.set_keep_history(config.keep_history);
        graph.set_max_time_gap(gap.is_finite().then_some(gap));
        Ok(Self {
            t0: config.t0,
            graph,
            solver: Solver::new(),
            options: config.solver,
            last_stats: None,
            custom_kinds: HashMap::new(),
            consensus_events: Vec::new(),
            consensus_window: 1.0,
        })
    }

    pub fn graph(&self) -> &PoseGraph {
        &self.graph
    }

    pub fn solver_options(&self) -> &SolverOptions {
        &self.options
    }

    pub fn solver_options_mut(&mut self) -> &mut SolverOptions {
        &mut self.options
    }

    pub fn set_solver_method(&mut self, method: SolverMethod) {
        self.options.method = method;
    }

    pub fn last_stats(&self) -> Option<&SolveStats> {
        self.last_stats.as_ref()
    }

    // --- sensors --------------------------------------------------------------------------

    /// Make a sensor model defined at run time (e.g. from Python) available under its spec's
    /// name, for [`Self::add_sensor`].
    pub fn register_sensor_kind(&mut self, kind: SensorKindRef) -> Result<()> {
        let name = kind.spec().name.to_string();
        if registry::find(&name).is_some() || self.custom_kinds.contains_key(&name) {
            return Err(Error::DuplicateSensorType { type_name: name });
        }
        self.custom_kinds.insert(name, kind);
        Ok(())
    }

    /// Names of the sensor types available: the built-in ones and those registered.
    pub fn sensor_type_names(&self) -> Vec<String> {
        let mut names: Vec<String> = registry::builtin().iter().map(|k| k.spec().name.to_string()).collect();
        let mut custom: Vec<String> = self.custom_kinds.keys().cloned().collect();
        custom.sort();
        names.extend(custom);
        names
    }

    fn find_kind(&self, sensor: &str, type_name: &str) -> Result<SensorKindRef> {
        registry::find(type_name).or_else(|| self.custom_kinds.get(type_name).cloned()).ok_or_else(|| {
            Error::UnknownSensorType {
                sensor: sensor.into(),
                type_name: type_name.into(),
                known: self.sensor_type_names(),
            }
        })
    }

    /// Add a sensor of the type named `type_name` (a built-in model or a registered one).
    pub fn add_sensor(&mut self, name: &str, type_name: &str, master: bool) -> Result<()> {
        let kind = self.find_kind(name, type_name)?;
        self.add_sensor_of_kind(name, kind, master)
    }

    /// Add a sensor of the model `kind`.
    pub fn add_sensor_of_kind(&mut self, name: &str, kind: SensorKindRef, master: bool) -> Result<()> {
        if self.graph.sensors().id(name).is_some() {
            return Err(Error::DuplicateSensor { sensor: name.into() });
        }
        let spec = kind.spec();
        if master {
            if !spec.kinematic {
                return Err(Error::NotKinematic { sensor: name.into(), sensor_type: spec.name.to_string() });
            }
            if let Some(m) = self.graph.sensors().master() {
                let existing = self.graph.sensors().get(m).name().to_string();
                return Err(Error::SecondMaster { sensor: name.into(), existing });
            }
        }
        // parameters added before their sensor must have the domain the sensor reads
        for p in spec.parameters.iter() {
            let full = p.name_for(name);
            if let Some(got) = self.graph.parameters().domain(&full, self.graph.factors()) {
                if got != p.domain {
                    return Err(Error::ParameterDomain { parameter: full, expected: p.domain, got });
                }
            }
        }
        for suffix in ["displacement", "misalignment"] {
            let p = format!("{name}_{suffix}");
            if self.graph.parameters().contains(&p) {
                return Err(Error::DuplicateParameter { parameter: p });
            }
        }
        self.graph.add_sensor(name, kind, master);
        Ok(())
    }

    pub(crate) fn sensor(&self, name: &str) -> Result<SensorId> {
        self.graph.sensors().id(name).ok_or_else(|| Error::UnknownSensor { sensor: name.into() })
    }

    /// Set the sensor's displacement `S` (its origin in the robot frame, m).
    pub fn set_sensor_displacement(&mut self, sensor: &str, value: &[f64], fixed: bool) -> Result<()> {
        let name = self.graph.sensors().get(self.sensor(sensor)?).displacement().to_string();
        self.set_parameter_value(&name, value, Some(fixed))
    }

    /// Set the sensor's misalignment `q_OS` (unit quaternion w x y z).
    pub fn set_sensor_misalignment(&mut self, sensor: &str, q: &[f64], fixed: bool) -> Result<()> {
        let name = self.graph.sensors().get(self.sensor(sensor)?).misalignment().to_string();
        self.set_parameter_value(&name, q, Some(fixed))
    }

    /// Make `sensor` use the displacement and misalignment of `from` (one physical sensor seen
    /// through several logical ones, e.g. a camera and the markers it detects).
    pub fn share_geometric_parameters(&mut self, sensor: &str, from: &str) -> Result<()> {
        let (to, src) = (self.sensor(sensor)?, self.sensor(from)?);
        // edges already attached hold the old placement variables; re-pointing the names
        // would silently split the sensor's geometry in two
        let c = self.graph.counts(to);
        if c.attached + c.waiting > 0 {
            return Err(Error::ShareAfterReadings { sensor: sensor.into() });
        }
        self.graph.share_placement(to, src);
        Ok(())
    }

    /// Standard deviations of the kinematic constraints a sensor's error adds (e.g. the
    /// no-slip, planar-motion constraints of `DIFF_DRIVE_KINEMATIC`).
    pub fn set_constraint_std(&mut self, sensor: &str, std: &[f64]) -> Result<()> {
        let id = self.sensor(sensor)?;
        let expected = self.graph.sensors().get(id).spec().constraint_std.len();
        let (lo, hi) = CONSTRAINT_STD_RANGE;
        if std.len() != expected || std.iter().any(|s| !(lo..=hi).contains(s)) {
            return Err(Error::InvalidConstraintStd { sensor: sensor.into(), expected, got: std.to_vec() });
        }
        self.graph.set_constraint_std(id, std.to_vec());
        Ok(())
    }

    /// Enable or disable a sensor at run time (its edges leave or re-enter the cost).
    pub fn set_sensor_enabled(&mut self, sensor: &str, enabled: bool) -> Result<()> {
        let id = self.sensor(sensor)?;
        self.graph.set_sensor_enabled(id, enabled);
        Ok(())
    }

    /// Give every edge of `sensor` — those attached and those to come — the robust kernel
    /// `kernel` (`None`: least squares again). Its scale is in standard deviations of the
    /// whitened residual (see [`crate::solve::robust`]); it takes effect at the next estimate.
    pub fn set_robust_kernel(&mut self, sensor: &str, kernel: Option<RobustKernel>) -> Result<()> {
        let id = self.sensor(sensor)?;
        self.graph.set_robust_kernel(id, kernel);
        Ok(())
    }

    pub fn robust_kernel(&self, sensor: &str) -> Result<Option<RobustKernel>> {
        Ok(self.graph.sensors().get(self.sensor(sensor)?).robust_kernel())
    }

    /// Gate new readings of `sensor`: reject those whose squared Mahalanobis distance at the
    /// current estimate exceeds `chi2` (e.g. 11.34, the 99 % quantile for 3 dimensions).
    pub fn set_gate(&mut self, sensor: &str, chi2: Option<f64>) -> Result<()> {
        let id = self.sensor(sensor)?;
        if let Some(g) = chi2 {
            positive(format!("the Mahalanobis gate of sensor '{sensor}' (a chi-square value)"), g)?;
        }
        self.graph.set_gate(id, chi2);
        Ok(())
    }

    /// Check `sensor`'s edges against the other sensors after each solve (see
    /// [`crate::consensus`]); `None` stops checking and enables the edges it had disabled.
    pub fn set_consensus(&mut self, sensor: &str, threshold: Option<f64>) -> Result<()> {
        let id = self.sensor(sensor)?;
        if let Some(t) = threshold {
            positive(format!("the consensus threshold of sensor '{sensor}' (a squared residual per dimension)"), t)?;
        }
        self.graph.set_consensus(id, threshold);
        Ok(())
    }

    /// Evaluate `sensor`'s order-0 readings at their own timestamps by interpolating between
    /// the bracketing poses (see [`crate::sensors::edge`]); adding a parameter `<sensor>_delay`
    /// (EUCLIDEAN_1D, s) turns it on too and estimates the latency.
    pub fn set_sensor_interpolation(&mut self, sensor: &str, interpolate: bool) -> Result<()> {
        let id = self.sensor(sensor)?;
        self.graph.set_interpolation(id, interpolate);
        Ok(())
    }

    pub fn counts(&self, sensor: &str) -> Result<&SensorCounts> {
        Ok(self.graph.counts(self.sensor(sensor)?))
    }

    pub fn sensor_names(&self) -> Vec<String> {
        self.graph.sensors().iter().map(|s| s.name().to_string()).collect()
    }
}
