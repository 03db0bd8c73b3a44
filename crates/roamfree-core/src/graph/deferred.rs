//! Deferred marginalization: a pose that leaves the window while it holds a reading of a feature
//! the readings do not determine yet (a landmark first seen a moment ago) stays in the graph, with
//! its factors, until that feature is determined. Features are the free constant parameters a
//! sensor's first reading can place (the `FIXED_FEATURE_*` positions and poses); calibration
//! parameters read by every reading (biases, gains, placements) are not: holding poses back for
//! them would hold back every pose.
//!
//! *Why.* Marginalizing a pose linearizes its factors once, at the estimate of that moment
//! ([`crate::solve::marginalize`]): the prior keeps those Jacobians for good. For a reading
//! `z = h(x, ℓ)` of a landmark ℓ whose estimate is still poor, the Jacobian directions are wrong
//! by about `σ_ℓ / range` (a range-bearing reading: the direction from the pose to ℓ), and the
//! prior pins the map and the poses to that wrong geometry. Held back as a non-linear factor, the
//! reading is relinearized at every iteration until ℓ is known well enough for its Jacobian to
//! stay put.
//!
//! *When a feature is determined.* For a free feature parameter ℓ, its information given the other
//! variables at their estimates, from every enabled factor f touching it (whitened,
//! robust-weighted as the solver sees it, marginal priors included):
//!
//! ```text
//!   Λ_ℓ = Σ_f J_{f,ℓ}ᵀ J_{f,ℓ},      ℓ determined  ⇔  λ_min(Λ_ℓ) ≥ σ_th⁻²
//! ```
//!
//! i.e. its conditional standard deviation along its worst direction is at most σ_th
//! ([`Deferral::std_threshold`], in ℓ's tangent units: metres for a position; default 1 cm). The
//! conditional σ holds the poses at their estimates, so it is optimistic: a landmark seen from
//! one place with a precise range and a coarse bearing (σ 1 cm and 0.15 rad at 2 m) is at 30 cm
//! across after its first reading, and reaches 1 cm only once readings from elsewhere cross it.
//! Measured on such a log (`tests/test_online_sparse.py`), σ_th = 5 cm leaves the fixed-lag error
//! at 1.5 × the full-history one, 2 cm at 1.04 ×, 1 cm at 1.00 ×. (A test on the second-order
//! term of the readings over the landmark's conditional uncertainty, which needs no units, was
//! tried and does worse there: the conditional uncertainty is too optimistic for it.) A
//! parameter once determined stays so (readings that leave the window leave their information
//! in a prior on ℓ), so it is not checked again. Poses and time-varying samples are never
//! candidates.
//!
//! *What waits.* At each slide, a pose leaving the window is deferred if one of its enabled
//! factors touches an undetermined feature; a deferred pose is marginalized at the first
//! slide at which none does, or — the oldest first — when more than [`Deferral::max_poses`] wait,
//! so that memory stays bounded when a feature never becomes determined. A deferred pose is no
//! longer in the timeline: no new reading attaches to it, only its existing factors keep it.

use std::collections::{BTreeMap, BTreeSet};

use super::PoseGraph;
use nalgebra::DMatrix;

use crate::solve::{FactorId, VarId};

/// Default σ_th (tangent units of the parameter; metres for a landmark position).
pub const DEFAULT_STD_THRESHOLD: f64 = 0.01;
/// Default cap on the poses waiting.
pub const DEFAULT_MAX_POSES: usize = 1000;

/// The poses held back from marginalization, and the rule that holds them.
pub(super) struct Deferral {
    /// σ_th; `None`: never defer (every pose is marginalized as it leaves the window).
    pub(super) std_threshold: Option<f64>,
    pub(super) max_poses: usize,
    /// Deferred poses by time.
    pub(super) poses: Vec<(f64, VarId)>,
    /// Parameters found determined (never checked again).
    determined: BTreeSet<VarId>,
}

impl Default for Deferral {
    fn default() -> Self {
        Self {
            std_threshold: Some(DEFAULT_STD_THRESHOLD),
            max_poses: DEFAULT_MAX_POSES,
            poses: Vec::new(),
            determined: BTreeSet::new(),
        }
    }
}

