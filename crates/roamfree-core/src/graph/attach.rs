//! From a validated reading to a factor: route it (master, attach, wait), find the poses its
//! order needs, lay out its variables (poses, placement, calibration parameters, latency) and
//! build its factor through the sensor's model; gate it on its residual at the current
//! estimate.
//!
//! A reading newer than the newest pose, or needing a pose that does not exist yet, waits; the
//! waiting readings are attached at the start of the next estimate ([`PoseGraph::prepare_estimate`]),
//! so that inserting a reading is constant work.
//!
//! A panic while building a factor (a bug in a sensor model) leaves the graph as it was: the
//! pose a master reading created is taken back and a relative sensor's reference restored
//! before the panic goes on to the caller (the binding reports it as an internal error), and a
//! waiting reading whose attachment panics is rejected as [`RejectReason::InternalError`], so
//! that the other waiting readings and every count stay right. What `attach` had created for the
//! reading before the panic stays: samples of a time-varying parameter around its time, or a
//! feature parameter initialized from it — free variables that no factor or count refers to.

use std::panic::{self, AssertUnwindSafe};

use super::outcome::{Outcome, RejectReason};
use super::sensors::SensorId;
use super::timeline::Node;
use super::PoseGraph;
use crate::manifold::Domain;
use crate::sensors::{predict_sensor_state, EdgeLayout, Order, PoseInputs};
use crate::solve::{VarId, Variable, Whitener};

/// A validated reading, ready to become a factor.
#[derive(Clone, Debug)]
pub struct Reading {
    pub sensor: SensorId,
    pub t: f64,
    pub z: Vec<f64>,
    /// Whitener of the reading's error covariance.
    pub whitener: Whitener,
    /// For a relative sensor: the time of its previous reading (set by the graph).
    previous_t: Option<f64>,
}

impl Reading {
    pub fn new(sensor: SensorId, t: f64, z: Vec<f64>, whitener: Whitener) -> Self {
        Self { sensor, t, z, whitener, previous_t: None }
    }

    /// For a relative sensor: the time of its previous reading.
    pub fn previous_t(&self) -> Option<f64> {
        self.previous_t
    }
}

impl PoseGraph {
    /// Route a validated reading: create a pose (master), attach, or keep it waiting.
    pub fn add_reading(&mut self, reading: Reading) -> Outcome {
        let sensor = reading.sensor;
        let reference = self.sensors.get(sensor).last_relative_time;
        let outcome = match panic::catch_unwind(AssertUnwindSafe(|| self.route(reading))) {
            Ok(outcome) => outcome,
            Err(payload) => {
                // the reading is not counted, so it must not have moved the reference either
                self.sensors.get_mut(sensor).last_relative_time = reference;
                panic::resume_unwind(payload)
            }
        };
        self.sensors.get_mut(sensor).counts.record(&outcome);
        outcome
    }

    fn route(&mut self, mut reading: Reading) -> Outcome {
        let sensor = reading.sensor;
        let relative = self.sensors.get(sensor).spec().order == Order::Relative;
        if self.too_far_ahead(reading.t) {
            return Outcome::Rejected(RejectReason::TooFarAhead);
        }
        if relative {
            reading.previous_t = self.sensors.get_mut(sensor).last_relative_time.replace(reading.t);
        }
        if self.outside_window(&reading) {
            Outcome::Rejected(RejectReason::OlderThanWindow)
        } else if relative && reading.previous_t.is_none() {
            Outcome::Rejected(RejectReason::RelativeReference)
        } else if self.sensors.get(sensor).master {
            self.add_master_reading(reading)
        } else {
            self.attach_or_wait(reading)
        }
    }

    /// Whether `t` is further ahead of the newest pose than the maximum time gap.
    fn too_far_ahead(&self, t: f64) -> bool {
        self.max_time_gap.is_some_and(|gap| t - self.newest().0 > gap)
    }

