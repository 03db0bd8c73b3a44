//! The configured sensors: a logical sensor model under a user's name, with its placement,
//! run-time switches (enabled, gate, consensus, exact timing, robust kernel) and the totals of
//! what became of its readings.

use std::collections::HashMap;

use super::controls::SetPoints;
use super::outcome::SensorCounts;
use crate::sensors::{Order, SensorKindRef, SensorSpec};
use crate::solve::{RobustKernel, WhitenerCache};

/// Index of a configured sensor.
pub type SensorId = usize;

/// A configured sensor.
pub struct Sensor {
    pub(super) name: String,
    pub(super) kind: SensorKindRef,
    pub(super) master: bool,
    /// Names of the parameters that place it (its own, or another sensor's when shared).
    pub(super) displacement: String,
    pub(super) misalignment: String,
    /// Names of its own calibration parameters, in the order of its spec.
    pub(super) parameters: Vec<String>,
    /// Name of its latency parameter, `<name>_delay` (which exists only if the user adds it).
    pub(super) delay: String,
    /// Standard deviations of the kinematic constraints its error appends.
    pub(super) constraint_std: Vec<f64>,
    /// A disabled sensor's edges (existing and new) stay in the graph but not in the cost.
    pub(super) enabled: bool,
    /// Mahalanobis gate on new readings (a chi-square quantile of the reading's dimension).
    pub(super) gate: Option<f64>,
    /// Consensus threshold on an edge's squared whitened residual per dimension after a solve.
    pub(super) consensus: Option<f64>,
    /// Order-0 readings evaluated at their own timestamp (less `<sensor>_delay`) by
    /// interpolation between the bracketing poses, instead of at the nearest pose.
    pub(super) interpolate: bool,
    /// Robust kernel of every edge of this sensor.
    pub(super) robust: Option<RobustKernel>,
    pub(super) counts: SensorCounts,
    /// Actuator set-points (kinematic sensors only).
    pub(super) set_points: SetPoints,
    /// Time of the previous reading, for a relative sensor.
    pub(super) last_relative_time: Option<f64>,
    /// The whitener of its last reading's covariance (readings usually repeat it).
    pub(super) whitener_cache: WhitenerCache,
}

impl Sensor {
    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn kind(&self) -> &SensorKindRef {
        &self.kind
    }

    pub fn spec(&self) -> &SensorSpec {
        self.kind.spec()
    }

    pub fn is_master(&self) -> bool {
        self.master
    }

    pub fn displacement(&self) -> &str {
        &self.displacement
    }

    pub fn misalignment(&self) -> &str {
        &self.misalignment
    }

    pub fn constraint_std(&self) -> &[f64] {
        &self.constraint_std
    }

    pub fn is_enabled(&self) -> bool {
        self.enabled
    }

    pub fn gate(&self) -> Option<f64> {
        self.gate
    }

    pub fn consensus(&self) -> Option<f64> {
        self.consensus
    }

    pub fn robust_kernel(&self) -> Option<RobustKernel> {
        self.robust
    }

    pub fn counts(&self) -> &SensorCounts {
        &self.counts
    }

    pub fn set_points(&self) -> &SetPoints {
        &self.set_points
    }

    /// Names of its own calibration parameters, in the order of its spec.
    pub fn parameter_names(&self) -> &[String] {
        &self.parameters
    }

    /// Whether its order-0 readings are evaluated at their own timestamp; `Some(true)` when
    /// the latency parameter (named `self.delay`) exists and is estimated with them.
    pub(super) fn exact_timing(&self, has_delay: bool) -> Option<bool> {
        let spec = self.spec();
        (spec.order == Order::Pose && (self.interpolate || has_delay)).then_some(has_delay)
    }
}

/// The sensors by id and by name.
#[derive(Default)]
pub struct SensorTable {
    sensors: Vec<Sensor>,
    by_name: HashMap<String, SensorId>,
}

impl SensorTable {
    pub fn id(&self, name: &str) -> Option<SensorId> {
        self.by_name.get(name).copied()
    }

    pub fn get(&self, id: SensorId) -> &Sensor {
        &self.sensors[id]
    }

    pub(super) fn get_mut(&mut self, id: SensorId) -> &mut Sensor {
        &mut self.sensors[id]
    }

    pub fn master(&self) -> Option<SensorId> {
        self.sensors.iter().position(|s| s.master)
    }

    pub fn iter(&self) -> impl Iterator<Item = &Sensor> {
        self.sensors.iter()
    }

    pub fn len(&self) -> usize {
        self.sensors.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sensors.is_empty()
    }

    /// Register a sensor placed by the parameters `<name>_displacement` and `<name>_misalignment`.
    pub(super) fn add(&mut self, name: &str, kind: SensorKindRef, master: bool) -> SensorId {
        let constraint_std = kind.spec().constraint_std.to_vec();
        let parameters = kind.spec().parameters.iter().map(|p| p.name_for(name)).collect();
        self.sensors.push(Sensor {
            name: name.to_string(),
            kind,
            master,
            displacement: format!("{name}_displacement"),
            misalignment: format!("{name}_misalignment"),
            parameters,
            delay: format!("{name}_delay"),
            constraint_std,
            enabled: true,
            gate: None,
            consensus: None,
            interpolate: false,
            robust: None,
            counts: SensorCounts::default(),
            set_points: SetPoints::default(),
            last_relative_time: None,
            whitener_cache: WhitenerCache::default(),
        });
        let id = self.sensors.len() - 1;
        self.by_name.insert(name.to_string(), id);
        id
    }
}
