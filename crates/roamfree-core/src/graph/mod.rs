//! Graph management (the paper's section 5): pose nodes by timestamp, sensors and their
//! parameters, and the attachment of readings to the poses their order needs.
//!
//! * The **master** (forward-kinematic) sensor's readings create pose nodes: a reading at `t`
//!   newer than the newest pose `x_n` creates `x(t)`, initialised by integrating the twist the
//!   reading implies from `x_n` (constant twist, [`frame::integrate_twist`]), and a factor over
//!   `(x_n, x(t))`. A master reading not newer than the newest pose is rejected with a reason.
//! * Every **other** reading attaches to existing poses by its order:
//!   order 0 → the pose nearest to `t` (the earlier one on a tie);
//!   order 1 → the interval `(t_{k−1}, t_k]` that contains `t` (the first interval if `t` is at
//!   or before the first pose);
//!   order 2 → the pose nearest to `t` with its two neighbours (the first three poses if it is
//!   the first).
//!   A reading newer than the newest pose, or needing a pose that does not exist yet, **waits**
//!   and is attached as soon as the master creates that pose.
//!
//! Every reading is accounted for: [`Outcome`] says what happened to it and [`SensorCounts`]
//! keeps per-sensor totals (attached, waiting, rejected by reason).
//!
//! Beyond the newest pose, [`PoseGraph::predict_beyond_newest`] integrates the master's
//! kinematics forward from its actuator set-points ([`controls`]) or, lacking one, its last
//! reading.

pub mod controls;
pub mod time;

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::ops::Bound::{Excluded, Unbounded};

use nalgebra::DMatrix;

use crate::manifold::Domain;
use crate::params::{self, Interpolated, PriorResidual, ProcessModel, ProcessResidual, TimeVaryingParameter};
use crate::sensors::timed::TimedEdge;
use crate::sensors::{frame, SensorEdge, SensorType, DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN};
use crate::solve::{
    marginalize, AutoDiffFactor, Factor, FactorGraph, FactorId, Marginalization, RobustKernel, VarId, Variable,
    Whitener,
};

pub use controls::SetPoints;
pub use time::Time;

/// A configured sensor.
#[derive(Clone, Debug)]
pub struct Sensor {
    pub name: String,
    pub sensor_type: SensorType,
    pub master: bool,
    /// Names of the parameters that place it (its own, or another sensor's when shared).
    pub displacement: String,
    pub misalignment: String,
    /// Standard deviations of the kinematic constraints the error adds (see the sensor's docs).
    pub constraint_std: Vec<f64>,
    /// A disabled sensor's edges (existing and new) stay in the graph but not in the cost.
    pub enabled: bool,
    /// Mahalanobis gate: a new reading whose squared whitened residual at the current estimate
    /// exceeds this (a chi-square quantile of its dimension) is rejected.
    pub gate: Option<f64>,
    /// Consensus threshold on an edge's squared whitened residual per dimension after a solve:
    /// above it the edge is disabled (the sensor disagrees with the others), below it a disabled
    /// one is enabled again.
    pub consensus: Option<f64>,
    /// Order-0 readings evaluated at their own timestamp (less `<sensor>_delay`) by
    /// interpolation between the bracketing poses, instead of at the nearest pose.
    pub interpolate: bool,
    /// Robust kernel given to every edge of this sensor as it is attached.
    pub robust: Option<RobustKernel>,
}

/// Why a reading was not used.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RejectReason {
    /// A master reading at or before the newest pose: it cannot create a pose there.
    MasterNotNewer,
    /// Its whitened residual at the current estimate overflows (an absurd value or a
    /// vanishing covariance): it would make the cost non-finite for good.
    NonFiniteResidual,
    /// The first reading of a relative sensor (DISPLACEMENT): it only sets the reference.
    RelativeReference,
    /// A relative reading whose previous and current ends fall on the same pose node.
    RelativeSamePose,
    /// Its squared Mahalanobis distance at the current estimate exceeds its sensor's gate.
    Gated,
    /// Older than the window of the fixed-lag smoother (or, for a relative reading, its
    /// previous reading is).
    OlderThanWindow,
}

impl std::fmt::Display for RejectReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RejectReason::MasterNotNewer => write!(
                f,
                "master reading not newer than the newest pose (a master reading creates the pose at its \
                 timestamp; out-of-order master readings are not supported)"
            ),
            RejectReason::RelativeReference => {
                write!(f, "first reading of a relative sensor: it sets the reference the next one is relative to")
            }
            RejectReason::OlderThanWindow => write!(f, "older than the fixed-lag window"),
            RejectReason::Gated => write!(f, "outside the Mahalanobis gate of its sensor at the current estimate"),
            RejectReason::RelativeSamePose => {
                write!(f, "relative reading whose previous and current readings fall on the same pose node")
            }
            RejectReason::NonFiniteResidual => write!(
                f,
                "its weighted residual at the current estimate is not finite (value or covariance out of range)"
            ),
        }
    }
}

