//! The pose timeline: pose nodes by timestamp, and which of them a reading at time t needs.
//!
//! By the sensor's order (the paper's section 5):
//!
//! * order 0: the node nearest to t (the earlier one on a tie);
//! * order 1: the interval `(t_{k−1}, t_k]` that contains t (the first interval if t is at or
//!   before the first node);
//! * order 2: the node nearest to t with its two neighbours (the first three nodes if it is the
//!   first);
//! * exact timing: the two nodes that bracket t.
//!
//! A reading after the newest node needs a node that does not exist yet.

use std::collections::BTreeMap;
use std::ops::Bound::{Excluded, Unbounded};

use super::time::Time;
use crate::solve::VarId;

/// A pose node: its time and its variable.
pub type Node = (f64, VarId);

pub struct Timeline {
    nodes: BTreeMap<Time, VarId>,
}

impl Timeline {
    /// A timeline with its first node.
    pub fn new(t0: f64, first: VarId) -> Self {
        Self { nodes: BTreeMap::from([(Time(t0), first)]) }
    }

    pub fn insert(&mut self, t: f64, id: VarId) {
        self.nodes.insert(Time(t), id);
    }

    pub fn remove(&mut self, t: f64) -> Option<VarId> {
        self.nodes.remove(&Time(t))
    }

    /// Take out the nodes before `t`, oldest first.
    pub fn split_off_before(&mut self, t: f64) -> Vec<Node> {
        let kept = self.nodes.split_off(&Time(t));
        let old = std::mem::replace(&mut self.nodes, kept);
        old.into_iter().map(|(k, v)| (k.0, v)).collect()
    }

    pub fn newest(&self) -> Node {
        let (t, id) = self.nodes.iter().next_back().expect("the timeline always has a node");
        (t.0, *id)
    }

    pub fn first(&self) -> Node {
        let (t, id) = self.nodes.iter().next().expect("the timeline always has a node");
        (t.0, *id)
    }

    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    pub fn at(&self, t: f64) -> Option<VarId> {
        self.nodes.get(&Time(t)).copied()
    }

    /// Every node, oldest first.
    pub fn iter(&self) -> impl DoubleEndedIterator<Item = Node> + '_ {
        self.nodes.iter().map(|(t, id)| (t.0, *id))
    }

    /// The nodes after `t`, oldest first.
    pub fn after(&self, t: f64) -> impl Iterator<Item = Node> + '_ {
        self.nodes.range((Excluded(Time(t)), Unbounded)).map(|(t, id)| (t.0, *id))
    }

    fn before(&self, t: f64) -> Option<Node> {
        self.nodes.range(..Time(t)).next_back().map(|(t, id)| (t.0, *id))
    }

    fn at_or_after(&self, t: f64) -> Option<Node> {
        self.nodes.range(Time(t)..).next().map(|(t, id)| (t.0, *id))
    }

    /// The nodes `t_a < t ≤ t_b` around `t`, if `t` is inside the timeline.
    pub fn bracket(&self, t: f64) -> Option<(Node, Node)> {
        let b = self.at_or_after(t)?;
        let a = self.before(t)?;
        Some((a, b))
    }

    /// The node nearest to `t` (the earlier one on a tie), for `t` ≤ the newest node.
    pub fn nearest(&self, t: f64) -> Option<Node> {
        let at_or_after = self.at_or_after(t)?;
        Some(match self.before(t) {
            Some(b) if t - b.0 <= at_or_after.0 - t => b,
            _ => at_or_after,
        })
    }

    /// The nodes a reading of derivative order `order` (0, 1, 2) at `t` needs, if they all exist.
    pub fn nodes_for(&self, order: usize, t: f64) -> Option<Vec<Node>> {
        if t > self.newest().0 {
            return None;
        }
        let at_or_after = self.at_or_after(t)?;
        let next = |from: f64| self.after(from).next();
        match order {
            0 => Some(vec![self.nearest(t)?]),
            1 => match self.before(t) {
                Some(b) => Some(vec![b, at_or_after]),
                None => Some(vec![at_or_after, next(at_or_after.0)?]),
            },
            2 => {
                let nearest = self.nearest(t)?;
                let centre = match self.before(nearest.0) {
                    Some(_) => nearest,
                    None => next(nearest.0)?,
                };
                Some(vec![self.before(centre.0)?, centre, next(centre.0)?])
            }
            _ => unreachable!("sensor orders are 0, 1 or 2"),
        }
    }
}
