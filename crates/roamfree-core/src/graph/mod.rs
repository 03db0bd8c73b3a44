//! Graph management (the paper's section 5): pose nodes by timestamp, sensors and their
//! parameters, and the attachment of readings to the poses their order needs.
//!
//! * The **master** (forward-kinematic) sensor's readings create pose nodes: a reading at `t`
//!   newer than the newest pose `x_n` creates `x(t)`, initialised by integrating the twist the
//!   reading implies from `x_n` ([`predict`]), and a factor over `(x_n, x(t))`.
//! * Every **other** reading attaches to the existing poses its order needs ([`timeline`]), or
//!   **waits** until the master creates them ([`attach`]).
//! * The **estimate cycle** owns the window: between two estimates, readings are only inserted
//!   (constant work per reading); at the start of an estimate the waiting readings whose poses
//!   now exist are attached and the poses older than the window are marginalized ([`window`]);
//!   at its end the solution is written back, except where the user changed a value meanwhile,
//!   and the poses that arrived during the solve are re-anchored on the solved newest pose.
//!
//! Every reading is accounted for ([`outcome`]). One owner per piece of state: the solver-layer
//! [`FactorGraph`] holds variables and factors; whether a factor is *active* is computed here,
//! from two facts only — its sensor is enabled, and no outlier rule took it out.

pub mod attach;
pub mod controls;
pub mod deferred;
pub mod outcome;
pub mod parameters;
pub mod predict;
pub mod sensors;
pub mod time;
pub mod timeline;
pub mod window;

use nalgebra::DMatrix;
use std::collections::{BTreeSet, HashMap};

use crate::manifold::Domain;
use crate::params::{PriorResidual, TimeVaryingParameter};
use crate::sensors::{SensorKindRef, DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN};
use crate::solve::{AutoDiffFactor, CovarianceError, FactorGraph, FactorId, RobustKernel, VarId, Variable, Whitener};

pub use attach::Reading;
pub use controls::SetPoints;
use deferred::Deferral;
pub use outcome::{Outcome, RejectReason, SensorCounts};
pub use parameters::ParameterTable;
pub use sensors::{Sensor, SensorId, SensorTable};
pub use time::Time;
pub use timeline::{Node, Timeline};
use window::Window;
pub use window::{Slide, MAX_STRETCH};

/// What the solution of an estimate is written back against: the newest pose when the solve's
/// snapshot was taken.
#[derive(Clone, Debug)]
pub struct SnapshotAnchor {
    pub t: f64,
    pub pose: Vec<f64>,
}

pub struct PoseGraph {
    factors: FactorGraph,
    timeline: Timeline,
    sensors: SensorTable,
    parameters: ParameterTable,
    /// Readings waiting for poses that do not exist yet.
    pending: Vec<Reading>,
    /// The sensor and reading time each sensor factor came from.
    origins: HashMap<FactorId, (SensorId, f64)>,
    /// Factors an outlier rule (consensus) has taken out of the cost.
    outliers: BTreeSet<FactorId>,
    window: Window,
    /// Poses out of the window that wait to be marginalized.
    deferral: Deferral,
    /// Readings further than this ahead of the newest pose are rejected (s).
    max_time_gap: Option<f64>,
    /// The master's reading that created the newest pose.
    last_master_reading: Option<Vec<f64>>,
    /// Variables the user changed since the current solve's snapshot: the write-back skips them.
    user_edits: BTreeSet<VarId>,
}

impl PoseGraph {
    /// A graph with the first pose `x0` at `t0`.
    pub fn new(t0: f64, x0: Vec<f64>, x0_fixed: bool) -> Self {
        let mut factors = FactorGraph::new();
        let first = factors.add_variable(Variable::new(Domain::SE3, x0, x0_fixed));
        Self {
            factors,
            timeline: Timeline::new(t0, first),
            sensors: SensorTable::default(),
            parameters: ParameterTable::default(),
            pending: Vec::new(),
            origins: HashMap::new(),
            outliers: BTreeSet::new(),
            window: Window::default(),
            deferral: Deferral::default(),
            max_time_gap: None,
            last_master_reading: None,
            user_edits: BTreeSet::new(),
        }
    }