/// What became of one reading.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Attached as a factor over poses at these timestamps.
    Attached {
        factor: FactorId,
        pose_times: Vec<f64>,
    },
    /// Kept until the pose it needs exists.
    Waiting,
    Rejected(RejectReason),
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct SensorCounts {
    pub attached: usize,
    pub waiting: usize,
    pub rejected: BTreeMap<String, usize>,
}

impl SensorCounts {
    pub fn rejected_total(&self) -> usize {
        self.rejected.values().sum()
    }
}

/// A validated reading, ready to become a factor.
#[derive(Clone, Debug)]
pub struct Reading {
    pub sensor: usize,
    pub t: f64,
    /// For a relative sensor: the time of its previous reading (set by the graph).
    pub previous_t: Option<f64>,
    pub z: Vec<f64>,
    pub whitener: Whitener,
}

pub struct PoseGraph {
    pub factors: FactorGraph,
    poses: BTreeMap<Time, VarId>,
    pub sensors: Vec<Sensor>,
    sensor_index: HashMap<String, usize>,
    /// Parameter name → variable (shared parameters have several names for one variable).
    pub parameters: BTreeMap<String, VarId>,
    pending: Vec<Reading>,
    counts: Vec<SensorCounts>,
    /// Which sensor each factor came from.
    factor_sensor: HashMap<FactorId, usize>,
    /// Timestamp of the reading each factor came from.
    factor_time: HashMap<FactorId, f64>,
    /// Time-varying parameters, and their names (several names when shared).
    time_varying: Vec<TimeVaryingParameter>,
    varying_names: BTreeMap<String, usize>,
    /// Time of the previous reading of each relative sensor.
    last_relative_time: HashMap<usize, f64>,
    /// Window length (s); `None`: batch.
    window: Option<f64>,
    window_start: f64,
    /// Marginalized poses, if kept.
    history: Option<Vec<(f64, Vec<f64>)>>,
    marginalizations: usize,
    /// Parameters standing at their sensor's nominal value, not added by the user.
    placeholders: BTreeSet<String>,
    /// Actuator set-points of each sensor (empty unless it is kinematic and given some).
    set_points: Vec<SetPoints>,
    /// The master's reading that created the newest pose.
    last_master_reading: Option<Vec<f64>>,
}

impl PoseGraph {
    /// A graph with the first pose `x0` at `t0`.
    pub fn new(t0: f64, x0: Vec<f64>, x0_fixed: bool) -> Self {
        let mut factors = FactorGraph::new();
        let first = factors.add_variable(Variable::new(Domain::SE3, x0, x0_fixed));
        let mut poses = BTreeMap::new();
        poses.insert(Time(t0), first);
        Self {
            factors,
            poses,
            sensors: Vec::new(),
            sensor_index: HashMap::new(),
            parameters: BTreeMap::new(),
            pending: Vec::new(),
            counts: Vec::new(),
            factor_sensor: HashMap::new(),
            factor_time: HashMap::new(),
            placeholders: BTreeSet::new(),
            time_varying: Vec::new(),
            varying_names: BTreeMap::new(),
            last_relative_time: HashMap::new(),
            window: None,
            window_start: f64::NEG_INFINITY,
            history: Some(Vec::new()),
            marginalizations: 0,
            set_points: Vec::new(),
            last_master_reading: None,
        }
    }

    /// Keep only the last `lag` seconds of poses (marginalizing older ones); `None`: batch.
    pub fn set_window(&mut self, lag: Option<f64>) {
        self.window = lag;
    }

    /// Whether poses that leave the window are kept (their last estimate) for
    /// [`Self::full_trajectory`], or dropped so that memory does not grow with the log.
    pub fn set_keep_history(&mut self, keep: bool) {
        self.history = keep.then(Vec::new);
    }

    /// Start of the window: readings before it are rejected.
    pub fn window_start(&self) -> f64 {
        self.window_start
    }

    pub fn marginalizations(&self) -> usize {
        self.marginalizations
    }

    /// Slide the window to end at the newest pose: marginalize the poses older than
    /// `newest − lag` and the samples of time-varying parameters no reading in the window can
    /// reach; reject the waiting readings that fell out of it.
    pub fn slide_window(&mut self) -> Option<Marginalization> {
        let lag = self.window?;
        let start = self.newest().0 - lag;
        if start <= self.window_start {
            return None;
        }
        self.window_start = start;
        let old_poses: Vec<(Time, VarId)> = self.poses.range(..Time(start)).map(|(t, v)| (*t, *v)).collect();
        let mut old: BTreeSet<VarId> = old_poses.iter().map(|p| p.1).collect();
        for p in &self.time_varying {
            let support = p.support();
            old.extend(p.samples.iter().filter(|(k, _)| p.sample_time(**k) + support < start).map(|(_, v)| *v));
        }
        for p in &mut self.time_varying {
            let gone: Vec<i64> = p.samples.iter().filter(|(_, v)| old.contains(v)).map(|(k, _)| *k).collect();
            for k in gone {
                p.samples.remove(&k);
            }
        }
        if let Some(history) = &mut self.history {
            history.extend(old_poses.iter().map(|(t, v)| (t.0, self.factors.variable(*v).value.clone())));
        }
        for (t, _) in &old_poses {
            self.poses.remove(t);
        }
        let pending = std::mem::take(&mut self.pending);
        for reading in pending {
            if reading.t < start || reading.previous_t.is_some_and(|p| p < start) {
                let counts = &mut self.counts[reading.sensor];
                counts.waiting -= 1;
                *counts.rejected.entry(RejectReason::OlderThanWindow.to_string()).or_default() += 1;
            } else {
                self.pending.push(reading);
            }
        }
        if old.is_empty() {
            return None;
        }
        let factors_before: BTreeSet<FactorId> = self.factors.factors.keys().copied().collect();
        let report = marginalize(&mut self.factors, &old);
        self.factor_sensor.retain(|f, _| self.factors.factors.contains_key(f) || !factors_before.contains(f));
        self.factor_time.retain(|f, _| self.factor_sensor.contains_key(f));
        self.marginalizations += 1;
        Some(report)
    }

