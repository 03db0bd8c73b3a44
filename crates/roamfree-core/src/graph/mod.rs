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

use crate::manifold::{se3, Domain};
use crate::sensors::{frame, SensorEdge, SensorType, DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN};
use crate::solve::{AutoDiffFactor, Factor, FactorGraph, FactorId, VarId, Variable, Whitener};

pub use controls::SetPoints;
pub use time::Time;

/// A configured sensor.
#[derive(Clone, Debug)]
pub struct Sensor {
    pub name: String,
    pub sensor_type: SensorType,
    pub master: bool,
    pub displacement: VarId,
    pub misalignment: VarId,
    /// Standard deviations of the kinematic constraints the error adds (see the sensor's docs).
    pub constraint_std: Vec<f64>,
}

/// Why a reading was not used.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RejectReason {
    /// A master reading at or before the newest pose: it cannot create a pose there.
    MasterNotNewer,
    /// Its whitened residual at the current estimate overflows (an absurd value or a
    /// vanishing covariance): it would make the cost non-finite for good.
    NonFiniteResidual,
}

impl std::fmt::Display for RejectReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RejectReason::MasterNotNewer => write!(
                f,
                "master reading not newer than the newest pose (a master reading creates the pose at its \
                 timestamp; out-of-order master readings are not supported)"
            ),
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
    Attached { factor: FactorId, pose_times: Vec<f64> },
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
            placeholders: BTreeSet::new(),
            set_points: Vec::new(),
            last_master_reading: None,
        }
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
        let displacement = self.add_parameter(
            &format!("{name}_displacement"),
            Variable::new(DISPLACEMENT_DOMAIN, DISPLACEMENT_DOMAIN.identity(), true),
        );
        let misalignment = self.add_parameter(
            &format!("{name}_misalignment"),
            Variable::new(MISALIGNMENT_DOMAIN, MISALIGNMENT_DOMAIN.identity(), true),
        );
        self.sensors.push(Sensor {
            name: name.to_string(),
            sensor_type,
            master,
            displacement,
            misalignment,
            constraint_std: sensor_type.default_constraint_std().to_vec(),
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

    /// Let parameter name `alias` denote the variable `target` (sharing).
    pub fn alias_parameter(&mut self, alias: &str, target: VarId) {
        self.parameters.insert(alias.to_string(), target);
    }

    /// Names of the parameters a reading of `sensor` needs that do not exist yet.
    pub fn missing_parameters(&self, sensor: usize) -> Vec<String> {
        let s = &self.sensors[sensor];
        s.sensor_type
            .parameters()
            .iter()
            .map(|p| p.name_for(&s.name))
            .filter(|name| !self.parameters.contains_key(name))
            .collect()
    }

    pub fn counts(&self, sensor: usize) -> &SensorCounts {
        &self.counts[sensor]
    }

    pub fn sensor_of_factor(&self, factor: FactorId) -> Option<usize> {
        self.factor_sensor.get(&factor).copied()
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
        let outcome = if self.sensors[sensor].master {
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
        let guess = self.predict_with(reading.sensor, &reading.z, &self.factors.variable(newest).value, reading.t - t_newest);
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
        } else {
            // the pose exists only for this reading: take it back
            self.poses.remove(&Time(self.newest().0));
            self.factors.variables.remove(&pose);
        }
        outcome
    }

    /// The pose `dt` after the pose value `from`, moving with the twist the kinematic `sensor`'s
    /// reading (or set-point) `z` implies, at the current parameter values.
    fn predict_with(&self, sensor: usize, z: &[f64], from: &[f64], dt: f64) -> Vec<f64> {
        let s = &self.sensors[sensor];
        let params = self.parameter_values(sensor);
        let param_refs: Vec<&[f64]> = params.iter().map(|p| p.as_slice()).collect();
        let (v_s, w_s) = s.sensor_type.sensor_twist(&param_refs, z).expect("only kinematic sensors predict");
        let (v_o, w_o) = frame::robot_twist_from_sensor(
            &v_s,
            &w_s,
            &self.factors.variable(s.displacement).value,
            &self.factors.variable(s.misalignment).value,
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
            x = self.predict_with(master, z, &x, to - from);
            from = to;
        }
        Some(x)
    }

    fn parameter_values(&self, sensor: usize) -> Vec<Vec<f64>> {
        self.parameter_ids(sensor).iter().map(|id| self.factors.variable(*id).value.clone()).collect()
    }

    fn parameter_ids(&self, sensor: usize) -> Vec<VarId> {
        let s = &self.sensors[sensor];
        s.sensor_type
            .parameters()
            .iter()
            .map(|p| self.parameters[&p.name_for(&s.name)])
            .collect()
    }

    fn attach_or_wait(&mut self, reading: Reading) -> Outcome {
        match self.poses_for(self.sensors[reading.sensor].sensor_type.order(), reading.t) {
            Some(poses) => self.attach(reading, poses),
            None => {
                self.pending.push(reading);
                Outcome::Waiting
            }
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
        let s = &self.sensors[reading.sensor];
        let mut variables: Vec<VarId> = poses.iter().map(|p| p.1).collect();
        variables.push(s.displacement);
        variables.push(s.misalignment);
        variables.extend(self.parameter_ids(reading.sensor));
        let pose_times: Vec<f64> = poses.iter().map(|p| p.0).collect();
        let edge = SensorEdge { sensor_type: s.sensor_type, z: reading.z, pose_times: pose_times.clone() };
        let factor = AutoDiffFactor::new(edge, variables, reading.whitener);
        if !factor.residual(&self.factors.variables_of(&factor)).norm_squared().is_finite() {
            return Outcome::Rejected(RejectReason::NonFiniteResidual);
        }
        let factor = self.factors.add_factor(Box::new(factor));
        self.factor_sensor.insert(factor, reading.sensor);
        Outcome::Attached { factor, pose_times }
    }

    /// Attach the waiting readings whose poses now exist.
    fn attach_pending(&mut self) {
        let pending = std::mem::take(&mut self.pending);
        for reading in pending {
            let sensor = reading.sensor;
            match self.poses_for(self.sensors[sensor].sensor_type.order(), reading.t) {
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

    /// Position of the first pose, for tests.
    pub fn first_position(&self) -> [f64; 3] {
        let p = se3::position(&self.factors.variable(*self.poses.values().next().unwrap()).value);
        [p.x, p.y, p.z]
    }
}
