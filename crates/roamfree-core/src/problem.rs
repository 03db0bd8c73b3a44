//! [`FusionProblem`]: the one façade over graph, sensors and solver.
//!
//! Every input is validated before anything changes, so a call that returns an error leaves
//! the problem exactly as it was (nothing added, nothing lost). Errors name the sensor,
//! parameter, field or timestamp at fault.
//!
//! Frames and units: world frame W (z up, e.g. ENU), robot frame O (x forward, y left, z up,
//! REP 103); poses `[x y z qw qx qy qz]`, metres and a unit quaternion (w, x, y, z) rotating O
//! into W; times in seconds; angles in radians.

use nalgebra::DMatrix;
use thiserror::Error;

use std::collections::BTreeSet;

use crate::consensus::{self, ConsensusChange, ConsensusEdge};
use crate::graph::{Outcome, PoseGraph, Reading, SensorCounts};
use crate::manifold::{Domain, DomainError};
use crate::params::{ProcessModel, TimeDependency, TimeVaryingParameter};
use crate::sensors::SensorType;
use crate::solve::optimizer::Solver;
use crate::solve::{
    CovarianceError, CovarianceRecoveryError, FactorId, RobustKernel, SolveError, SolveStats, SolverMethod,
    SolverOptions, VarId, Variable, Whitener,
};