    /// Whether a reading needs a pose the window has already marginalized.
    fn outside_window(&self, reading: &Reading) -> bool {
        if self.window_start == f64::NEG_INFINITY {
            return false;
        }
        let first = self.first_time();
        let order = self.sensors[reading.sensor].sensor_type.order();
        let t = reading.t;
        t < self.window_start
            || reading.previous_t.is_some_and(|p| p < self.window_start)
            // its interval, or its centre's predecessor, started before the first pose left
            || (order == 1 && t <= first)
            || (order == 2 && self.poses.range(Time(t)..).next().is_some_and(|(after, _)| {
                self.poses.range(..Time(t)).next_back().is_none_or(|(before, _)| t - before.0 <= after.0 - t && before.0 == first)
                    || after.0 == first
            }))
    }

    /// Marginalized poses (if kept) followed by the poses in the window, oldest first.
    pub fn full_trajectory(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        let (mut t, mut x): (Vec<f64>, Vec<Vec<f64>>) = self.history.iter().flatten().cloned().unzip();
        let (tw, xw) = self.trajectory();
        t.extend(tw);
        x.extend(xw);
        (t, x)
    }

    pub fn sensor_id(&self, name: &str) -> Option<usize> {
        self.sensor_index.get(name).copied()
    }

    pub fn master(&self) -> Option<usize> {
        self.sensors.iter().position(|s| s.master)
    }

    /// Register a sensor with fixed zero displacement and identity misalignment, and its
    /// parameters that have a nominal value as fixed placeholders at that value (the user
    /// enables one by adding it: [`Self::is_placeholder`]).
    pub fn add_sensor(&mut self, name: &str, sensor_type: SensorType, master: bool) -> usize {
        for spec in sensor_type.parameters() {
            let full = spec.name_for(name);
            if let (Some(nominal), false) = (spec.nominal, self.parameters.contains_key(&full)) {
                self.add_parameter(&full, Variable::new(spec.domain, nominal.to_vec(), true));
                self.placeholders.insert(full);
            }
        }
        let (displacement, misalignment) = (format!("{name}_displacement"), format!("{name}_misalignment"));
        self.add_parameter(&displacement, Variable::new(DISPLACEMENT_DOMAIN, DISPLACEMENT_DOMAIN.identity(), true));
        self.add_parameter(&misalignment, Variable::new(MISALIGNMENT_DOMAIN, MISALIGNMENT_DOMAIN.identity(), true));
        self.sensors.push(Sensor {
            name: name.to_string(),
            sensor_type,
            master,
            displacement,
            misalignment,
            constraint_std: sensor_type.default_constraint_std().to_vec(),
            enabled: true,
            gate: None,
            consensus: None,
            interpolate: false,
            robust: None,
        });
        self.counts.push(SensorCounts::default());
        self.set_points.push(SetPoints::default());
        let id = self.sensors.len() - 1;
        self.sensor_index.insert(name.to_string(), id);
        id
    }

    pub fn add_parameter(&mut self, name: &str, variable: Variable) -> VarId {
        let id = self.factors.add_variable(variable);
        self.parameters.insert(name.to_string(), id);
        id
    }

    /// Whether `name` still stands at the nominal value its sensor gave it (not yet added by
    /// the user).
    pub fn is_placeholder(&self, name: &str) -> bool {
        self.placeholders.contains(name)
    }

    /// The user adds a parameter that was a nominal placeholder: it takes the given value and
    /// fixed flag, and keeps its variable (edges already attached keep reading it).
    pub fn enable_placeholder(&mut self, name: &str, value: Vec<f64>, fixed: bool) {
        self.placeholders.remove(name);
        let var = self.factors.variable_mut(self.parameters[name]);
        var.value = value;
        var.fixed = fixed;
    }

    /// Let parameter name `alias` denote what `target` denotes (sharing), constant or not.
    pub fn alias_parameter(&mut self, alias: &str, target: &str) {
        if let Some(&id) = self.parameters.get(target) {
            self.varying_names.remove(alias);
            self.parameters.insert(alias.to_string(), id);
        } else if let Some(&k) = self.varying_names.get(target) {
            self.parameters.remove(alias);
            self.varying_names.insert(alias.to_string(), k);
        }
        self.placeholders.remove(alias);
    }

