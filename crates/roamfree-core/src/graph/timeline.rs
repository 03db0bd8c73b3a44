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

use std::cmp::Ordering;
use std::collections::VecDeque;

use crate::solve::VarId;

/// A pose node: its time and its variable.
pub type Node = (f64, VarId);

/// The nodes in time order. Poses are created newest last and leave oldest first (the window's
/// slide), so a deque kept sorted serves every query with one binary search over contiguous
/// memory, where a tree would walk several levels of pointers per query.
pub struct Timeline {
    nodes: VecDeque<Node>,
}

/// Whether `a` is strictly before `b`, in the total order of the timestamps (which are finite).
fn earlier(a: f64, b: f64) -> bool {
    a.total_cmp(&b) == Ordering::Less
}

impl Timeline {
    /// A timeline with its first node.
    pub fn new(t0: f64, first: VarId) -> Self {
        Self { nodes: VecDeque::from([(t0, first)]) }
    }

    /// Index of the first node at or after `t`.
    fn lower_bound(&self, t: f64) -> usize {
        self.nodes.partition_point(|n| earlier(n.0, t))
    }

    /// `Ok` with the index of the node at exactly `t`, or `Err` with where it would go (the
    /// times are distinct, so the search is exact).
    fn search(&self, t: f64) -> Result<usize, usize> {
        self.nodes.binary_search_by(|n| n.0.total_cmp(&t))
    }

    /// Add a node at `t` (replacing the node at exactly `t`, if any). The newest position is
    /// the one of every new pose, and costs no move.
    pub fn insert(&mut self, t: f64, id: VarId) {
        if self.nodes.back().is_none_or(|newest| earlier(newest.0, t)) {
            self.nodes.push_back((t, id));
            return;
        }
        match self.search(t) {
            Ok(i) => self.nodes[i].1 = id,
            Err(i) => self.nodes.insert(i, (t, id)),
        }
    }

    pub fn remove(&mut self, t: f64) -> Option<VarId> {
        self.nodes.remove(self.search(t).ok()?).map(|n| n.1)
    }

    /// Take out the nodes before `t`, oldest first.
    pub fn split_off_before(&mut self, t: f64) -> Vec<Node> {
        let count = self.lower_bound(t);
        self.nodes.drain(..count).collect()
    }

    pub fn newest(&self) -> Node {
        *self.nodes.back().expect("the timeline always has a node")
    }

    pub fn first(&self) -> Node {
        *self.nodes.front().expect("the timeline always has a node")
    }

    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    pub fn at(&self, t: f64) -> Option<VarId> {
        self.search(t).ok().map(|i| self.nodes[i].1)
    }