#[derive(Debug, Error, PartialEq)]
pub enum Error {
    #[error("unknown sensor '{0}'")]
    UnknownSensor(String),
    #[error("a sensor named '{0}' already exists")]
    DuplicateSensor(String),
    #[error("unknown parameter '{0}'")]
    UnknownParameter(String),
    #[error("a parameter named '{0}' already exists")]
    DuplicateParameter(String),
    #[error("{what}: {source}")]
    InvalidValue { what: String, source: DomainError },
    #[error("sensor '{sensor}' cannot be the master: '{existing}' already is (one sensor creates the pose nodes)")]
    SecondMaster { sensor: String, existing: String },
    #[error("sensor '{sensor}' of type {sensor_type} cannot be the master: it does not predict motion")]
    NotKinematic { sensor: String, sensor_type: &'static str },
    #[error("sensor '{sensor}' at t={t}: z must have {} values ({sensor_type}), got {got}", one_of(.expected))]
    WrongMeasurementSize { sensor: String, sensor_type: &'static str, t: f64, expected: Vec<usize>, got: usize },
    #[error("sensor '{sensor}' at t={t}: z[{index}] is not finite ({value})")]
    NonFiniteMeasurement { sensor: String, t: f64, index: usize, value: f64 },
    #[error("sensor '{sensor}' at t={t}: the quaternion z[{at}..{}] (w, x, y, z): {source}", .at + 4)]
    InvalidQuaternionReading { sensor: String, t: f64, at: usize, source: DomainError },
    #[error("sensor '{sensor}': timestamp {t} is not finite")]
    NonFiniteTime { sensor: String, t: f64 },
    #[error("sensor '{sensor}': timestamp {t} is before t0 = {t0}")]
    TimeBeforeStart { sensor: String, t: f64, t0: f64 },
    #[error("sensor '{sensor}' at t={t}: {source}")]
    Covariance { sensor: String, t: f64, source: CovarianceError },
    #[error("sensor '{sensor}' needs parameter '{parameter}' (add it with add_parameter before its readings)")]
    MissingParameter { sensor: String, parameter: String },
    #[error("parameter '{parameter}' has domain {expected:?}, not {got:?}")]
    ParameterDomain { parameter: String, expected: Domain, got: Domain },
    #[error("{0}")]
    Solve(#[from] SolveError),
    #[error("{0}")]
    Unsupported(String),
    #[error("fixed_lag_length must be a positive number of seconds or None, got {lag}")]
    InvalidWindow { lag: f64 },
    #[error("sensor '{sensor}' already has readings: share geometric parameters before adding its readings")]
    ShareAfterReadings { sensor: String },
    #[error("parameter '{parameter}' is already read by edges: share it before adding those readings")]
    ShareInUse { parameter: String },
    #[error("parameter '{parameter}' varies with time: give the time t")]
    NeedsTime { parameter: String },
    #[error("parameter '{parameter}': {what}")]
    InvalidTimeDependency { parameter: String, what: String },
    #[error("prior on {what}: {source}")]
    PriorCovariance { what: String, source: CovarianceError },
    #[error("sensor '{sensor}' of type {sensor_type} takes no set-points: only kinematic sensors predict motion")]
    ControlNotKinematic { sensor: String, sensor_type: &'static str },
    #[error("sensor '{sensor}' at t={t}: set-point u must have {} values ({sensor_type}), got {got}", one_of(.expected))]
    WrongControlSize { sensor: String, sensor_type: &'static str, t: f64, expected: Vec<usize>, got: usize },
    #[error("sensor '{sensor}' at t={t}: set-point u[{index}] is not finite ({value})")]
    NonFiniteControl { sensor: String, t: f64, index: usize, value: f64 },
    #[error("predict: t={0} is not finite")]
    NonFinitePredictTime(f64),
    #[error("predict: no master sensor (add a kinematic sensor with master=true)")]
    NoMaster,
    #[error("predict: t={t} is before the oldest pose in the window, at {newest} (use the trajectory for the past)")]
    PredictBeforeNewest { t: f64, newest: f64 },
    #[error("predict: master '{sensor}' has neither a set-point in force at t={from} nor a reading to move with")]
    NothingToPredictWith { sensor: String, from: f64 },
    #[error("covariance of {what}: {reason}")]
    CovarianceUnavailable { what: String, reason: String },
}

pub type Result<T> = std::result::Result<T, Error>;

/// "3", "2 or 3".
fn one_of(sizes: &[usize]) -> String {
    sizes.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(" or ")
}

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
    pub solver: SolverOptions,
}

impl Default for ProblemConfig {
    fn default() -> Self {
        Self {
            t0: 0.0,
            x0: Domain::SE3.identity(),
            x0_fixed: true,
            fixed_lag_length: None,
            keep_history: true,
            solver: SolverOptions::default(),
        }
    }
}

/// A solve in progress on a snapshot of the graph (see [`FusionProblem::begin_estimate`]).
pub struct EstimateJob {
    graph: crate::solve::FactorGraph,
    solver: Solver,
    options: SolverOptions,
    consensus: Vec<ConsensusEdge>,
    newest: f64,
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
            consensus::check(&mut self.graph, &mut self.solver, &self.options, &self.consensus, self.newest)?;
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

pub struct FusionProblem {
    /// Timestamp of the first pose (the window may have marginalized it since).
    t0: f64,
    /// Edges disabled by consensus, and the record of its decisions.
    consensus_disabled: BTreeSet<usize>,
    consensus_events: Vec<ConsensusEvent>,
    /// How far back (s) a consensus check looks for suspects among the enabled edges.
    consensus_window: f64,
    graph: PoseGraph,
    solver: Solver,
    options: SolverOptions,
    last_stats: Option<SolveStats>,
}

impl FusionProblem {
    pub fn new(config: ProblemConfig) -> Result<Self> {
        if !config.t0.is_finite() {
            return Err(Error::NonFiniteTime { sensor: "t0".into(), t: config.t0 });
        }
        if let Some(lag) = config.fixed_lag_length {
            if !(lag.is_finite() && lag > 0.0) {
                return Err(Error::InvalidWindow { lag });
            }
        }
        let x0 =
            Domain::SE3.validate(&config.x0).map_err(|source| Error::InvalidValue { what: "x0".into(), source })?;
        let mut graph = PoseGraph::new(config.t0, x0, config.x0_fixed);
        graph.set_window(config.fixed_lag_length);
        graph.set_keep_history(config.keep_history);
        Ok(Self {
            t0: config.t0,
            consensus_disabled: BTreeSet::new(),
            consensus_events: Vec::new(),
            consensus_window: 1.0,
            graph,
            solver: Solver::new(),
            options: config.solver,
            last_stats: None,
        })
    }

    pub fn graph(&self) -> &PoseGraph {
        &self.graph
    }

    pub fn solver_options_mut(&mut self) -> &mut SolverOptions {
        &mut self.options
    }

    pub fn set_solver_method(&mut self, method: SolverMethod) {
        self.options.method = method;
    }

    // --- sensors --------------------------------------------------------------------------

    pub fn add_sensor(&mut self, name: &str, sensor_type: SensorType, master: bool) -> Result<()> {
        if self.graph.sensor_id(name).is_some() {
            return Err(Error::DuplicateSensor(name.into()));
        }
        if master {
            if !sensor_type.is_kinematic() {
                return Err(Error::NotKinematic { sensor: name.into(), sensor_type: sensor_type.name() });
            }
            if let Some(m) = self.graph.master() {
                return Err(Error::SecondMaster { sensor: name.into(), existing: self.graph.sensors[m].name.clone() });
            }
        }
        // parameters added before their sensor must have the domain the sensor reads
        for spec in sensor_type.parameters() {
            let p = spec.name_for(name);
            if let Some(&id) = self.graph.parameters.get(&p) {
                let got = self.graph.factors.variable(id).domain;
                if got != spec.domain {
                    return Err(Error::ParameterDomain { parameter: p, expected: spec.domain, got });
                }
            }
        }
        for suffix in ["displacement", "misalignment"] {
            let p = format!("{name}_{suffix}");
            if self.graph.has_parameter(&p) {
                return Err(Error::DuplicateParameter(p));
            }
        }
        self.graph.add_sensor(name, sensor_type, master);
        Ok(())
    }

    fn sensor(&self, name: &str) -> Result<usize> {
        self.graph.sensor_id(name).ok_or_else(|| Error::UnknownSensor(name.into()))
    }

    /// Set the sensor's displacement `S` (its origin in the robot frame, m).
    pub fn set_sensor_displacement(&mut self, sensor: &str, value: &[f64], fixed: bool) -> Result<()> {
        let name = self.graph.sensors[self.sensor(sensor)?].displacement.clone();
        self.set_parameter_value(&name, value, Some(fixed))
    }

    /// Set the sensor's misalignment `q_OS` (unit quaternion w x y z).
    pub fn set_sensor_misalignment(&mut self, sensor: &str, q: &[f64], fixed: bool) -> Result<()> {
        let name = self.graph.sensors[self.sensor(sensor)?].misalignment.clone();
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
        let (d, m) = (self.graph.sensors[src].displacement.clone(), self.graph.sensors[src].misalignment.clone());
        self.graph.alias_parameter(&format!("{sensor}_displacement"), &d);
        self.graph.alias_parameter(&format!("{sensor}_misalignment"), &m);
        self.graph.sensors[to].displacement = d;
        self.graph.sensors[to].misalignment = m;
        Ok(())
    }

    /// Make parameter name `to` denote the parameter `from` (e.g. two gyroscopes of one IMU
    /// with one bias). `to` must not be read by any edge yet; if some sensor reads `to`, the
    /// domains must agree.
    pub fn share_parameter(&mut self, from: &str, to: &str) -> Result<()> {
        let domain = self.parameter_domain(from)?;
        if self.graph.has_parameter(to) && self.graph.parameter_in_use(to) {
            return Err(Error::ShareInUse { parameter: to.into() });
        }
        self.check_expected_domain(to, domain)?;
        self.graph.alias_parameter(to, from);
        Ok(())
    }

    /// Standard deviations of the kinematic constraints a sensor's error adds (e.g. the
    /// no-slip, planar-motion constraints of `DIFF_DRIVE_KINEMATIC`).
    pub fn set_constraint_std(&mut self, sensor: &str, std: &[f64]) -> Result<()> {
        let id = self.sensor(sensor)?;
        let expected = self.graph.sensors[id].sensor_type.default_constraint_std().len();
        if std.len() != expected || std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(Error::InvalidValue {
                what: format!("constraint standard deviations of sensor '{sensor}' (need {expected} positive values)"),
                source: DomainError::WrongSize { expected, got: std.len() },
            });
        }
        self.graph.sensors[id].constraint_std = std.to_vec();
        Ok(())
    }

    // --- parameters -----------------------------------------------------------------------

    /// Add a constant parameter, or enable one that stands at its sensor's nominal value (a
    /// gain, a bias, gravity): it then takes `value` and `fixed` like any other.
    pub fn add_parameter(&mut self, name: &str, domain: Domain, value: &[f64], fixed: bool) -> Result<()> {
        // a sensor's default placement (fixed zero / identity) is there to be replaced too
        let placeholder = self.graph.is_placeholder(name)
            || (self.is_default_placement(name) && self.parameter_domain(name).ok() == Some(domain));
        if self.graph.has_parameter(name) && !placeholder {
            return Err(Error::DuplicateParameter(name.into()));
        }
        let value = domain.validate(value).map_err(|source| Error::InvalidValue { what: name.into(), source })?;
        self.check_expected_domain(name, domain)?;
        if placeholder {
            self.graph.enable_placeholder(name, value, fixed);
        } else {
            self.graph.add_parameter(name, Variable::new(domain, value, fixed));
        }
        Ok(())
    }

    /// Add a time-varying parameter (limited bandwidth or linearly interpolated samples,
    /// optionally tied by a process model; see [`crate::params`]). It may replace a sensor's
    /// default placement or a nominal placeholder that no edge reads yet.
    pub fn add_time_varying_parameter(
        &mut self,
        name: &str,
        domain: Domain,
        value: &[f64],
        fixed: bool,
        time: TimeDependency,
        process: ProcessModel,
    ) -> Result<()> {
        let replaceable = self.graph.is_placeholder(name) || self.is_default_placement(name);
        // an existing parameter may only be replaced while it is a placeholder no edge reads yet
        if self.graph.has_parameter(name) && (!replaceable || self.graph.parameter_in_use(name)) {
            return Err(Error::DuplicateParameter(name.into()));
        }
        let value = domain.validate(value).map_err(|source| Error::InvalidValue { what: name.into(), source })?;
        self.check_expected_domain(name, domain)?;
        let bad = |what: &str| Error::InvalidTimeDependency { parameter: name.into(), what: what.into() };
        match time {
            TimeDependency::Constant => return self.add_parameter(name, domain, &value, fixed),
            TimeDependency::LimitedBandwidth { bandwidth, a } => {
                if !(bandwidth.is_finite() && bandwidth > 0.0) {
                    return Err(bad("bandwidth must be a positive number of Hz"));
                }
                if a < 1 {
                    return Err(bad("the Lanczos kernel size a must be at least 1"));
                }
            }
            TimeDependency::LinearInterpolation { spacing } => {
                if !(spacing.is_finite() && spacing > 0.0) {
                    return Err(bad("spacing must be a positive number of seconds"));
                }
            }
        }
        let n = domain.tangent_dim();
        let check_cov = |cov: &DMatrix<f64>, what: &str| {
            Whitener::from_covariance(cov, n)
                .map(|_| ())
                .map_err(|e| Error::InvalidTimeDependency { parameter: name.into(), what: format!("{what}: {e}") })
        };
        match &process {
            ProcessModel::None => {}
            ProcessModel::RandomWalk { q } => check_cov(q, "random-walk covariance")?,
            ProcessModel::GaussMarkov { tau, sigma } => {
                if !(tau.is_finite() && *tau > 0.0) {
                    return Err(bad("the Gauss-Markov time constant must be positive"));
                }
                check_cov(sigma, "Gauss-Markov covariance")?
            }
        }
        let t_ref = self.t0;
        self.graph.add_time_varying(name, TimeVaryingParameter::new(domain, value, fixed, time, process, t_ref));
        Ok(())
    }

    /// Whether `name` is a sensor's own displacement or misalignment at its default.
    fn is_default_placement(&self, name: &str) -> bool {
        self.graph.sensors.iter().any(|s| {
            (name == format!("{}_displacement", s.name) || name == format!("{}_misalignment", s.name))
                && self.graph.parameters.get(name).is_some_and(|&id| {
                    let v = self.graph.factors.variable(id);
                    v.fixed && v.value == v.domain.identity()
                })
        })
    }

    /// If `name` is a parameter some sensor reads, its domain must be the one it reads.
    fn check_expected_domain(&self, name: &str, got: Domain) -> Result<()> {
        for s in &self.graph.sensors {
            for p in s.sensor_type.parameters() {
                if name == p.name_for(&s.name) && p.domain != got {
                    return Err(Error::ParameterDomain { parameter: name.into(), expected: p.domain, got });
                }
            }
        }
        Ok(())
    }

    fn require_parameter(&self, name: &str) -> Result<()> {
        if self.graph.has_parameter(name) {
            Ok(())
        } else {
            Err(Error::UnknownParameter(name.into()))
        }
    }

    /// Value of a constant parameter; a time-varying one needs a time ([`Self::get_parameter_at`]).
    pub fn get_parameter(&self, name: &str) -> Result<Vec<f64>> {
        self.require_parameter(name)?;
        if self.graph.time_varying(name).is_some() {
            return Err(Error::NeedsTime { parameter: name.into() });
        }
        Ok(self.graph.value_at(name, 0.0))
    }

    /// Value of a parameter at time `t` (any time for a constant one).
    pub fn get_parameter_at(&self, name: &str, t: f64) -> Result<Vec<f64>> {
        self.require_parameter(name)?;
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { sensor: name.into(), t });
        }
        Ok(self.graph.value_at(name, t))
    }

    /// The samples of a time-varying parameter: (times, values); one sample at t0 for a constant.
    pub fn parameter_samples(&self, name: &str) -> Result<(Vec<f64>, Vec<Vec<f64>>)> {
        self.require_parameter(name)?;
        Ok(match self.graph.time_varying(name) {
            Some(p) => p
                .samples
                .iter()
                .map(|(&k, &id)| (p.sample_time(k), self.graph.factors.variable(id).value.clone()))
                .unzip(),
            None => (vec![self.t0], vec![self.graph.value_at(name, 0.0)]),
        })
    }

    pub fn parameter_domain(&self, name: &str) -> Result<Domain> {
        self.require_parameter(name)?;
        Ok(match self.graph.time_varying(name) {
            Some(p) => p.domain,
            None => self.graph.factors.variable(self.graph.parameters[name]).domain,
        })
    }

    pub fn is_time_varying(&self, name: &str) -> Result<bool> {
        self.require_parameter(name)?;
        Ok(self.graph.time_varying(name).is_some())
    }

    pub fn parameter_names(&self) -> Vec<String> {
        self.graph.parameter_names()
    }

    pub fn set_parameter(&mut self, name: &str, value: &[f64]) -> Result<()> {
        self.set_parameter_value(name, value, None)
    }

    pub fn set_parameter_fixed(&mut self, name: &str, fixed: bool) -> Result<()> {
        self.require_parameter(name)?;
        self.for_each_variable_of(name, |v| v.fixed = fixed);
        if let Some(p) = self.graph.time_varying_mut(name) {
            p.fixed = fixed;
        }
        Ok(())
    }

    pub fn is_parameter_fixed(&self, name: &str) -> Result<bool> {
        self.require_parameter(name)?;
        Ok(match self.graph.time_varying(name) {
            Some(p) => p.fixed,
            None => self.graph.factors.variable(self.graph.parameters[name]).fixed,
        })
    }

    /// Set a parameter's value (every sample, and the initial value, if time-varying).
    fn set_parameter_value(&mut self, name: &str, value: &[f64], fixed: Option<bool>) -> Result<()> {
        let domain = self.parameter_domain(name)?;
        let value = domain.validate(value).map_err(|source| Error::InvalidValue { what: name.into(), source })?;
        self.for_each_variable_of(name, |v| {
            v.value = value.clone();
            if let Some(f) = fixed {
                v.fixed = f;
            }
        });
        if let Some(p) = self.graph.time_varying_mut(name) {
            p.initial = value;
            if let Some(f) = fixed {
                p.fixed = f;
            }
        }
        Ok(())
    }

    fn for_each_variable_of(&mut self, name: &str, mut f: impl FnMut(&mut Variable)) {
        let ids: Vec<usize> = match self.graph.time_varying(name) {
            Some(p) => p.samples.values().copied().collect(),
            None => vec![self.graph.parameters[name]],
        };
        for id in ids {
            f(self.graph.factors.variable_mut(id));
        }
    }

    /// A prior on parameter `name`: `value` with covariance `cov` (tangent space), at time
    /// `t` for a time-varying parameter.
    pub fn add_parameter_prior(&mut self, name: &str, value: &[f64], cov: &DMatrix<f64>, t: Option<f64>) -> Result<()> {
        let domain = self.parameter_domain(name)?;
        let value = domain.validate(value).map_err(|source| Error::InvalidValue { what: name.into(), source })?;
        let whitener = Whitener::from_covariance(cov, domain.tangent_dim())
            .map_err(|source| Error::PriorCovariance { what: name.into(), source })?;
        let t = match (self.graph.time_varying(name).is_some(), t) {
            (true, None) => return Err(Error::NeedsTime { parameter: name.into() }),
            (_, Some(t)) if !t.is_finite() => return Err(Error::NonFiniteTime { sensor: name.into(), t }),
            (_, t) => t.unwrap_or(0.0),
        };
        self.graph.add_parameter_prior(name, t, value, whitener);
        Ok(())
    }

    /// A prior on the pose node nearest to `t` (covariance in the tangent [δp (world), δθ
    /// (body)]); returns that node's time.
    pub fn add_pose_prior(&mut self, t: f64, pose: &[f64], cov: &DMatrix<f64>) -> Result<f64> {
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { sensor: "pose prior".into(), t });
        }
        let pose =
            Domain::SE3.validate(pose).map_err(|source| Error::InvalidValue { what: "pose prior".into(), source })?;
        let whitener = Whitener::from_covariance(cov, 6)
            .map_err(|source| Error::PriorCovariance { what: "pose prior".into(), source })?;
        Ok(self.graph.add_pose_prior(t, pose, whitener))
    }

