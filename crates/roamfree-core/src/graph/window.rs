//! The fixed-lag window: keep the last `lag` seconds of poses; marginalize older ones, and the
//! samples of time-varying parameters no reading in the window can reach, into a linear prior on
//! what they were connected to (see [`crate::solve::marginalize`]); reject the waiting readings
//! that fell out of it. Runs at the start of an estimate ([`PoseGraph::prepare_estimate`]).
//! A pose that reads a parameter not yet determined waits outside the window before it is
//! marginalized ([`super::deferred`]).

use std::collections::BTreeSet;

use super::attach::Reading;
use super::outcome::{Outcome, RejectReason};
use super::PoseGraph;
use crate::solve::{marginalize, marginalize_keeping_first_estimates, Marginalization, VarId};

/// The window's length, where it starts, and what left it.
pub(super) struct Window {
    /// Length (s); `None`: batch, keep everything.
    pub(super) lag: Option<f64>,
    /// Readings before this are rejected.
    pub(super) start: f64,
    /// Marginalized poses (their last estimate), if kept.
    pub(super) history: Option<Vec<(f64, Vec<f64>)>>,
    pub(super) marginalizations: usize,
    /// Whether the last update's solve stopped by a stop rule (not at its iteration cap).
    pub(super) last_update_converged: bool,
    /// What the last slide did.
    pub(super) last_slide: Slide,
    /// Whether the variables a marginal prior reaches keep their first estimate for the
    /// Jacobians of every factor on them ([`crate::solve::marginalize`]).
    pub(super) first_estimate_jacobians: bool,
}

/// What the slide at the start of an estimate did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Slide {
    /// Poses marginalized.
    pub marginalized_poses: usize,
    /// The slide was held back: the update before ran out of its iteration budget.
    pub postponed: bool,
    /// Poses were marginalized although the update before ran out of its budget (the window
    /// had stretched to [`MAX_STRETCH`] times its length).
    pub unconverged: bool,
}

/// How far (× the lag) the window may stretch while its slide waits for a converged update.
pub const MAX_STRETCH: f64 = 2.0;

/// Poses marginalized together in one slide: a slide that removes more does it in groups of
/// this many, oldest first.
pub const MARGINALIZATION_GROUP: usize = 10;

/// First-estimate Jacobians by default (see [`PoseGraph::set_first_estimate_jacobians`]).
pub const DEFAULT_FIRST_ESTIMATE_JACOBIANS: bool = false;

impl Default for Window {
    fn default() -> Self {
        Self {
            lag: None,
            start: f64::NEG_INFINITY,
            history: Some(Vec::new()),
            marginalizations: 0,
            last_update_converged: true,
            last_slide: Slide::default(),
            first_estimate_jacobians: DEFAULT_FIRST_ESTIMATE_JACOBIANS,
        }
    }
}

impl PoseGraph {
    /// Keep only the last `lag` seconds of poses (marginalizing older ones); `None`: batch.
    pub fn set_window(&mut self, lag: Option<f64>) {
        self.window.lag = lag;
    }

    /// Whether the factors touching a marginal prior's variables take their Jacobians at the
    /// estimate the prior was linearized at (first-estimate Jacobians,
    /// [`crate::solve::marginalize`]). Applies to the marginalizations from now on; turned off, the
    /// first estimates kept so far are dropped.
    pub fn set_first_estimate_jacobians(&mut self, on: bool) {
        self.window.first_estimate_jacobians = on;
        if !on {
            self.factors.first_estimates.clear();
        }
    }

    pub fn first_estimate_jacobians(&self) -> bool {
        self.window.first_estimate_jacobians
    }

    pub fn window_length(&self) -> Option<f64> {
        self.window.lag
    }

    /// Whether poses that leave the window are kept (their last estimate) for
    /// [`Self::full_trajectory`], or dropped so that memory does not grow with the log.
    pub fn set_keep_history(&mut self, keep: bool) {
        self.window.history = keep.then(Vec::new);
    }

    /// Start of the window: readings before it are rejected.
    pub fn window_start(&self) -> f64 {
        self.window.start
    }

    pub fn marginalizations(&self) -> usize {
        self.window.marginalizations
    }

    /// What the slide at the start of the last estimate did.
    pub fn last_slide(&self) -> Slide {
        self.window.last_slide
    }

    /// Record whether the update just solved converged (stopped by a stop rule rather than its
    /// iteration cap): the next slide marginalizes only after a converged one.
    pub fn set_last_update_converged(&mut self, converged: bool) {
        self.window.last_update_converged = converged;
    }