    // --- read access ------------------------------------------------------------------------

    /// The variables and factors (read-only: every change goes through the graph's methods).
    pub fn factors(&self) -> &FactorGraph {
        &self.factors
    }

    pub fn timeline(&self) -> &Timeline {
        &self.timeline
    }

    pub fn sensors(&self) -> &SensorTable {
        &self.sensors
    }

    pub fn parameters(&self) -> &ParameterTable {
        &self.parameters
    }

    pub fn newest(&self) -> Node {
        self.timeline.newest()
    }

    pub fn newest_pose(&self) -> Vec<f64> {
        self.factors.variable(self.newest().1).value.clone()
    }

    pub fn first_time(&self) -> f64 {
        self.timeline.first().0
    }

    pub fn pose_count(&self) -> usize {
        self.timeline.len()
    }

    /// Pose value at exactly `t`, if there is a node there.
    pub fn pose_at(&self, t: f64) -> Option<Vec<f64>> {
        self.timeline.at(t).map(|id| self.factors.variable(id).value.clone())
    }

    /// The poses in the window, oldest first: (timestamps, values).
    pub fn trajectory(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        self.timeline.iter().map(|(t, id)| (t, self.factors.variable(id).value.clone())).unzip()
    }

    /// The node nearest to `t` (the earlier one on a tie), `t` clamped to the newest.
    pub fn nearest_pose(&self, t: f64) -> Node {
        self.timeline.nearest(t.min(self.newest().0)).expect("a pose always exists")
    }

    pub fn counts(&self, sensor: SensorId) -> &SensorCounts {
        self.sensors.get(sensor).counts()
    }

    pub fn sensor_of_factor(&self, factor: FactorId) -> Option<SensorId> {
        self.origins.get(&factor).map(|o| o.0)
    }

    /// Timestamp of the reading a factor came from.
    pub fn time_of_factor(&self, factor: FactorId) -> Option<f64> {
        self.origins.get(&factor).map(|o| o.1)
    }

    /// Value of parameter `name` at time `t` (any t for a constant). Panics on an unknown name:
    /// callers check names first.
    pub fn value_at(&self, name: &str, t: f64) -> Vec<f64> {
        self.parameters.value_at(name, t, &self.factors).expect("parameter names are checked before use")
    }

    /// Readings further than `gap` seconds ahead of the newest pose are rejected
    /// ([`RejectReason::TooFarAhead`]); `None`: no limit.
    pub fn set_max_time_gap(&mut self, gap: Option<f64>) {
        self.max_time_gap = gap;
    }

    pub fn max_time_gap(&self) -> Option<f64> {
        self.max_time_gap
    }

    // --- sensors ----------------------------------------------------------------------------

    /// Register a sensor with fixed zero displacement and identity misalignment, and its
    /// parameters that have a nominal value as fixed placeholders at that value (the user
    /// enables one by adding it).
    pub fn add_sensor(&mut self, name: &str, kind: SensorKindRef, master: bool) -> SensorId {
        for spec in kind.spec().parameters.iter() {
            let full = spec.name_for(name);
            if let (Some(nominal), false) = (&spec.nominal, self.parameters.contains(&full)) {
                let id = self.factors.add_variable(Variable::new(spec.domain, nominal.to_vec(), true));
                self.parameters.add_placeholder(&full, id);
            }
        }
        let id = self.sensors.add(name, kind, master);
        let (displacement, misalignment) = (format!("{name}_displacement"), format!("{name}_misalignment"));
        self.add_parameter(&displacement, Variable::new(DISPLACEMENT_DOMAIN, DISPLACEMENT_DOMAIN.identity(), true));
        self.add_parameter(&misalignment, Variable::new(MISALIGNMENT_DOMAIN, MISALIGNMENT_DOMAIN.identity(), true));
        id
    }