    /// Make `name` a time-varying parameter (replacing a constant of that name, which must
    /// not be in use).
    pub fn add_time_varying(&mut self, name: &str, parameter: TimeVaryingParameter) {
        self.parameters.remove(name);
        self.placeholders.remove(name);
        self.time_varying.push(parameter);
        self.varying_names.insert(name.to_string(), self.time_varying.len() - 1);
    }

    pub fn time_varying(&self, name: &str) -> Option<&TimeVaryingParameter> {
        self.varying_names.get(name).map(|&k| &self.time_varying[k])
    }

    pub fn time_varying_mut(&mut self, name: &str) -> Option<&mut TimeVaryingParameter> {
        self.varying_names.get(name).map(|&k| &mut self.time_varying[k])
    }

    /// Whether a parameter of this name exists (constant or time-varying).
    pub fn has_parameter(&self, name: &str) -> bool {
        self.parameters.contains_key(name) || self.varying_names.contains_key(name)
    }

    /// All parameter names.
    pub fn parameter_names(&self) -> Vec<String> {
        let mut names: Vec<String> = self.parameters.keys().chain(self.varying_names.keys()).cloned().collect();
        names.sort();
        names
    }

    /// Whether any factor reads the parameter `name` (one of its samples, if time-varying).
    pub fn parameter_in_use(&self, name: &str) -> bool {
        let ids: BTreeSet<VarId> = match (self.parameters.get(name), self.time_varying(name)) {
            (Some(&id), _) => [id].into(),
            (None, Some(p)) => p.samples.values().copied().collect(),
            (None, None) => return false,
        };
        self.factors.factors.values().any(|e| e.factor.variables().iter().any(|v| ids.contains(v)))
    }

    /// Value of parameter `name` at time `t`, from the samples that exist (a time-varying
    /// parameter with no sample near t gives its initial value there).
    pub fn value_at(&self, name: &str, t: f64) -> Vec<f64> {
        if let Some(&id) = self.parameters.get(name) {
            return self.factors.variable(id).value.clone();
        }
        let p = self.time_varying(name).expect("parameter names are checked before use");
        let present: Vec<(i64, f64)> = p.weights(t).into_iter().filter(|(k, _)| p.samples.contains_key(k)).collect();
        if present.is_empty() {
            return p.initial.clone();
        }
        let total: f64 = present.iter().map(|(_, w)| w).sum();
        let values: Vec<&[f64]> =
            present.iter().map(|(k, _)| self.factors.variable(p.samples[k]).value.as_slice()).collect();
        let weights: Vec<f64> = present.iter().map(|(_, w)| w / total).collect();
        params::combine(p.domain, &values, &weights)
    }

    /// The variables and weights that make up parameter `name` at time `t`, creating the
    /// samples it lacks (each starting from its nearest existing sample) and their process
    /// factors.
    fn slot(&mut self, name: &str, t: f64) -> (Domain, Vec<VarId>, Vec<f64>) {
        if let Some(&id) = self.parameters.get(name) {
            return (self.factors.variable(id).domain, vec![id], vec![1.0]);
        }
        let k_param = self.varying_names[name];
        let weights = self.time_varying[k_param].weights(t);
        let mut ids = Vec::with_capacity(weights.len());
        for &(k, _) in &weights {
            ids.push(self.sample(k_param, k));
        }
        (self.time_varying[k_param].domain, ids, weights.iter().map(|w| w.1).collect())
    }

    /// Sample `k` of time-varying parameter `k_param`, created if missing.
    fn sample(&mut self, k_param: usize, k: i64) -> VarId {
        if let Some(&id) = self.time_varying[k_param].samples.get(&k) {
            return id;
        }
        let p = &self.time_varying[k_param];
        let before = p.samples.range(..k).next_back();
        let after = p.samples.range(k..).next();
        let nearest = match (before, after) {
            (Some(b), Some(a)) => Some(if k - b.0 <= a.0 - k { *b.1 } else { *a.1 }),
            (Some(b), None) => Some(*b.1),
            (None, Some(a)) => Some(*a.1),
            (None, None) => None,
        };
        let value = nearest.map_or_else(|| p.initial.clone(), |id| self.factors.variable(id).value.clone());
        let first = p.samples.is_empty();
        let id = self.factors.add_variable(Variable::new(p.domain, value, p.fixed));
        self.time_varying[k_param].samples.insert(k, id);
        if let (true, ProcessModel::GaussMarkov { sigma, .. }) = (first, &self.time_varying[k_param].process) {
            // the process starts in its stationary distribution N(μ, Σ)
            let p = &self.time_varying[k_param];
            let whitener = Whitener::from_covariance(sigma, p.domain.tangent_dim()).expect("checked on creation");
            let prior = PriorResidual { domain: p.domain, prior: p.initial.clone(), weights: vec![1.0] };
            self.factors.add_factor(Box::new(AutoDiffFactor::new(prior, vec![id], whitener)));
        }
        for pair in [k - 1, k] {
            self.link_samples(k_param, pair);
        }
        id
    }