    /// Marginalized poses (if kept) and the deferred ones, then the poses in the window, oldest
    /// first.
    pub fn full_trajectory(&self) -> (Vec<f64>, Vec<Vec<f64>>) {
        let mut old: Vec<(f64, Vec<f64>)> = self.window.history.iter().flatten().cloned().collect();
        if self.window.history.is_some() && !self.deferral.poses.is_empty() {
            old.extend(self.deferral.poses.iter().map(|&(t, id)| (t, self.factors.variable(id).value.clone())));
            old.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        let (mut t, mut x): (Vec<f64>, Vec<Vec<f64>>) = old.into_iter().unzip();
        let (tw, xw) = self.trajectory();
        t.extend(tw);
        x.extend(xw);
        (t, x)
    }

    /// Slide the window to end at the newest pose: marginalize the poses older than
    /// `newest − lag` and the samples no reading in the window can reach; reject the waiting
    /// readings that fell out of it.
    ///
    /// The slide waits while the update before it ran out of its iteration budget (its poses'
    /// estimates have not converged, and a marginal prior would freeze them), unless the window
    /// has stretched to [`MAX_STRETCH`] × `lag`: then it slides and says so ([`Slide`]).
    pub(super) fn slide_window(&mut self) -> Option<Marginalization> {
        self.window.last_slide = Slide::default();
        let lag = self.window.lag?;
        let start = self.newest().0 - lag;
        if start <= self.window.start {
            return None;
        }
        if !self.window.last_update_converged {
            if self.newest().0 - self.first_time() < MAX_STRETCH * lag {
                self.window.last_slide.postponed = true;
                return None;
            }
            self.window.last_slide.unconverged = true;
        }
        self.window.start = start;
        let leaving = self.timeline.split_off_before(start);
        let old_nodes = self.poses_to_marginalize(leaving);
        self.window.last_slide.marginalized_poses = old_nodes.len();
        let samples = self.parameters.split_off_samples_before(start);
        if let Some(history) = &mut self.window.history {
            for &(t, id) in &old_nodes {
                // a deferred pose is older than some already kept: insert it in time order
                let at = history.partition_point(|h| h.0 <= t);
                history.insert(at, (t, self.factors.variable(id).value.clone()));
            }
        }
        for reading in std::mem::take(&mut self.pending) {
            if self.outside_window(&reading) {
                let outcome = Outcome::Rejected(RejectReason::OlderThanWindow);
                self.sensors.get_mut(reading.sensor).counts.resolve_waiting(&outcome);
            } else {
                self.pending.push(reading);
            }
        }
        if old_nodes.is_empty() && samples.is_empty() {
            return None;
        }
        // oldest first, a few poses at a time (the samples with the last few): eliminating
        // them one group after the other gives the same prior as all at once (the Schur
        // complement of a chain of eliminations), while the dense elimination of each group
        // stays small; all at once, the 100 poses of a window that had stretched took 0.25 s
        let mut poses: Vec<(f64, VarId)> = old_nodes;
        poses.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut groups: Vec<BTreeSet<VarId>> =
            poses.chunks(MARGINALIZATION_GROUP).map(|g| g.iter().map(|p| p.1).collect()).collect();
        match groups.last_mut() {
            Some(last) => last.extend(samples),
            None => groups.push(samples),
        }
        let mut report = Marginalization::default();
        for group in &groups {
            let mut step = if self.window.first_estimate_jacobians {
                marginalize_keeping_first_estimates(&mut self.factors, group)
            } else {
                marginalize(&mut self.factors, group)
            };
            // the counts and removed factors of every group, the rest of the last one
            let mut removed_factors = std::mem::take(&mut report.removed_factors);
            removed_factors.append(&mut step.removed_factors);
            report = Marginalization {
                removed_variables: report.removed_variables + step.removed_variables,
                removed_factors,
                ..step
            };
        }
        for factor in &report.removed_factors {
            self.origins.remove(factor);
            self.outliers.remove(factor);
        }
        self.window.marginalizations += 1;
        Some(report)
    }

    /// Whether a reading needs a pose the window has already marginalized.
    pub(super) fn outside_window(&self, reading: &Reading) -> bool {
        if self.window.start == f64::NEG_INFINITY {
            return false;
        }
        let first = self.first_time();
        let t = reading.t;
        let order = self.sensors.get(reading.sensor).spec().order.derivatives();
        let previous_out = reading.previous_t().is_some_and(|p| p < self.window.start);
        t < self.window.start
            || previous_out
            // its interval, or its centre's predecessor, started before the first pose left
            || (order == 1 && t <= first)
            || (order == 2 && self.timeline.nodes_for(0, t).is_some_and(|centre| centre[0].0 == first))
    }
}
