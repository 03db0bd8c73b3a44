//! The supernodes of a Cholesky factorization split between two threads by whole subtrees of
//! the elimination tree.
//!
//! A supernode's columns of `L` are computed from `H` and the columns of its descendants only
//! ([`super::supernodal`]), so two disjoint subtrees can be factorized at the same time, each
//! supernode by the same operations in the same order as on one thread: the factor is the same
//! to the bit. The subtrees' common ancestors (the top of the tree, where the separators and
//! the variables coupled to everything — landmarks, calibration parameters — are eliminated)
//! follow on one thread.
//!
//! The split is chosen on the multiply-add count `w(s)` of each supernode and `W(s)`, that of
//! its subtree. From the roots, the heaviest subtree of the frontier is repeatedly opened —
//! its root moved to the top, its children to the frontier — and each frontier is valued at
//!
//! ```text
//!   T = Σ_{s in top} w(s) + max( max_{r in frontier} W(r), ½ Σ_{r in frontier} W(r) )
//! ```
//!
//! (the top, then the frontier on two threads at best: no longer than its heaviest subtree,
//! nor than half of the whole). The frontier of least `T` is dealt to the two threads heaviest
//! first, each to the lighter of the two (Graham's longest-processing-time rule, within 4/3 of
//! the best deal). A chain of poses ordered by minimum degree is eliminated from both ends
//! towards the middle, so its tree has two subtrees of about equal weight below the separator.

use std::collections::BinaryHeap;

/// Supernodes in two groups of whole subtrees, for two threads, and their common ancestors,
/// for after both; each list in increasing order (descendants first).
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Schedule {
    pub(super) groups: [Vec<u32>; 2],
    pub(super) top: Vec<u32>,
}

/// At most this many supernodes are moved to the top while looking for a split: the top's
/// heavy supernodes come first, and what is left of a tree past this many is small.
const MAX_OPENED: usize = 512;