    /// The process factor between samples `k` and `k + 1`, once both exist.
    fn link_samples(&mut self, k_param: usize, k: i64) {
        let p = &self.time_varying[k_param];
        let (Some(&a), Some(&b)) = (p.samples.get(&k), p.samples.get(&(k + 1))) else { return };
        if p.linked.contains(&k) {
            return;
        }
        let dt = p.spacing();
        let (gauss_markov, cov) = match &p.process {
            ProcessModel::None => return,
            ProcessModel::RandomWalk { q } => (None, q * dt),
            ProcessModel::GaussMarkov { tau, sigma } => {
                let phi = (-dt / tau).exp();
                (Some((p.initial.clone(), phi)), sigma * (1.0 - phi * phi))
            }
        };
        let residual = ProcessResidual { domain: p.domain, gauss_markov };
        let whitener =
            Whitener::from_covariance(&cov, p.domain.tangent_dim()).expect("process covariance checked on creation");
        self.factors.add_factor(Box::new(AutoDiffFactor::new(residual, vec![a, b], whitener)));
        self.time_varying[k_param].linked.insert(k);
    }

    /// Add a prior `e = b(t) ⊟ value` on parameter `name` (at `t`, if time-varying).
    pub fn add_parameter_prior(&mut self, name: &str, t: f64, value: Vec<f64>, whitener: Whitener) -> FactorId {
        let (domain, ids, weights) = self.slot(name, t);
        let residual = PriorResidual { domain, prior: value, weights };
        self.factors.add_factor(Box::new(AutoDiffFactor::new(residual, ids, whitener)))
    }

    /// The pose node nearest to `t` (the earlier one on a tie): (its time, its variable).
    pub fn nearest_pose(&self, t: f64) -> (f64, VarId) {
        self.poses_for(0, t.min(self.newest().0)).expect("a pose always exists")[0]
    }

    /// Add a prior on the pose node nearest to `t`; returns that node's time.
    pub fn add_pose_prior(&mut self, t: f64, value: Vec<f64>, whitener: Whitener) -> f64 {
        let (tp, id) = self.nearest_pose(t);
        let residual = PriorResidual { domain: Domain::SE3, prior: value, weights: vec![1.0] };
        self.factors.add_factor(Box::new(AutoDiffFactor::new(residual, vec![id], whitener)));
        tp
    }

    /// Names of the parameters a reading of `sensor` needs that do not exist yet.
    pub fn missing_parameters(&self, sensor: usize) -> Vec<String> {
        let s = &self.sensors[sensor];
        s.sensor_type
            .parameters()
            .iter()
            .map(|p| p.name_for(&s.name))
            .filter(|name| !self.has_parameter(name))
            .collect()
    }

    pub fn counts(&self, sensor: usize) -> &SensorCounts {
        &self.counts[sensor]
    }

    pub fn sensor_of_factor(&self, factor: FactorId) -> Option<usize> {
        self.factor_sensor.get(&factor).copied()
    }

    /// Timestamp of the reading a factor came from.
    pub fn time_of_factor(&self, factor: FactorId) -> Option<f64> {
        self.factor_time.get(&factor).copied()
    }

    /// The factors of sensors with a consensus threshold: (factor, sensor, threshold).
    pub fn consensus_factors(&self) -> Vec<(FactorId, usize, f64)> {
        self.factor_sensor
            .iter()
            .filter_map(|(f, s)| Some((*f, *s, self.sensors[*s].consensus?)))
            .filter(|(_, s, _)| self.sensors[*s].enabled)
            .collect()
    }

    pub fn first_time(&self) -> f64 {
        self.poses.keys().next().expect("the graph always has a first pose").0
    }

    pub fn newest(&self) -> (f64, VarId) {
        let (t, id) = self.poses.iter().next_back().expect("the graph always has a first pose");
        (t.0, *id)
    }

    /// All poses, oldest first: (timestamps, values).
    pub fn trajectory(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        self.poses.iter().map(|(t, id)| (t.0, self.factors.variable(*id).value.clone())).unzip()
    }

    pub fn pose_count(&self) -> usize {
        self.poses.len()
    }

    /// Route a validated reading: create a pose (master), attach, or keep it waiting.
    pub fn add_reading(&mut self, reading: Reading) -> Outcome {
        let sensor = reading.sensor;
        let mut reading = reading;
        let relative = self.sensors[sensor].sensor_type.is_relative();
        if relative {
            reading.previous_t = self.last_relative_time.insert(sensor, reading.t);
        }
        let outcome = if self.outside_window(&reading) {
            Outcome::Rejected(RejectReason::OlderThanWindow)
        } else if relative && reading.previous_t.is_none() {
            Outcome::Rejected(RejectReason::RelativeReference)
        } else if self.sensors[sensor].master {
            self.add_master_reading(reading)
        } else {
            self.attach_or_wait(reading)
        };
        let counts = &mut self.counts[sensor];
        match &outcome {
            Outcome::Attached { .. } => counts.attached += 1,
            Outcome::Waiting => counts.waiting += 1,
            Outcome::Rejected(reason) => *counts.rejected.entry(reason.to_string()).or_default() += 1,
        }
        outcome
    }