    /// Enable or disable a sensor: its edges, existing and future, enter the cost or not.
    pub fn set_sensor_enabled(&mut self, sensor: SensorId, enabled: bool) {
        self.sensors.get_mut(sensor).enabled = enabled;
        for f in self.factors_of(sensor) {
            self.refresh_activity(f);
        }
    }

    pub fn set_gate(&mut self, sensor: SensorId, chi2: Option<f64>) {
        self.sensors.get_mut(sensor).gate = chi2;
    }

    /// Check `sensor` by consensus after each solve; `None` stops checking and takes back what
    /// consensus had taken out.
    pub fn set_consensus(&mut self, sensor: SensorId, threshold: Option<f64>) {
        self.sensors.get_mut(sensor).consensus = threshold;
        if threshold.is_none() {
            for f in self.factors_of(sensor) {
                self.set_outlier(f, false);
            }
        }
    }

    pub fn set_interpolation(&mut self, sensor: SensorId, interpolate: bool) {
        self.sensors.get_mut(sensor).interpolate = interpolate;
    }

    /// The whitener of the error of a reading of `sensor` with covariance `cov` (checked to be
    /// `n×n`, finite, symmetric and positive definite): `diag(cov, σ²)` over the sensor's
    /// constraint standard deviations, factored once and reused while the readings repeat it.
    pub fn error_whitener(
        &mut self,
        sensor: SensorId,
        cov: &DMatrix<f64>,
        n: usize,
    ) -> Result<Whitener, CovarianceError> {
        let s = self.sensors.get_mut(sensor);
        s.whitener_cache.error_whitener(cov, n, &s.constraint_std)
    }

    pub fn set_constraint_std(&mut self, sensor: SensorId, std: Vec<f64>) {
        self.sensors.get_mut(sensor).constraint_std = std;
    }

    /// Give every edge of `sensor`, attached and to come, the robust kernel `kernel`.
    pub fn set_robust_kernel(&mut self, sensor: SensorId, kernel: Option<RobustKernel>) {
        self.sensors.get_mut(sensor).robust = kernel;
        for f in self.factors_of(sensor) {
            self.factors.set_robust_kernel(f, kernel);
        }
    }

    /// Make `sensor` placed by the parameters that place `from` (one physical sensor seen
    /// through several logical ones). The caller checks that `sensor` has no readings yet.
    pub fn share_placement(&mut self, sensor: SensorId, from: SensorId) {
        let (d, m) = (self.sensors.get(from).displacement.clone(), self.sensors.get(from).misalignment.clone());
        let name = self.sensors.get(sensor).name.clone();
        self.parameters.alias(&format!("{name}_displacement"), &d);
        self.parameters.alias(&format!("{name}_misalignment"), &m);
        let s = self.sensors.get_mut(sensor);
        s.displacement = d;
        s.misalignment = m;
    }

    /// The sensor factors of `sensor` that are still in the graph.
    fn factors_of(&self, sensor: SensorId) -> Vec<FactorId> {
        let mut fs: Vec<FactorId> = self.origins.iter().filter(|(_, o)| o.0 == sensor).map(|(f, _)| *f).collect();
        fs.sort_unstable();
        fs
    }

    /// Whether a factor enters the cost: computed from its sensor being enabled and no outlier
    /// rule having taken it out, and written to the solver layer here only.
    fn refresh_activity(&mut self, factor: FactorId) {
        let sensor_enabled = self.sensor_of_factor(factor).is_none_or(|s| self.sensors.get(s).enabled);
        let active = sensor_enabled && !self.outliers.contains(&factor);
        self.factors.set_enabled(factor, active);
    }

    /// An outlier rule takes `factor` out of the cost (or gives it back).
    pub fn set_outlier(&mut self, factor: FactorId, outlier: bool) {
        if !self.factors.factors.contains_key(&factor) {
            return;
        }
        if outlier {
            self.outliers.insert(factor);
        } else {
            self.outliers.remove(&factor);
        }
        self.refresh_activity(factor);
    }

