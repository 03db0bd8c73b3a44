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
use crate::sensors::SensorType;
use crate::solve::optimizer::Solver;
use crate::solve::{CovarianceError, SolveError, SolveStats, SolverMethod, SolverOptions, Variable, Whitener};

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
    #[error("sensor '{sensor}' already has readings: share geometric parameters before adding its readings")]
    ShareAfterReadings { sensor: String },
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
            if self.graph.parameters.contains_key(&p) {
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
        let id = self.graph.sensors[self.sensor(sensor)?].displacement;
        self.set_variable(&format!("{sensor}_displacement"), id, value, Some(fixed))
    }

    /// Set the sensor's misalignment `q_OS` (unit quaternion w x y z).
    pub fn set_sensor_misalignment(&mut self, sensor: &str, q: &[f64], fixed: bool) -> Result<()> {
        let id = self.graph.sensors[self.sensor(sensor)?].misalignment;
        self.set_variable(&format!("{sensor}_misalignment"), id, q, Some(fixed))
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
        let (d, m) = (self.graph.sensors[src].displacement, self.graph.sensors[src].misalignment);
        self.graph.sensors[to].displacement = d;
        self.graph.sensors[to].misalignment = m;
        self.graph.alias_parameter(&format!("{sensor}_displacement"), d);
        self.graph.alias_parameter(&format!("{sensor}_misalignment"), m);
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

    /// Add a parameter, or enable one that stands at its sensor's nominal value (a gain, a
    /// bias, gravity): it then takes `value` and `fixed` like any other.
    pub fn add_parameter(&mut self, name: &str, domain: Domain, value: &[f64], fixed: bool) -> Result<()> {
        let placeholder = self.graph.is_placeholder(name);
        if self.graph.parameters.contains_key(name) && !placeholder {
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

    fn parameter_id(&self, name: &str) -> Result<usize> {
        self.graph.parameters.get(name).copied().ok_or_else(|| Error::UnknownParameter(name.into()))
    }

    pub fn get_parameter(&self, name: &str) -> Result<Vec<f64>> {
        Ok(self.graph.factors.variable(self.parameter_id(name)?).value.clone())
    }

    pub fn parameter_domain(&self, name: &str) -> Result<Domain> {
        Ok(self.graph.factors.variable(self.parameter_id(name)?).domain)
    }

    pub fn parameter_names(&self) -> Vec<String> {
        self.graph.parameters.keys().cloned().collect()
    }

    pub fn set_parameter(&mut self, name: &str, value: &[f64]) -> Result<()> {
        let id = self.parameter_id(name)?;
        self.set_variable(name, id, value, None)
    }

    pub fn set_parameter_fixed(&mut self, name: &str, fixed: bool) -> Result<()> {
        let id = self.parameter_id(name)?;
        self.graph.factors.variable_mut(id).fixed = fixed;
        Ok(())
    }

    pub fn is_parameter_fixed(&self, name: &str) -> Result<bool> {
        Ok(self.graph.factors.variable(self.parameter_id(name)?).fixed)
    }

    fn set_variable(&mut self, what: &str, id: usize, value: &[f64], fixed: Option<bool>) -> Result<()> {
        let var = self.graph.factors.variable(id);
        let value = var.domain.validate(value).map_err(|source| Error::InvalidValue { what: what.into(), source })?;
        let var = self.graph.factors.variable_mut(id);
        var.value = value;
        if let Some(f) = fixed {
            var.fixed = f;
        }
        Ok(())
    }

    // --- readings -------------------------------------------------------------------------

    /// Add a reading `z` of `sensor` at time `t` with covariance `cov` (of `z`; a quaternion in
    /// `z` counts for its 3 rotation-vector axes, [`SensorType::covariance_dim_for`]). Returns
    /// what became of it; an `Err` means bad input and leaves the problem unchanged.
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
        if let Some((index, &value)) = z.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(Error::NonFiniteMeasurement { sensor: sensor.into(), t, index, value });
        }
        let mut z = z.to_vec();
        if let Some(at) = sensor_type.quaternion_at() {
            // the same rule as for quaternion parameters: refuse zero or far-from-unit norms,
            // normalize the rounding of typed-in or logged values
            let q = Domain::SO3
                .validate(&z[at..at + 4])
                .map_err(|source| Error::InvalidQuaternionReading { sensor: sensor.into(), t, at, source })?;
            z[at..at + 4].copy_from_slice(&q);
        }
        // a quaternion's covariance is that of its 3 rotation-vector axes
        let expected = sensor_type.covariance_dim_for(z.len());
        Whitener::from_covariance(cov, expected).map_err(|source| Error::Covariance { sensor: sensor.into(), t, source })?;
        if let Some(parameter) = self.graph.missing_parameters(id).into_iter().next() {
            return Err(Error::MissingParameter { sensor: sensor.into(), parameter });
        }
        let error_cov = self.graph.error_covariance(id, cov);
        let whitener = Whitener::from_covariance(&error_cov, sensor_type.error_dim_for(z.len()))
            .map_err(|source| Error::Covariance { sensor: sensor.into(), t, source })?;
        Ok(self.graph.add_reading(Reading { sensor: id, t, z, whitener }))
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