    fn add_master_reading(&mut self, reading: Reading) -> Outcome {
        let (t_newest, newest) = self.newest();
        if reading.t <= t_newest {
            return Outcome::Rejected(RejectReason::MasterNotNewer);
        }
        let guess = self.predict_with(
            reading.sensor,
            &reading.z,
            &self.factors.variable(newest).value,
            t_newest,
            reading.t - t_newest,
        );
        if guess.iter().any(|v| !v.is_finite()) {
            return Outcome::Rejected(RejectReason::NonFiniteResidual);
        }
        let pose = self.factors.add_variable(Variable::new(Domain::SE3, guess, false));
        self.poses.insert(Time(reading.t), pose);
        let z = reading.z.clone();
        let outcome = self.attach(reading, vec![(t_newest, newest), (self.newest().0, pose)]);
        if outcome != Outcome::Rejected(RejectReason::NonFiniteResidual) {
            self.last_master_reading = Some(z);
            let t = self.newest().0;
            self.set_points.iter_mut().for_each(|s| s.forget_before(t));
            self.attach_pending();
            self.slide_window();
        } else {
            // the pose exists only for this reading: take it back
            self.poses.remove(&Time(self.newest().0));
            self.factors.variables.remove(&pose);
        }
        outcome
    }

    /// The pose `dt` after the pose value `from` (at time `t_from`), moving with the twist the
    /// kinematic `sensor`'s reading (or set-point) `z` implies, at the parameter values of the
    /// time it arrives at.
    fn predict_with(&self, sensor: usize, z: &[f64], from: &[f64], t_from: f64, dt: f64) -> Vec<f64> {
        let s = &self.sensors[sensor];
        let t = t_from + dt;
        let params: Vec<Vec<f64>> = self.parameter_names_of(sensor).iter().map(|n| self.value_at(n, t)).collect();
        let param_refs: Vec<&[f64]> = params.iter().map(|p| p.as_slice()).collect();
        let (v_s, w_s) = s.sensor_type.sensor_twist(&param_refs, z).expect("only kinematic sensors predict");
        let (v_o, w_o) = frame::robot_twist_from_sensor(
            &v_s,
            &w_s,
            &self.value_at(&s.displacement, t),
            &self.value_at(&s.misalignment, t),
        );
        frame::integrate_twist(from, &v_o, &w_o, dt)
    }

    /// Store an actuator set-point of a kinematic `sensor` (validated by the caller). Returns
    /// whether it is kept: `false` if a later one was already in force at the newest pose, so
    /// that it can never be used.
    pub fn add_set_point(&mut self, sensor: usize, t: f64, u: Vec<f64>) -> bool {
        let newest = self.newest().0;
        let set_points = &mut self.set_points[sensor];
        set_points.insert(t, u);
        set_points.forget_before(newest);
        set_points.in_force_at(t).is_some_and(|(since, _)| since == t)
    }

    pub fn set_points(&self, sensor: usize) -> &SetPoints {
        &self.set_points[sensor]
    }

    /// The master's pose at `t` ≥ the newest pose, integrated from the newest pose: over each
    /// stretch between set-point changes, with the master's set-point in force at its start or,
    /// lacking one, the master's last reading (constant twist). `None` if some stretch has
    /// neither; panics without a master (the caller checks).
    pub fn predict_beyond_newest(&self, t: f64) -> Option<Vec<f64>> {
        let master = self.master().expect("predict needs a master");
        let (t_newest, newest) = self.newest();
        if t == t_newest {
            return Some(self.factors.variable(newest).value.clone());
        }
        let set_points = &self.set_points[master];
        let mut stops = set_points.changes_between(t_newest, t);
        stops.push(t);
        let (mut from, mut x) = (t_newest, self.factors.variable(newest).value.clone());
        for to in stops {
            let z = match set_points.in_force_at(from) {
                Some((_, u)) => u,
                None => self.last_master_reading.as_deref()?,
            };
            x = self.predict_with(master, z, &x, from, to - from);
            from = to;
        }
        Some(x)
    }