    fn add_master_reading(&mut self, reading: Reading) -> Outcome {
        let (t_newest, newest) = self.newest();
        if reading.t <= t_newest {
            return Outcome::Rejected(RejectReason::MasterNotNewer);
        }
        let from = self.factors.variable(newest).value.clone();
        let guess = self.predict_with(reading.sensor, &reading.z, &from, t_newest, reading.t - t_newest);
        if guess.iter().any(|v| !v.is_finite()) {
            return Outcome::Rejected(RejectReason::NonFiniteResidual);
        }
        let pose = self.factors.add_variable(Variable::new(Domain::SE3, guess, false));
        self.timeline.insert(reading.t, pose);
        let (t, z) = (reading.t, reading.z.clone());
        let attached =
            panic::catch_unwind(AssertUnwindSafe(|| self.attach(reading, vec![(t_newest, newest), (t, pose)])));
        let take_back_pose = |graph: &mut Self| {
            graph.timeline.remove(t);
            graph.factors.remove_variable(pose);
        };
        let outcome = match attached {
            Ok(outcome) => outcome,
            Err(payload) => {
                take_back_pose(self);
                panic::resume_unwind(payload)
            }
        };
        if let Outcome::Rejected(_) = outcome {
            // the pose exists only for this reading: take it back
            take_back_pose(self);
        } else {
            self.last_master_reading = Some(z);
            for id in 0..self.sensors.len() {
                self.sensors.get_mut(id).set_points.forget_before(t);
            }
        }
        outcome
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

    /// Attach the waiting readings whose poses now exist.
    pub(super) fn attach_pending(&mut self) {
        let pending = std::mem::take(&mut self.pending);
        for reading in pending {
            match self.poses_for_reading(&reading) {
                Some(poses) => {
                    let sensor = reading.sensor;
                    // no caller to hand a panic to here: the reading is rejected for it (the
                    // panic hook has printed what went wrong) and the others still attach
                    let outcome = panic::catch_unwind(AssertUnwindSafe(|| self.attach(reading, poses)))
                        .unwrap_or(Outcome::Rejected(RejectReason::InternalError));
                    self.sensors.get_mut(sensor).counts.resolve_waiting(&outcome);
                }
                None => self.pending.push(reading),
            }
        }
    }

    /// How many readings wait for poses.
    pub fn pending_count(&self) -> usize {
        self.pending.len()
    }

    /// Whether the sensor's readings are timed exactly, and with its latency parameter.
    fn exact_timing(&self, sensor: SensorId) -> Option<bool> {
        let s = self.sensors.get(sensor);
        s.exact_timing(self.parameters.contains(&s.delay))
    }

    /// The poses a reading needs, if they exist: by its order; the bracketing pair for exact
    /// timing; for a relative sensor, the nearest to its previous reading and the nearest to it.
    fn poses_for_reading(&self, reading: &Reading) -> Option<Vec<Node>> {
        let order = self.sensors.get(reading.sensor).spec().order;
        if let Some(with_delay) = self.exact_timing(reading.sensor) {
            let d = if with_delay { self.value_at(&self.sensors.get(reading.sensor).delay, reading.t)[0] } else { 0.0 };
            return self.timeline.nodes_for(1, reading.t - d);
        }
        match (order, reading.previous_t) {
            (Order::Relative, Some(previous)) => {
                let mut ends = self.timeline.nodes_for(0, previous)?;
                ends.extend(self.timeline.nodes_for(0, reading.t)?);
                Some(ends)
            }
            _ => self.timeline.nodes_for(order.derivatives(), reading.t),
        }
    }

    /// Create the parameters of the reading's sensor that do not exist yet and that its model
    /// initializes from a reading (a feature seen for the first time): free, at the value that
    /// makes this reading exact at the current estimate of the sensor's state there.
    fn initialize_from_reading(&mut self, reading: &Reading, poses: &[Node]) {
        let sensor = self.sensors.get(reading.sensor);
        // the sensor's parameter names are in the spec's order: nothing is formatted or
        // allocated per reading when none is missing
        let missing: Vec<(String, String, Domain)> = sensor
            .spec()
            .parameters
            .iter()
            .zip(sensor.parameter_names())
            .filter(|(p, name)| p.from_first_reading && !self.parameters.contains(name))
            .map(|(p, name)| (name.clone(), p.suffix.to_string(), p.domain))
            .collect();
        if missing.is_empty() {
            return;
        }
        let (displacement, misalignment) =
            (self.value_at(sensor.displacement(), reading.t), self.value_at(sensor.misalignment(), reading.t));
        let reference = match poses.len() {
            3 => poses[1],
            n => poses[n - 1],
        };
        let pose = self.factors.variable(reference.1).value.clone();
        let state = predict_sensor_state(&[pose.as_slice()], &[reference.0], &displacement, &misalignment);
        let kind = sensor.kind.clone();
        for (name, suffix, domain) in missing {
            if let Some(value) =
                kind.initial_value(&suffix, &state, &reading.z).filter(|v| v.iter().all(|x| x.is_finite()))
            {
                self.add_parameter(&name, Variable::new(domain, value.clone(), false));
                if let Some(std) = kind.unseen_prior_std(&suffix, &reading.z) {
                    let whitener = Whitener::from_std(&std);
                    self.add_parameter_prior(&name, reading.t, value, whitener);
                }
            }
        }
    }

    fn attach(&mut self, reading: Reading, poses: Vec<Node>) -> Outcome {
        let sensor = self.sensors.get(reading.sensor);
        if sensor.spec().order == Order::Relative && poses[0].1 == poses[1].1 {
            return Outcome::Rejected(RejectReason::RelativeSamePose);
        }
        let kind = sensor.kind.clone();
        self.initialize_from_reading(&reading, &poses);
        let timing = self.exact_timing(reading.sensor);
        let sensor = self.sensors.get(reading.sensor);
        let names = [&sensor.displacement, &sensor.misalignment]
            .into_iter()
            .chain(&sensor.parameters)
            .chain(timing.filter(|&with_delay| with_delay).map(|_| &sensor.delay));
        let mut variables: Vec<VarId> = poses.iter().map(|p| p.1).collect();
        let mut slots = Vec::with_capacity(sensor.parameters.len() + 3);
        for name in names {
            // a parameter its first reading could not initialize (a non-finite inversion) is missing
            let Some((slot, ids)) = self.parameters.slot(name, reading.t, &mut self.factors) else {
                return Outcome::Rejected(RejectReason::NonFiniteResidual);
            };
            variables.extend(ids);
            slots.push(slot);
        }
        let pose_times: Vec<f64> = poses.iter().map(|p| p.0).collect();
        let pose_inputs = match timing {
            Some(with_delay) => {
                PoseInputs::Interpolated { t: reading.t, t_a: pose_times[0], t_b: pose_times[1], with_delay }
            }
            None => PoseInputs::Nodes(pose_times.clone()),
        };
        let layout = EdgeLayout { poses: pose_inputs, slots };
        let factor = kind.factor(reading.z, layout, variables, reading.whitener);
        let distance2 = factor.residual(&self.factors.variables_of(factor.as_ref())).norm_squared();
        if !distance2.is_finite() {
            // samples the slots created for it stay: they are harmless unconstrained variables
            return Outcome::Rejected(RejectReason::NonFiniteResidual);
        }
        let sensor = self.sensors.get(reading.sensor);
        if sensor.gate.is_some_and(|gate| distance2 > gate) {
            return Outcome::Rejected(RejectReason::Gated);
        }
        // a new factor is no outlier: it is active as its sensor is (what `refresh_activity` says)
        let (robust, enabled) = (sensor.robust, sensor.enabled);
        let factor = self.factors.add_factor_with(factor, robust, enabled);
        self.origins.insert(factor, (reading.sensor, reading.t));
        Outcome::Attached { factor, pose_times }
    }
}
