//! Actuator set-points of kinematic sensors (the paper's section 3.3).
//!
//! A kinematic sensor usually reads a quantity the robot is driven by (wheel speeds, speed and
//! steering): the controller's set-point `u(t)` for it is known before the reading that
//! measures its effect. A set-point given at `t` holds from `t` until the next one (piecewise
//! constant), and predicts the motion after `t` in place of the reading that has not arrived.
//!
//! Memory is bounded: only the set-points that can still matter are kept, i.e. those after the
//! newest pose and the one in force at the newest pose (the latest at or before it). Prediction
//! never starts before the newest pose, so nothing older can be used again.

use std::collections::BTreeMap;
use std::ops::Bound::Excluded;

use super::Time;

#[derive(Clone, Debug, Default)]
pub struct SetPoints {
    by_time: BTreeMap<Time, Vec<f64>>,
}

impl SetPoints {
    /// Store `u` from `t` on (a second set-point at the same `t` replaces the first).
    pub fn insert(&mut self, t: f64, u: Vec<f64>) {
        self.by_time.insert(Time(t), u);
    }

    /// The set-point in force at `t`: the latest at or before it.
    pub fn in_force_at(&self, t: f64) -> Option<(f64, &[f64])> {
        self.by_time.range(..=Time(t)).next_back().map(|(t, u)| (t.0, u.as_slice()))
    }

    /// Times of the set-points strictly between `from` and `to`, in order.
    pub fn changes_between(&self, from: f64, to: f64) -> Vec<f64> {
        if to <= from {
            return Vec::new();
        }
        self.by_time.range((Excluded(Time(from)), Excluded(Time(to)))).map(|(t, _)| t.0).collect()
    }

    /// Drop what can no longer matter once the newest pose is at `newest`: every set-point at
    /// or before it except the one in force there.
    pub fn forget_before(&mut self, newest: f64) {
        let Some((in_force, _)) = self.in_force_at(newest) else { return };
        self.by_time = self.by_time.split_off(&Time(in_force));
    }

    pub fn len(&self) -> usize {
        self.by_time.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_time.is_empty()
    }
}