    pub fn is_outlier(&self, factor: FactorId) -> bool {
        self.outliers.contains(&factor)
    }

    /// The factors of enabled sensors with a consensus threshold: (factor, sensor, reading
    /// time, threshold).
    pub fn consensus_factors(&self) -> Vec<(FactorId, SensorId, f64, f64)> {
        let mut edges: Vec<(FactorId, SensorId, f64, f64)> = self
            .origins
            .iter()
            .filter_map(|(&f, &(s, t))| {
                let sensor = self.sensors.get(s);
                Some((f, s, t, sensor.consensus.filter(|_| sensor.enabled)?))
            })
            .collect();
        edges.sort_by_key(|e| e.0);
        edges
    }

    // --- parameters -------------------------------------------------------------------------

    pub fn add_parameter(&mut self, name: &str, variable: Variable) -> VarId {
        let id = self.factors.add_variable(variable);
        self.parameters.add_constant(name, id);
        id
    }

    /// The user adds a parameter that stood at its nominal value: it takes the given value and
    /// fixed flag, and keeps its variable (edges already attached keep reading it).
    pub fn enable_placeholder(&mut self, name: &str, value: Vec<f64>, fixed: bool) {
        self.parameters.clear_placeholder(name);
        let id = self.parameters.constant(name).expect("a placeholder is a constant");
        self.edit_variable(id, |v| {
            v.value = value;
            v.fixed = fixed;
        });
    }

    /// Let parameter name `alias` denote what `target` denotes (sharing).
    pub fn alias_parameter(&mut self, alias: &str, target: &str) {
        self.parameters.alias(alias, target);
    }

    /// Make `name` a time-varying parameter (replacing a constant of that name, not in use).
    pub fn add_time_varying(&mut self, name: &str, parameter: TimeVaryingParameter) {
        self.parameters.add_time_varying(name, parameter);
    }

    /// Set a parameter's value and, if given, its fixed flag (every sample, and the initial
    /// value, if time-varying).
    pub fn set_parameter(&mut self, name: &str, value: &[f64], fixed: Option<bool>) {
        for id in self.parameters.variables(name) {
            self.edit_variable(id, |v| {
                v.value = value.to_vec();
                if let Some(f) = fixed {
                    v.fixed = f;
                }
            });
        }
        if let Some(p) = self.parameters.time_varying_mut(name) {
            p.initial = value.to_vec();
            if let Some(f) = fixed {
                p.fixed = f;
            }
        }
    }

    pub fn set_parameter_fixed(&mut self, name: &str, fixed: bool) {
        for id in self.parameters.variables(name) {
            self.edit_variable(id, |v| v.fixed = fixed);
        }
        if let Some(p) = self.parameters.time_varying_mut(name) {
            p.fixed = fixed;
        }
    }

    /// A user's change of a variable: remembered, so that a solve running meanwhile does not
    /// write its older estimate over it.
    /// What a variable stands for, in the user's terms (for error messages).
    pub fn describe_variable(&self, id: VarId) -> String {
        if let Some((t, _)) = self.timeline.iter().find(|&(_, v)| v == id) {
            return format!("the pose at t={t}");
        }
        match self.parameters.owner_of(id) {
            Some((name, None)) => format!("parameter '{name}'"),
            Some((name, Some(t))) => format!("parameter '{name}' (its sample at t={t})"),
            None => format!("variable {id}"),
        }
    }

    fn edit_variable(&mut self, id: VarId, edit: impl FnOnce(&mut Variable)) {
        edit(self.factors.variable_mut(id));
        self.user_edits.insert(id);
    }

    /// Whether any factor reads the parameter `name` (one of its samples, if time-varying).
    pub fn parameter_in_use(&self, name: &str) -> bool {
        let ids: BTreeSet<VarId> = self.parameters.variables(name).into_iter().collect();
        !ids.is_empty() && self.factors.factors.values().any(|e| e.factor.variables().iter().any(|v| ids.contains(v)))
    }