impl PoseGraph {
    /// Hold back from marginalization the poses that read a parameter whose conditional
    /// standard deviation is above `std_threshold` (see [`self::deferred`](super::deferred)), at
    /// most `max_poses` of them; `None`: marginalize every pose as it leaves the window.
    pub fn set_deferred_marginalization(&mut self, std_threshold: Option<f64>, max_poses: usize) {
        self.deferral.std_threshold = std_threshold;
        self.deferral.max_poses = max_poses;
    }

    /// How many poses wait outside the window for a parameter they read to be determined.
    pub fn deferred_poses(&self) -> usize {
        self.deferral.poses.len()
    }

    /// Of the poses `leaving` the window and those already deferred, which to marginalize now;
    /// the others are (still) deferred.
    pub(super) fn poses_to_marginalize(&mut self, leaving: Vec<(f64, VarId)>) -> Vec<(f64, VarId)> {
        let mut candidates = std::mem::take(&mut self.deferral.poses);
        candidates.extend(leaving);
        let Some(threshold) = self.deferral.std_threshold.filter(|_| !candidates.is_empty()) else {
            return candidates;
        };
        // features not yet found determined: the free constants a sensor's first reading can
        // place (FIXED_FEATURE_*)
        let constants: BTreeSet<VarId> = self
            .sensors
            .iter()
            .flat_map(|s| s.spec().parameters.iter().filter(|p| p.from_first_reading).map(|p| p.name_for(s.name())))
            .filter_map(|n| self.parameters.constant(&n))
            .filter(|id| !self.factors.variable(*id).fixed && !self.deferral.determined.contains(id))
            .collect();
        // every feature determined (a mapped area): no pose waits, and no factor need be read
        if constants.is_empty() {
            return candidates;
        }
        // the free constants each candidate pose's enabled factors touch
        let poses: BTreeSet<VarId> = candidates.iter().map(|c| c.1).collect();
        let mut reads: BTreeMap<VarId, BTreeSet<VarId>> = BTreeMap::new();
        let mut touching: BTreeMap<VarId, Vec<FactorId>> = BTreeMap::new();
        for (&f, e) in &self.factors.factors {
            if !e.enabled {
                continue;
            }
            let vars = e.factor.variables();
            for v in vars.iter().filter(|v| constants.contains(v)) {
                touching.entry(*v).or_default().push(f);
                for p in vars.iter().filter(|p| poses.contains(p)) {
                    reads.entry(*p).or_default().insert(*v);
                }
            }
        }
        let mut undetermined: BTreeSet<VarId> = BTreeSet::new();
        let read: BTreeSet<VarId> = reads.values().flatten().copied().collect();
        for v in read {
            if self.conditional_information_floor(v, &touching[&v]) >= threshold.powi(-2) {
                self.deferral.determined.insert(v);
            } else {
                undetermined.insert(v);
            }
        }
        let (mut now, mut wait): (Vec<_>, Vec<_>) =
            candidates.into_iter().partition(|(_, p)| reads.get(p).is_none_or(|ls| ls.is_disjoint(&undetermined)));
        wait.sort_by(|a, b| a.0.total_cmp(&b.0));
        let excess = wait.len().saturating_sub(self.deferral.max_poses);
        now.extend(wait.drain(..excess));
        self.deferral.poses = wait;
        now
    }

    /// `λ_min(Σ_f J_{f,v}ᵀ J_{f,v})` over `factors`, at the current estimate.
    fn conditional_information_floor(&self, v: VarId, factors: &[FactorId]) -> f64 {
        let n = self.factors.variable(v).domain.tangent_dim();
        let mut info = DMatrix::<f64>::zeros(n, n);
        for f in factors {
            let e = &self.factors.factors[f];
            let (lin, _) = self.factors.linearize_factor(e);
            for (var, j) in e.factor.variables().iter().zip(&lin.jacobians) {
                if let (true, Some(j)) = (*var == v, j) {
                    info += j.transpose() * j;
                }
            }
        }
        info.symmetric_eigen().eigenvalues.min()
    }
}
