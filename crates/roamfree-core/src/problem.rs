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
    pub solver: SolverOptions,
}

impl Default for ProblemConfig {
    fn default() -> Self {
        Self {
            t0: 0.0,
            x0: Domain::SE3.identity(),
            x0_fixed: true,
            fixed_lag_length: None,
            solver: SolverOptions::default(),
        }
    }
}

pub struct FusionProblem {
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
        if config.fixed_lag_length.is_some() {
            return Err(Error::Unsupported(
                "fixed_lag_length: the sliding-window smoother is not implemented yet; use None (batch)".into(),
            ));
        }
        let x0 = Domain::SE3.validate(&config.x0).map_err(|source| Error::InvalidValue { what: "x0".into(), source })?;
        Ok(Self {
            graph: PoseGraph::new(config.t0, x0, config.x0_fixed),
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
        if self.graph.has_parameter(name) && !(replaceable && !self.graph.parameter_in_use(name)) {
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
        let t_ref = self.graph.first_time();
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
            None => (vec![self.graph.first_time()], vec![self.graph.value_at(name, 0.0)]),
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
        let pose = Domain::SE3.validate(pose).map_err(|source| Error::InvalidValue { what: "pose prior".into(), source })?;
        let whitener = Whitener::from_covariance(cov, 6)
            .map_err(|source| Error::PriorCovariance { what: "pose prior".into(), source })?;
        Ok(self.graph.add_pose_prior(t, pose, whitener))
    }

    // --- readings -------------------------------------------------------------------------

    /// Add a reading `z` of `sensor` at time `t` with covariance `cov` (of `z`). Returns what
    /// became of it; an `Err` means bad input and leaves the problem unchanged.
    pub fn add_measurement(&mut self, sensor: &str, t: f64, z: &[f64], cov: &DMatrix<f64>) -> Result<Outcome> {
        let id = self.sensor(sensor)?;
        let sensor_type = self.graph.sensors[id].sensor_type;
        if !t.is_finite() {
            return Err(Error::NonFiniteTime { sensor: sensor.into(), t });
        }
        let t0 = self.graph.first_time();
        if t < t0 {
            return Err(Error::TimeBeforeStart { sensor: sensor.into(), t, t0 });
        }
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
        let expected = z.len();
        if let Some((index, &value)) = z.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NonFiniteMeasurement { sensor: sensor.into(), t, index, value });
        }
        let mut z = z.to_vec();
        if let Some(start) = sensor_type.quaternion_in_reading() {
            let q = Domain::SO3.validate(&z[start..start + 4]).map_err(|source| Error::InvalidValue {
                what: format!("sensor '{sensor}' at t={t}: quaternion z[{start}..{}] (w x y z)", start + 4),
                source,
            })?;
            z[start..start + 4].copy_from_slice(&q);
        }
        let z = z.as_slice();
        Whitener::from_covariance(cov, sensor_type.covariance_dim(expected))
            .map_err(|source| Error::Covariance { sensor: sensor.into(), t, source })?;
        if let Some(parameter) = self.graph.missing_parameters(id).into_iter().next() {
            return Err(Error::MissingParameter { sensor: sensor.into(), parameter });
        }
        let error_cov = self.graph.error_covariance(id, cov);
        let whitener = Whitener::from_covariance(&error_cov, sensor_type.error_dim_for(z.len()))
            .map_err(|source| Error::Covariance { sensor: sensor.into(), t, source })?;
        Ok(self.graph.add_reading(Reading { sensor: id, t, z: z.to_vec(), previous_t: None, whitener }))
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
        let mut options = self.options.clone();
        options.max_iterations = iterations;
        let stats = self.solver.solve(&mut self.graph.factors, &options)?;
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