    /// Names of the parameters a reading of `sensor` needs that do not exist yet and that its
    /// first reading cannot initialize.
    pub fn missing_parameters(&self, sensor: SensorId) -> Vec<String> {
        let s = self.sensors.get(sensor);
        // the sensor's parameter names are in the spec's order (checked on every reading:
        // nothing is formatted or allocated when none is missing)
        s.spec()
            .parameters
            .iter()
            .zip(s.parameter_names())
            .filter(|(p, n)| !p.from_first_reading && !self.parameters.contains(n))
            .map(|(_, n)| n.clone())
            .collect()
    }

    /// Whether `name` is a sensor's own displacement or misalignment still at its default (fixed
    /// zero / identity), which the user may replace.
    pub fn is_default_placement(&self, name: &str) -> bool {
        self.sensors.iter().any(|s| {
            (name == format!("{}_displacement", s.name) || name == format!("{}_misalignment", s.name))
                && self.parameters.constant(name).is_some_and(|id| {
                    let v = self.factors.variable(id);
                    v.fixed && v.value == v.domain.identity()
                })
        })
    }

    /// Add a prior `e = b(t) ⊟ value` on parameter `name` (at `t`, if time-varying).
    pub fn add_parameter_prior(&mut self, name: &str, t: f64, value: Vec<f64>, whitener: Whitener) -> FactorId {
        let (slot, ids) = self.parameters.slot(name, t, &mut self.factors).expect("parameter names are checked");
        let residual = PriorResidual { domain: slot.domain, prior: value, weights: slot.weights };
        self.factors.add_factor(Box::new(AutoDiffFactor::new(residual, ids, whitener)))
    }

    /// Add a prior on the pose node nearest to `t`; returns that node's time.
    pub fn add_pose_prior(&mut self, t: f64, value: Vec<f64>, whitener: Whitener) -> f64 {
        let (tp, id) = self.nearest_pose(t);
        let residual = PriorResidual { domain: Domain::SE3, prior: value, weights: vec![1.0] };
        self.factors.add_factor(Box::new(AutoDiffFactor::new(residual, vec![id], whitener)));
        tp
    }

    // --- the estimate cycle -----------------------------------------------------------------

    /// Start of an estimate: attach the waiting readings whose poses now exist, then slide the
    /// window (marginalize what left it), and forget which values the user had edited.
    pub fn prepare_estimate(&mut self) {
        self.attach_pending();
        self.slide_window();
        self.user_edits.clear();
    }

    /// The newest pose, against which the solution will be written back.
    pub fn snapshot_anchor(&self) -> SnapshotAnchor {
        let (t, id) = self.newest();
        SnapshotAnchor { t, pose: self.factors.variable(id).value.clone() }
    }

    /// End of an estimate: the estimates of `solved` are written back to the variables that still
    /// exist, are free in both and were not changed by the user during the solve; then the poses
    /// that arrived during the solve (after `anchor`) are moved with the solved newest pose:
    /// `x ← X_solved X_before⁻¹ x`, which keeps their motion relative to it.
    pub fn apply_solution(&mut self, solved: &FactorGraph, anchor: &SnapshotAnchor) {
        let skip = std::mem::take(&mut self.user_edits);
        self.factors.update_values_from(solved, &skip);
        let Some(id) = self.timeline.at(anchor.t) else { return };
        let solved_newest = self.factors.variable(id).value.clone();
        let correction = Domain::SE3.compose(&solved_newest, &Domain::SE3.inverse(&anchor.pose));
        let later: Vec<VarId> = self.timeline.after(anchor.t).map(|n| n.1).collect();
        for id in later {
            let var = self.factors.variable_mut(id);
            if !var.fixed {
                let mut moved = Domain::SE3.compose(&correction, &var.value);
                Domain::SE3.renormalize(&mut moved);
                var.value = moved;
            }
        }
    }
}