/// The split of the tree `parent` (`None` for a root; a parent comes after its children) with
/// supernode work `work`, if it is expected to take at most `(1 − min_gain)` of the time on one
/// thread, and the work is at least `min_work`.
pub(super) fn schedule(parent: &[Option<u32>], work: &[f64], min_work: f64, min_gain: f64) -> Option<Schedule> {
    let n = work.len();
    let total: f64 = work.iter().sum();
    if total < min_work || n < 3 {
        return None;
    }
    let mut subtree = work.to_vec();
    let mut children: Vec<Vec<u32>> = vec![Vec::new(); n];
    for s in 0..n {
        if let Some(p) = parent[s] {
            let p = p as usize;
            debug_assert!(p > s, "a parent after its children");
            subtree[p] += subtree[s];
            children[p].push(s as u32);
        }
    }
    // the work is finite and non-negative: the bits of an f64 order as the values do
    let key = |s: u32| (subtree[s as usize].to_bits(), s);
    let roots = || (0..n as u32).filter(|&s| parent[s as usize].is_none()).map(key);
    let open = |frontier: &mut BinaryHeap<(u64, u32)>, top: &mut Vec<u32>| {
        let (_, s) = frontier.pop()?;
        top.push(s);
        frontier.extend(children[s as usize].iter().map(|&c| key(c)));
        Some(work[s as usize])
    };
    let (mut frontier, mut top): (BinaryHeap<_>, _) = (roots().collect(), Vec::new());
    let (mut top_work, mut best) = (0.0, (total, 0));
    for opened in 0..=MAX_OPENED {
        let Some(&(heaviest, _)) = frontier.peek() else { break };
        let time = top_work + f64::from_bits(heaviest).max(0.5 * (total - top_work));
        // one subtree alone is no split (its time is the whole, but for rounding)
        if frontier.len() > 1 && time < best.0 {
            best = (time, opened);
        }
        let Some(w) = open(&mut frontier, &mut top) else { break };
        top_work += w;
    }
    if best.0 >= total || best.0 > (1.0 - min_gain) * total {
        return None;
    }
    // the best frontier again, dealt heaviest first to the lighter thread
    let (mut frontier, mut top): (BinaryHeap<_>, _) = (roots().collect(), Vec::new());
    for _ in 0..best.1 {
        open(&mut frontier, &mut top);
    }
    const TOP: u8 = 2;
    let mut owner = vec![u8::MAX; n];
    for &s in &top {
        owner[s as usize] = TOP;
    }
    let mut load = [0.0; 2];
    for (_, r) in frontier.into_sorted_vec().into_iter().rev() {
        let thread = usize::from(load[1] < load[0]);
        load[thread] += subtree[r as usize];
        owner[r as usize] = thread as u8;
    }
    // every other supernode is below a frontier root: its parent's thread
    for s in (0..n).rev() {
        if owner[s] == u8::MAX {
            owner[s] = owner[parent[s].expect("a root is in the top or the frontier") as usize];
            debug_assert_ne!(owner[s], TOP, "a child of the top is in the top or the frontier");
        }
    }
    let mut schedule = Schedule { groups: [Vec::new(), Vec::new()], top: Vec::new() };
    for (s, &o) in owner.iter().enumerate() {
        match o {
            TOP => schedule.top.push(s as u32),
            thread => schedule.groups[thread as usize].push(s as u32),
        }
    }
    Some(schedule)
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    /// Whether `a` is a descendant of `b` (or `b` itself).
    fn below(parent: &[Option<u32>], mut a: usize, b: usize) -> bool {
        loop {
            if a == b {
                return true;
            }
            match parent[a] {
                Some(p) => a = p as usize,
                None => return false,
            }
        }
    }

    /// A random forest whose parents come after their children, and work per node.
    fn forests() -> impl Strategy<Value = (Vec<Option<usize>>, Vec<f64>)> {
        (3usize..80).prop_flat_map(|n| {
            let parents: Vec<_> = (0..n).map(|s| prop::option::weighted(0.9, (s + 1)..n.max(s + 2)).boxed()).collect();
            (parents, prop::collection::vec(0.0f64..100.0, n))
        })
    }

    proptest! {
        /// Every supernode is scheduled once; no supernode of one thread's group is an ancestor
        /// or descendant of one of the other's; every ancestor of a group's supernode is in its
        /// group or the top; and the schedule saves what it was asked to.
        #[test]
        fn the_groups_are_disjoint_whole_subtrees_below_the_top((parent, work) in forests()) {
            let n = work.len();
            let parent: Vec<Option<u32>> =
                parent.into_iter().map(|p| p.filter(|&p| p < n).map(|p| p as u32)).collect();
            let Some(schedule) = schedule(&parent, &work, 0.0, 0.05) else { return Ok(()) };
            let mut seen = vec![0; n];
            for s in schedule.groups.iter().flatten().chain(&schedule.top) {
                seen[*s as usize] += 1;
            }
            prop_assert!(seen.iter().all(|&k| k == 1), "each supernode once: {:?}", seen);
            for list in schedule.groups.iter().chain([&schedule.top]) {
                prop_assert!(list.windows(2).all(|w| w[0] < w[1]), "in increasing order");
            }
            let in_group = |g: usize, s: usize| schedule.groups[g].contains(&(s as u32));
            for g in 0..2 {
                for &s in &schedule.groups[g] {
                    for &t in &schedule.groups[1 - g] {
                        prop_assert!(!below(&parent, s as usize, t as usize) && !below(&parent, t as usize, s as usize));
                    }
                    let mut a = s as usize;
                    while let Some(p) = parent[a] {
                        a = p as usize;
                        prop_assert!(in_group(g, a) || schedule.top.contains(&(a as u32)), "ancestor {a} of {s}");
                    }
                }
            }
            // the split was chosen for its bound: the top, then the frontier on two threads at
            // best, within 95 % of one thread's time
            let load = |list: &[u32]| list.iter().map(|&s| work[s as usize]).sum::<f64>();
            let subtree = |r: u32| (0..n).filter(|&s| below(&parent, s, r as usize)).map(|s| work[s]).sum::<f64>();
            let roots: Vec<u32> = schedule.groups.iter().flatten().copied()
                .filter(|&s| parent[s as usize].is_none_or(|p| schedule.top.contains(&p)))
                .collect();
            let heaviest = roots.iter().map(|&r| subtree(r)).fold(0.0, f64::max);
            let (top, frontier) = (load(&schedule.top), load(&schedule.groups[0]) + load(&schedule.groups[1]));
            let total: f64 = work.iter().sum();
            prop_assert!(top + heaviest.max(0.5 * frontier) <= 0.95 * total + 1e-9 * total);
            // and the deal is Graham's: no longer than half the frontier and half its heaviest
            let time = top + load(&schedule.groups[0]).max(load(&schedule.groups[1]));
            prop_assert!(time <= top + 0.5 * (frontier + heaviest) + 1e-9 * total, "{time} of {total}");
        }
    }

    /// Two equal chains under a root: one chain per thread, the root after.
    #[test]
    fn two_equal_chains_go_to_the_two_threads() {
        // 0 → 1 → 2 → 6, 3 → 4 → 5 → 6
        let parent = [Some(1), Some(2), Some(6), Some(4), Some(5), Some(6), None];
        let work = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5];
        let schedule = schedule(&parent, &work, 0.0, 0.1).expect("a split that halves the time");
        let mut groups = schedule.groups.clone();
        groups.sort();
        assert_eq!(groups, [vec![0, 1, 2], vec![3, 4, 5]]);
        assert_eq!(schedule.top, vec![6]);
    }

    /// A single chain has no two subtrees to run at once: no split.
    #[test]
    fn a_chain_is_not_split() {
        let parent: Vec<Option<u32>> = (0..10).map(|s| (s < 9).then_some(s + 1)).collect();
        assert_eq!(schedule(&parent, &[1.0; 10], 0.0, 0.1), None);
    }
}