    /// The pose at `t` ≥ the newest pose by constant-acceleration extrapolation of the last three
    /// pose estimates: the body twists of the last two intervals, `ξ₁` and `ξ₂` (at their
    /// mid-times m₁, m₂), are extended linearly, `ξ(s) = ξ₂ + (ξ₂ − ξ₁)(s − m₂)/(m₂ − m₁)`, and
    /// integrated from the newest pose (midpoint twist over `steps` sub-intervals). With two
    /// poses, constant twist; with one, the pose itself.
    pub fn extrapolate_constant_acceleration(&self, t: f64) -> Vec<f64> {
        const STEPS: usize = 32;
        let recent: Vec<(f64, Vec<f64>)> =
            self.poses.iter().rev().take(3).map(|(k, v)| (k.0, self.factors.variable(*v).value.clone())).collect();
        let (t_newest, newest) = recent[0].clone();
        if recent.len() == 1 || t <= t_newest {
            return newest;
        }
        let (t1, x1) = &recent[1];
        let (v2, w2) = frame::twist_between(x1, &newest, t_newest - t1);
        let m2 = 0.5 * (t1 + t_newest);
        let (dv, dw, m_slope) = match recent.get(2) {
            Some((t0, x0)) => {
                let (v1, w1) = frame::twist_between(x0, x1, t1 - t0);
                let m1 = 0.5 * (t0 + t1);
                ((v2 - v1) / (m2 - m1), (w2 - w1) / (m2 - m1), m2)
            }
            None => (nalgebra::Vector3::zeros(), nalgebra::Vector3::zeros(), m2),
        };
        let h = (t - t_newest) / STEPS as f64;
        let mut x = newest;
        for k in 0..STEPS {
            let s = t_newest + (k as f64 + 0.5) * h;
            x = frame::integrate_twist(&x, &(v2 + dv * (s - m_slope)), &(w2 + dw * (s - m_slope)), h);
        }
        x
    }

    /// Names of the sensor's own parameters, in the order its error function takes them.
    fn parameter_names_of(&self, sensor: usize) -> Vec<String> {
        let s = &self.sensors[sensor];
        s.sensor_type.parameters().iter().map(|p| p.name_for(&s.name)).collect()
    }

    fn attach_or_wait(&mut self, reading: Reading) -> Outcome {
        match self.poses_for_reading(&reading) {
            Some(poses) => self.attach(reading, poses),
            None => {
                self.pending.push(reading);
                Outcome::Waiting
            }
        }
    }

    /// The poses a reading needs, if they exist: by its order, or, for a relative sensor, the
    /// nearest to its previous reading and the nearest to it.
    /// Name of the sensor's latency parameter, if it is evaluated with exact timing.
    fn timing(&self, sensor: usize) -> Option<Option<String>> {
        let s = &self.sensors[sensor];
        let delay = format!("{}_delay", s.name);
        let has_delay = self.has_parameter(&delay);
        (s.sensor_type.order() == 0 && !s.sensor_type.is_relative() && (s.interpolate || has_delay))
            .then_some(has_delay.then_some(delay))
    }

    fn poses_for_reading(&self, reading: &Reading) -> Option<Vec<(f64, VarId)>> {
        let sensor_type = self.sensors[reading.sensor].sensor_type;
        if let Some(delay) = self.timing(reading.sensor) {
            // the interval bracketing the reading's own time
            let d = delay.map_or(0.0, |name| self.value_at(&name, reading.t)[0]);
            return self.poses_for(1, reading.t - d);
        }
        match reading.previous_t {
            Some(previous) if sensor_type.is_relative() => {
                let mut ends = self.poses_for(0, previous)?;
                ends.extend(self.poses_for(0, reading.t)?);
                Some(ends)
            }
            _ => self.poses_for(sensor_type.order(), reading.t),
        }
    }

    /// The poses a reading of this order at `t` needs, if they all exist.
    fn poses_for(&self, order: usize, t: f64) -> Option<Vec<(f64, VarId)>> {
        if t > self.newest().0 {
            return None;
        }
        let entry = |(t, id): (&Time, &VarId)| (t.0, *id);
        let before = self.poses.range(..Time(t)).next_back().map(entry);
        // exists, since t ≤ newest
        let at_or_after = self.poses.range(Time(t)..).next().map(entry)?;
        let after = |from: f64| self.poses.range((Excluded(Time(from)), Unbounded)).next().map(entry);
        let previous = |from: f64| self.poses.range(..Time(from)).next_back().map(entry);
        let nearest = match before {
            Some(b) if t - b.0 <= at_or_after.0 - t => b,
            _ => at_or_after,
        };
        match order {
            0 => Some(vec![nearest]),
            1 => match before {
                Some(b) => Some(vec![b, at_or_after]),
                None => Some(vec![at_or_after, after(at_or_after.0)?]),
            },
            2 => {
                let centre = match previous(nearest.0) {
                    Some(_) => nearest,
                    None => after(nearest.0)?,
                };
                Some(vec![previous(centre.0)?, centre, after(centre.0)?])
            }
            _ => unreachable!("sensor orders are 0, 1 or 2"),
        }
    }