    // --- readings -------------------------------------------------------------------------

    /// Add a reading `z` of `sensor` at time `t` with covariance `cov` (of `z`; a quaternion in
    /// `z` counts for its 3 rotation-vector axes, [`SensorType::covariance_dim`]). Returns
    /// what became of it; an `Err` means bad input and leaves the problem unchanged.
    pub fn add_measurement(&mut self, sensor: &str, t: f64, z: &[f64], cov: &DMatrix<f64>) -> Result<Outcome> {
        let id = self.sensor(sensor)?;
        let sensor_type = self.graph.sensors[id].sensor_type;
        self.check_time(sensor, t)?;
        let allowed = sensor_type.measurement_dims();
        if !allowed.contains(&z.len()) {
            return Err(Error::WrongMeasurementSize {
                sensor: sensor.into(),
                sensor_type: sensor_type.name(),
                t,
                expected: allowed,
                got: z.len(),
            });
        }
        if let Some((index, &value)) = z.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NonFiniteMeasurement { sensor: sensor.into(), t, index, value });
        }
        let mut z = z.to_vec();
        if let Some(at) = sensor_type.quaternion_in_reading() {
            // the same rule as for quaternion parameters: refuse zero or far-from-unit norms,
            // normalize the rounding of typed-in or logged values
            let q = Domain::SO3.validate(&z[at..at + 4]).map_err(|source| Error::InvalidQuaternionReading {
                sensor: sensor.into(),
                t,
                at,
                source,
            })?;
            z[at..at + 4].copy_from_slice(&q);
        }
        // a quaternion's covariance is that of its 3 rotation-vector axes
        let expected = sensor_type.covariance_dim(z.len());
        Whitener::from_covariance(cov, expected).map_err(|source| Error::Covariance {
            sensor: sensor.into(),
            t,
            source,
        })?;
        if let Some(parameter) = self.graph.missing_parameters(id).into_iter().next() {
            return Err(Error::MissingParameter { sensor: sensor.into(), parameter });
        }
        let error_cov = self.graph.error_covariance(id, cov);
        let whitener = Whitener::from_covariance(&error_cov, sensor_type.error_dim_for(z.len()))
            .map_err(|source| Error::Covariance { sensor: sensor.into(), t, source })?;
        Ok(self.graph.add_reading(Reading { sensor: id, t, z, previous_t: None, whitener }))
    }

    /// A timestamp of `sensor`'s must be finite and not before t0.
    fn check_time(&self, sensor: &str, t: f64) -> Result<()> {
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { sensor: sensor.into(), t });
        }
        if t < self.t0 {
            return Err(Error::TimeBeforeStart { sensor: sensor.into(), t, t0: self.t0 });
        }
        Ok(())
    }

    // --- actuator set-points and prediction ------------------------------------------------

    /// Add an actuator set-point `u` of the kinematic `sensor` at time `t` (the paper's section
    /// 3.3): what the controller commands the quantity the sensor reads to be, from `t` until the
    /// next set-point. It has the shape of the sensor's reading (e.g. wheel speeds, rad/s).
    /// [`Self::predict_pose`] uses the master's set-points. Returns whether it is kept (`false`:
    /// a later set-point was already in force at the newest pose, so this one can never apply).
    /// Validated like a reading; an `Err` leaves the problem unchanged.
    pub fn add_control(&mut self, sensor: &str, t: f64, u: &[f64]) -> Result<bool> {
        let id = self.sensor(sensor)?;
        let sensor_type = self.graph.sensors[id].sensor_type;
        if !sensor_type.is_kinematic() {
            return Err(Error::ControlNotKinematic { sensor: sensor.into(), sensor_type: sensor_type.name() });
        }
        self.check_time(sensor, t)?;
        let allowed = sensor_type.measurement_dims();
        if !allowed.contains(&u.len()) {
            return Err(Error::WrongControlSize {
                sensor: sensor.into(),
                sensor_type: sensor_type.name(),
                t,
                expected: allowed,
                got: u.len(),
            });
        }
        if let Some((index, &value)) = u.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NonFiniteControl { sensor: sensor.into(), t, index, value });
        }
        Ok(self.graph.add_set_point(id, t, u.to_vec()))
    }

    /// Number of set-points of `sensor` kept (bounded: see [`crate::graph::controls`]).
    pub fn control_count(&self, sensor: &str) -> Result<usize> {
        Ok(self.graph.set_points(self.sensor(sensor)?).len())
    }

    /// The robot pose at `t` ≥ the newest pose node, predicted by the master's kinematics from
    /// the newest pose estimate: piecewise, with the master's set-point in force at the start of
    /// each stretch (see [`Self::add_control`]) or, lacking one, the master's last reading; the
    /// motion over each stretch is the exact constant-twist motion. Nothing is added to the graph.
    pub fn predict_pose(&self, t: f64) -> Result<Vec<f64>> {
        if !t.is_finite() {
            return Err(Error::NonFinitePredictTime(t));
        }
        let master = self.graph.master().ok_or(Error::NoMaster)?;
        let newest = self.graph.newest().0;
        if t < newest {
            // inside the window: interpolate between the bracketing pose estimates
            return self
                .graph
                .interpolate_pose(t)
                .ok_or(Error::PredictBeforeNewest { t, newest: self.graph.first_time() });
        }
        let name = &self.graph.sensors[master].name;
        if let Some(parameter) = self.graph.missing_parameters(master).into_iter().next() {
            return Err(Error::MissingParameter { sensor: name.clone(), parameter });
        }
        match self.graph.predict_beyond_newest(t) {
            Some(x) => Ok(x),
            // neither a set-point nor a reading of the master: extrapolate the estimates
            None if self.graph.pose_count() >= 2 => Ok(self.graph.extrapolate_constant_acceleration(t)),
            None => Err(Error::NothingToPredictWith { sensor: name.clone(), from: newest }),
        }
    }

    /// The pose at `t` ≥ the newest pose by constant-acceleration extrapolation of the latest
    /// pose estimates, whatever the set-points (see `PoseGraph::extrapolate_constant_acceleration`).
    pub fn predict_constant_acceleration(&self, t: f64) -> Result<Vec<f64>> {
        if !t.is_finite() {
            return Err(Error::NonFinitePredictTime(t));
        }
        let newest = self.graph.newest().0;
        if t < newest {
            return self
                .graph
                .interpolate_pose(t)
                .ok_or(Error::PredictBeforeNewest { t, newest: self.graph.first_time() });
        }
        Ok(self.graph.extrapolate_constant_acceleration(t))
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
        self.graph.sensors[id].robust = kernel;
        let edges: Vec<FactorId> = self
            .graph
            .factors
            .factors
            .keys()
            .copied()
            .filter(|&f| self.graph.sensor_of_factor(f) == Some(id))
            .collect();
        for f in edges {
            self.graph.factors.set_robust_kernel(f, kernel);
        }
        Ok(())
    }

    pub fn robust_kernel(&self, sensor: &str) -> Result<Option<RobustKernel>> {
        Ok(self.graph.sensors[self.sensor(sensor)?].robust)
    }

    pub fn counts(&self, sensor: &str) -> Result<&SensorCounts> {
        Ok(self.graph.counts(self.sensor(sensor)?))
    }

    pub fn sensor_names(&self) -> Vec<String> {
        self.graph.sensors.iter().map(|s| s.name.clone()).collect()
    }

    // --- estimation -----------------------------------------------------------------------

    /// Run the solver for at most `iterations` iterations; returns the newest pose.
    pub fn estimate(&mut self, iterations: usize) -> Result<Vec<f64>> {
        let mut job = self.begin_estimate(iterations);
        let result = job.run();
        self.finish_estimate(job, result)
    }

    /// Freeze the graph for a solve that may run without the problem (e.g. outside its lock,
    /// while other threads keep adding readings): a snapshot of the graph (factors are shared,
    /// values copied) and the solver with its cached symbolic analysis.
    pub fn begin_estimate(&mut self, iterations: usize) -> EstimateJob {
        let mut options = self.options.clone();
        options.max_iterations = iterations;
        let consensus = self
            .graph
            .consensus_factors()
            .into_iter()
            .filter_map(|(factor, sensor, threshold)| {
                Some(ConsensusEdge {
                    factor,
                    sensor,
                    t: self.graph.time_of_factor(factor)?,
                    threshold,
                    window: self.consensus_window,
                    disabled: self.consensus_disabled.contains(&factor),
                })
            })
            .collect();
        EstimateJob {
            graph: self.graph.factors.clone(),
            solver: self.solver.take(),
            options,
            consensus,
            newest: self.graph.newest().0,
            changes: Vec::new(),
        }
    }

    /// Check `sensor`'s edges against the other sensors after each solve (see
    /// [`crate::consensus`]); `None` stops checking and enables the edges it had disabled.
    pub fn set_consensus(&mut self, sensor: &str, threshold: Option<f64>) -> Result<()> {
        let id = self.sensor(sensor)?;
        if let Some(t) = threshold {
            if !(t.is_finite() && t > 0.0) {
                return Err(Error::InvalidValue {
                    what: format!(
                        "consensus threshold of sensor '{sensor}' (a positive squared residual per dimension)"
                    ),
                    source: DomainError::NotFinite { index: 0, value: t },
                });
            }
        } else {
            let disabled: Vec<usize> = self.consensus_disabled.iter().copied().collect();
            for f in disabled {
                if self.graph.sensor_of_factor(f) == Some(id) {
                    self.consensus_disabled.remove(&f);
                    if let Some(e) = self.graph.factors.factors.get_mut(&f) {
                        e.enabled = self.graph.sensors[id].enabled;
                    }
                }
            }
        }
        self.graph.sensors[id].consensus = threshold;
        Ok(())
    }

    /// Gate new readings of `sensor`: reject those whose squared Mahalanobis distance at the
    /// current estimate exceeds `chi2` (e.g. 11.34, the 99 % quantile for 3 dimensions).
    pub fn set_gate(&mut self, sensor: &str, chi2: Option<f64>) -> Result<()> {
        let id = self.sensor(sensor)?;
        if let Some(g) = chi2 {
            if !(g.is_finite() && g > 0.0) {
                return Err(Error::InvalidValue {
                    what: format!("Mahalanobis gate of sensor '{sensor}' (a positive chi-square value)"),
                    source: DomainError::NotFinite { index: 0, value: g },
                });
            }
        }
        self.graph.sensors[id].gate = chi2;
        Ok(())
    }

    /// Evaluate `sensor`'s order-0 readings at their own timestamps by interpolating between
    /// the bracketing poses (see [`crate::sensors::timed`]); adding a parameter
    /// `<sensor>_delay` (EUCLIDEAN_1D, s) turns it on too and estimates the latency.
    pub fn set_sensor_interpolation(&mut self, sensor: &str, interpolate: bool) -> Result<()> {
        let id = self.sensor(sensor)?;
        self.graph.sensors[id].interpolate = interpolate;
        Ok(())
    }

    /// What consensus disabled and enabled, oldest first.
    pub fn consensus_events(&self) -> &[ConsensusEvent] {
        &self.consensus_events
    }

    /// Publish a solve begun by [`Self::begin_estimate`]: the estimates of the variables that
    /// still exist are written back (readings added meanwhile keep their own initial guesses).
    pub fn finish_estimate(&mut self, job: EstimateJob, result: Result<SolveStats>) -> Result<Vec<f64>> {
        self.solver = job.solver;
        let stats = result?;
        self.graph.factors.update_values_from(&job.graph);
        for change in &job.changes {
            if change.disabled {
                self.consensus_disabled.insert(change.factor);
            } else {
                self.consensus_disabled.remove(&change.factor);
            }
            if let Some(e) = self.graph.factors.factors.get_mut(&change.factor) {
                e.enabled = !change.disabled;
            }
            self.consensus_events.push(ConsensusEvent {
                sensor: self.graph.sensors[change.sensor].name.clone(),
                t: change.t,
                disabled: change.disabled,
                estimate_time: job.newest,
            });
        }
        // the report is bounded too: the latest MAX_CONSENSUS_EVENTS decisions
        let excess = self.consensus_events.len().saturating_sub(MAX_CONSENSUS_EVENTS);
        self.consensus_events.drain(..excess);
        // factors marginalized meanwhile are gone for good
        let live = &self.graph.factors.factors;
        self.consensus_disabled.retain(|f| live.contains_key(f));
        self.last_stats = Some(stats);
        Ok(self.graph.newest_pose())
    }

    // --- uncertainty ----------------------------------------------------------------------

    /// Marginal covariance of a constant parameter at the current estimate, in its tangent
    /// space (R^n: the value itself; quaternion: δθ of `q ⊗ exp(δθ)`, body frame; see
    /// [`crate::solve::covariance`]). Zero if the parameter is fixed. Computed on request: one
    /// sparse factorization of JᵀJ.
    pub fn parameter_covariance(&mut self, name: &str) -> Result<DMatrix<f64>> {
        self.require_parameter(name)?;
        if self.graph.time_varying(name).is_some() {
            return Err(Error::Unsupported(format!(
                "covariance of time-varying parameter '{name}': only constant parameters and poses have one so far"
            )));
        }
        let id = self.graph.parameters[name];
        self.marginal_covariance(id, &format!("parameter '{name}'"))
    }

    /// Marginal covariance of the pose node nearest to `t` (the earlier one on a tie), 6×6 on
    /// the pose tangent `[δp (world, m), δθ (body, rad)]` (`x = [p + δp, q ⊗ exp(δθ)]`), at the
    /// current estimate; returns the node's time with it. Zero for a fixed pose (e.g. x0).
    pub fn pose_covariance(&mut self, t: f64) -> Result<(f64, DMatrix<f64>)> {
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { sensor: "pose covariance".into(), t });
        }
        let (node_time, id) = self.graph.nearest_pose(t);
        Ok((node_time, self.marginal_covariance(id, &format!("the pose at t={node_time}"))?))
    }

    fn marginal_covariance(&mut self, id: VarId, what: &str) -> Result<DMatrix<f64>> {
        let mut blocks = self.solver.marginal_covariances(&self.graph.factors, &[id]).map_err(|e| {
            let reason = match e {
                CovarianceRecoveryError::Unconstrained(_) => {
                    "it is free but no reading constrains it, so its covariance is unbounded (fix it or add a prior)"
                }
                CovarianceRecoveryError::Singular => {
                    "the information matrix JᵀJ is singular at the current estimate: some free variable is not \
                     determined by the readings, so covariances are unbounded (fix it or add a prior)"
                }
            };
            Error::CovarianceUnavailable { what: what.into(), reason: reason.into() }
        })?;
        Ok(blocks.remove(0))
    }

    pub fn last_stats(&self) -> Option<&SolveStats> {
        self.last_stats.as_ref()
    }

    pub fn newest_pose(&self) -> (f64, Vec<f64>) {
        (self.graph.newest().0, self.graph.newest_pose())
    }

    pub fn trajectory(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        self.graph.trajectory()
    }
}