    /// Every node, oldest first.
    pub fn iter(&self) -> impl DoubleEndedIterator<Item = Node> + '_ {
        self.nodes.iter().copied()
    }

    /// The nodes after `t`, oldest first.
    pub fn after(&self, t: f64) -> impl Iterator<Item = Node> + '_ {
        let i = self.nodes.partition_point(|n| n.0.total_cmp(&t) != Ordering::Greater);
        self.nodes.range(i..).copied()
    }

    /// The nodes `t_a < t ≤ t_b` around `t`, if `t` is inside the timeline.
    pub fn bracket(&self, t: f64) -> Option<(Node, Node)> {
        let i = self.lower_bound(t);
        Some((*self.nodes.get(i.checked_sub(1)?)?, *self.nodes.get(i)?))
    }

    /// Index of the node nearest to `t` (the earlier one on a tie), given the index `i` of the
    /// first node at or after `t` (which exists).
    fn nearest_index(&self, t: f64, i: usize) -> usize {
        match i.checked_sub(1) {
            Some(b) if t - self.nodes[b].0 <= self.nodes[i].0 - t => b,
            _ => i,
        }
    }

    /// The node nearest to `t` (the earlier one on a tie), for `t` ≤ the newest node.
    pub fn nearest(&self, t: f64) -> Option<Node> {
        let i = self.lower_bound(t);
        self.nodes.get(i)?;
        Some(self.nodes[self.nearest_index(t, i)])
    }

    /// The nodes a reading of derivative order `order` (0, 1, 2) at `t` needs, if they all exist.
    pub fn nodes_for(&self, order: usize, t: f64) -> Option<Vec<Node>> {
        if t > self.newest().0 {
            return None;
        }
        let i = self.lower_bound(t);
        self.nodes.get(i)?;
        let node = |k: usize| self.nodes.get(k).copied();
        match order {
            0 => Some(vec![self.nodes[self.nearest_index(t, i)]]),
            1 => match i.checked_sub(1) {
                Some(b) => Some(vec![self.nodes[b], self.nodes[i]]),
                None => Some(vec![self.nodes[i], node(i + 1)?]),
            },
            2 => {
                let nearest = self.nearest_index(t, i);
                let centre = nearest.max(1);
                Some(vec![self.nodes[centre - 1], node(centre)?, node(centre + 1)?])
            }
            _ => unreachable!("sensor orders are 0, 1 or 2"),
        }
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    /// The rules of the module's top comment, by brute force over a sorted list.
    fn reference(nodes: &[Node], order: usize, t: f64) -> Option<Vec<Node>> {
        if t > nodes.last()?.0 {
            return None;
        }
        let nearest = (0..nodes.len()).min_by(|&a, &b| (nodes[a].0 - t).abs().total_cmp(&(nodes[b].0 - t).abs()))?;
        match order {
            0 => Some(vec![nodes[nearest]]),
            1 => {
                let k = (1..nodes.len()).find(|&k| nodes[k - 1].0 < t && t <= nodes[k].0).unwrap_or(1);
                Some(vec![nodes[k - 1], *nodes.get(k)?])
            }
            _ => {
                let centre = nearest.max(1);
                Some(vec![nodes[centre - 1], *nodes.get(centre)?, *nodes.get(centre + 1)?])
            }
        }
    }

    fn timeline(times: &[f64]) -> (Timeline, Vec<Node>) {
        let nodes: Vec<Node> = times.iter().enumerate().map(|(k, &t)| (t, k as VarId)).collect();
        let mut timeline = Timeline::new(nodes[0].0, nodes[0].1);
        for &(t, id) in &nodes[1..] {
            timeline.insert(t, id);
        }
        (timeline, nodes)
    }

    proptest! {
        /// Every order's nodes equal the brute-force reading of the rules, at query times
        /// before, between, on and after the nodes (integer times: ties and exact hits happen).
        #[test]
        fn nodes_for_follows_the_rules(
            steps in prop::collection::vec(1u32..4, 1..12),
            queries in prop::collection::vec(-2i32..40, 1..20),
        ) {
            let times: Vec<f64> = steps.iter().scan(0.0, |t, &d| { *t += f64::from(d); Some(*t) }).collect();
            let (timeline, nodes) = timeline(&times);
            for q in queries {
                let t = f64::from(q) * 0.5;
                for order in 0..3 {
                    prop_assert_eq!(timeline.nodes_for(order, t), reference(&nodes, order, t), "order {} at t={}", order, t);
                }
                let bracket = (1..nodes.len()).find(|&k| nodes[k - 1].0 < t && t <= nodes[k].0).map(|k| (nodes[k - 1], nodes[k]));
                prop_assert_eq!(timeline.bracket(t), bracket);
                prop_assert_eq!(timeline.at(t), nodes.iter().find(|n| n.0 == t).map(|n| n.1));
                let after: Vec<Node> = nodes.iter().copied().filter(|n| n.0 > t).collect();
                prop_assert_eq!(timeline.after(t).collect::<Vec<_>>(), after);
            }
        }

        /// Inserted in any order, with repeated times (the later insert replaces the node) and
        /// both zeros, the timeline holds what a map ordered by `total_cmp` holds, and
        /// answers `at`, `after` and `bracket` as its ordered scans do.
        #[test]
        fn any_insertion_order_keeps_the_nodes_sorted(
            times in prop::collection::vec(prop_oneof![(-4i32..8).prop_map(|k| f64::from(k) * 0.5), Just(-0.0)], 1..16),
            queries in prop::collection::vec(prop_oneof![(-6i32..10).prop_map(|k| f64::from(k) * 0.25), Just(-0.0)], 1..8),
        ) {
            let key = |t: f64| t.to_bits() as i64 ^ (((t.to_bits() as i64) >> 63) as u64 >> 1) as i64;
            let mut reference = std::collections::BTreeMap::new();
            let mut timeline = Timeline::new(times[0], 0);
            reference.insert(key(times[0]), (times[0], 0));
            for (k, &t) in times.iter().enumerate().skip(1) {
                timeline.insert(t, k);
                reference.insert(key(t), (t, k));
            }
            let sorted: Vec<Node> = reference.values().copied().collect();
            let held: Vec<Node> = timeline.iter().collect();
            prop_assert_eq!(held.len(), sorted.len());
            for (a, b) in held.iter().zip(&sorted) {
                prop_assert_eq!((a.0.to_bits(), a.1), (b.0.to_bits(), b.1));
            }
            for t in queries {
                let at = sorted.iter().find(|n| n.0.to_bits() == t.to_bits()).map(|n| n.1);
                prop_assert_eq!(timeline.at(t), at);
                let after: Vec<VarId> = sorted.iter().filter(|n| key(n.0) > key(t)).map(|n| n.1).collect();
                prop_assert_eq!(timeline.after(t).map(|n| n.1).collect::<Vec<_>>(), after);
                let (before, from): (Vec<Node>, Vec<Node>) = sorted.iter().partition(|n| key(n.0) < key(t));
                let bracket = before.last().zip(from.first()).map(|(a, b)| (a.1, b.1));
                prop_assert_eq!(timeline.bracket(t).map(|(a, b)| (a.1, b.1)), bracket);
            }
        }

        /// Splitting off the old nodes and taking back the newest leave the rest in order.
        #[test]
        fn split_and_remove_keep_the_rest(steps in prop::collection::vec(1u32..4, 2..12), cut in 0i32..40) {
            let times: Vec<f64> = steps.iter().scan(0.0, |t, &d| { *t += f64::from(d); Some(*t) }).collect();
            let (mut timeline, nodes) = timeline(&times);
            let newest = *nodes.last().unwrap();
            prop_assert_eq!(timeline.remove(newest.0), Some(newest.1));
            prop_assert_eq!(timeline.remove(newest.0), None);
            let cut = f64::from(cut) * 0.5;
            let old = timeline.split_off_before(cut);
            let kept = &nodes[..nodes.len() - 1];
            prop_assert_eq!(old, kept.iter().copied().filter(|n| n.0 < cut).collect::<Vec<_>>());
            prop_assert_eq!(timeline.iter().collect::<Vec<_>>(), kept.iter().copied().filter(|n| n.0 >= cut).collect::<Vec<_>>());
        }
    }
}