    fn attach(&mut self, reading: Reading, poses: Vec<(f64, VarId)>) -> Outcome {
        if self.sensors[reading.sensor].sensor_type.is_relative() && poses[0].1 == poses[1].1 {
            return Outcome::Rejected(RejectReason::RelativeSamePose);
        }
        let s = &self.sensors[reading.sensor];
        let sensor_type = s.sensor_type;
        let mut names = vec![s.displacement.clone(), s.misalignment.clone()];
        names.extend(self.parameter_names_of(reading.sensor));
        let mut variables: Vec<VarId> = poses.iter().map(|p| p.1).collect();
        let mut slots = Vec::with_capacity(names.len());
        for name in &names {
            let (domain, ids, weights) = self.slot(name, reading.t);
            variables.extend(ids);
            slots.push((domain, weights));
        }
        let timing = self.timing(reading.sensor);
        if let Some(Some(delay)) = &timing {
            let (domain, ids, weights) = self.slot(delay, reading.t);
            variables.extend(ids);
            slots.push((domain, weights));
        }
        let pose_times: Vec<f64> = poses.iter().map(|p| p.0).collect();
        let direct = pose_times.len();
        let single = slots.iter().all(|(_, w)| w.len() == 1);
        let factor: Box<dyn Factor> = match timing {
            Some(delay) => {
                let inner = SensorEdge { sensor_type, z: reading.z, pose_times: vec![reading.t] };
                let timed = TimedEdge {
                    inner,
                    t: reading.t,
                    t_a: pose_times[0],
                    t_b: pose_times[1],
                    with_delay: delay.is_some(),
                };
                if single {
                    Box::new(AutoDiffFactor::new(timed, variables, reading.whitener))
                } else {
                    Box::new(AutoDiffFactor::new(
                        Interpolated { inner: timed, direct, slots },
                        variables,
                        reading.whitener,
                    ))
                }
            }
            None => {
                let edge = SensorEdge { sensor_type, z: reading.z, pose_times: pose_times.clone() };
                if single {
                    Box::new(AutoDiffFactor::new(edge, variables, reading.whitener))
                } else {
                    Box::new(AutoDiffFactor::new(
                        Interpolated { inner: edge, direct, slots },
                        variables,
                        reading.whitener,
                    ))
                }
            }
        };
        let distance2 = factor.residual(&self.factors.variables_of(factor.as_ref())).norm_squared();
        if !distance2.is_finite() {
            // samples the slot created for it stay: they are harmless unconstrained variables
            return Outcome::Rejected(RejectReason::NonFiniteResidual);
        }
        if self.sensors[reading.sensor].gate.is_some_and(|gate| distance2 > gate) {
            return Outcome::Rejected(RejectReason::Gated);
        }
        let factor = self.factors.add_factor(factor);
        self.factors.factors.get_mut(&factor).expect("just added").enabled = self.sensors[reading.sensor].enabled;
        self.factors.set_robust_kernel(factor, self.sensors[reading.sensor].robust);
        self.factor_sensor.insert(factor, reading.sensor);
        self.factor_time.insert(factor, reading.t);
        Outcome::Attached { factor, pose_times }
    }

    /// Enable or disable a sensor: its edges, existing and future, enter the cost or not.
    pub fn set_sensor_enabled(&mut self, sensor: usize, enabled: bool) {
        self.sensors[sensor].enabled = enabled;
        for (factor, s) in &self.factor_sensor {
            if *s == sensor {
                if let Some(entry) = self.factors.factors.get_mut(factor) {
                    entry.enabled = enabled;
                }
            }
        }
    }

    /// The pose at `t` inside the window, interpolated between the bracketing pose nodes:
    /// `x(t) = x_a ⊞ u (x_b ⊟ x_a)`, u = (t − t_a)/(t_b − t_a) (linear in position, constant
    /// rate in rotation). `None` outside [first pose, newest pose].
    pub fn interpolate_pose(&self, t: f64) -> Option<Vec<f64>> {
        let (tb, b) = self.poses.range(Time(t)..).next().map(|(k, v)| (k.0, *v))?;
        if tb == t {
            return Some(self.factors.variable(b).value.clone());
        }
        let (ta, a) = self.poses.range(..Time(t)).next_back().map(|(k, v)| (k.0, *v))?;
        let (xa, xb) = (&self.factors.variable(a).value, &self.factors.variable(b).value);
        let u = (t - ta) / (tb - ta);
        let delta: Vec<f64> = Domain::SE3.minus(xb, xa).iter().map(|d| d * u).collect();
        Some(Domain::SE3.plus(xa, &delta))
    }

    /// Attach the waiting readings whose poses now exist.
    fn attach_pending(&mut self) {
        let pending = std::mem::take(&mut self.pending);
        for reading in pending {
            let sensor = reading.sensor;
            match self.poses_for_reading(&reading) {
                Some(poses) => {
                    let outcome = self.attach(reading, poses);
                    let counts = &mut self.counts[sensor];
                    counts.waiting -= 1;
                    match outcome {
                        Outcome::Rejected(reason) => *counts.rejected.entry(reason.to_string()).or_default() += 1,
                        _ => counts.attached += 1,
                    }
                }
                None => self.pending.push(reading),
            }
        }
    }

    /// Error covariance of a reading of `sensor` from the covariance of `z`.
    pub fn error_covariance(&self, sensor: usize, reading_cov: &DMatrix<f64>) -> DMatrix<f64> {
        let s = &self.sensors[sensor];
        s.sensor_type.error_covariance(reading_cov, &s.constraint_std)
    }

    /// The newest pose value.
    pub fn newest_pose(&self) -> Vec<f64> {
        self.factors.variable(self.newest().1).value.clone()
    }

    /// Pose value at exactly `t`, if there is a pose node there.
    pub fn pose_at(&self, t: f64) -> Option<Vec<f64>> {
        self.poses.get(&Time(t)).map(|id| self.factors.variable(*id).value.clone())
    }
}
