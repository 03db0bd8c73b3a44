//! What became of a reading: attached, waiting, or rejected for a [`RejectReason`]; and the
//! per-sensor totals ([`SensorCounts`]), so that no reading is lost silently (architecture
//! invariant 4): `attached + waiting + Σ rejected` is the number of readings the sensor was
//! given that passed validation.

use std::collections::BTreeMap;

use crate::solve::FactorId;

/// Why a valid reading was not used. [`RejectReason::name`] is its stable name (the Python
/// API and the reports use it); `Display` explains it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RejectReason {
    /// A master reading at or before the newest pose: it cannot create a pose there.
    MasterNotNewer,
    /// Its whitened residual at the current estimate overflows (an absurd value or a vanishing
    /// covariance): it would make the cost non-finite for good.
    NonFiniteResidual,
    /// The first reading of a relative sensor: it only sets the reference the next is relative to.
    RelativeReference,
    /// A relative reading whose previous and current ends fall on the same pose node.
    RelativeSamePose,
    /// Its squared Mahalanobis distance at the current estimate exceeds its sensor's gate.
    Gated,
    /// Older than the fixed-lag window (or, for a relative reading, its previous reading is).
    OlderThanWindow,
    /// Further ahead of the newest pose than the problem's maximum time gap: a clock jump or a
    /// sensor whose clock is far off, which must not move the window or wait forever.
    TooFarAhead,
    /// Building its factor failed inside the core (a bug in a sensor model: please report). Only
    /// a waiting reading is rejected for this; a new reading's call raises the error instead.
    InternalError,
}

impl RejectReason {
    pub const ALL: [RejectReason; 8] = [
        RejectReason::MasterNotNewer,
        RejectReason::NonFiniteResidual,
        RejectReason::RelativeReference,
        RejectReason::RelativeSamePose,
        RejectReason::Gated,
        RejectReason::OlderThanWindow,
        RejectReason::TooFarAhead,
        RejectReason::InternalError,
    ];

    /// The stable name, e.g. `OLDER_THAN_WINDOW`.
    pub fn name(self) -> &'static str {
        match self {
            RejectReason::MasterNotNewer => "MASTER_NOT_NEWER",
            RejectReason::NonFiniteResidual => "NON_FINITE_RESIDUAL",
            RejectReason::RelativeReference => "RELATIVE_REFERENCE",
            RejectReason::RelativeSamePose => "RELATIVE_SAME_POSE",
            RejectReason::Gated => "GATED",
            RejectReason::OlderThanWindow => "OLDER_THAN_WINDOW",
            RejectReason::TooFarAhead => "TOO_FAR_AHEAD",
            RejectReason::InternalError => "INTERNAL_ERROR",
        }
    }
}

impl std::fmt::Display for RejectReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RejectReason::MasterNotNewer => {
                "master reading not newer than the newest pose (a master reading creates the pose at its timestamp; \
                 out-of-order master readings are not supported)"
            }
            RejectReason::NonFiniteResidual => {
                "its weighted residual at the current estimate is not finite (value or covariance out of range)"
            }
            RejectReason::RelativeReference => {
                "first reading of a relative sensor: it sets the reference the next one is relative to"
            }
            RejectReason::RelativeSamePose => {
                "relative reading whose previous and current readings fall on the same pose node"
            }
            RejectReason::Gated => "outside the Mahalanobis gate of its sensor at the current estimate",
            RejectReason::OlderThanWindow => "older than the fixed-lag window",
            RejectReason::TooFarAhead => {
                "further ahead of the newest pose than the maximum time gap (a clock jump, or a sensor clock far off)"
            }
            RejectReason::InternalError => {
                "building its factor failed inside roamfree-core (a bug in a sensor model: please report it)"
            }
        })
    }
}

/// What became of one reading.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Attached as a factor over poses at these timestamps.
    Attached {
        factor: FactorId,
        pose_times: Vec<f64>,
    },
    /// Kept until the poses it needs exist; attached (or rejected) at a later estimate.
    Waiting,
    Rejected(RejectReason),
}

/// Per-sensor totals of what became of its readings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SensorCounts {
    pub attached: usize,
    pub waiting: usize,
    pub rejected: BTreeMap<RejectReason, usize>,
}

impl SensorCounts {
    pub fn rejected_total(&self) -> usize {
        self.rejected.values().sum()
    }

    /// Account for a new reading's outcome.
    pub(super) fn record(&mut self, outcome: &Outcome) {
        match outcome {
            Outcome::Attached { .. } => self.attached += 1,
            Outcome::Waiting => self.waiting += 1,
            Outcome::Rejected(reason) => *self.rejected.entry(*reason).or_default() += 1,
        }
    }

    /// A waiting reading was finally attached or rejected.
    pub(super) fn resolve_waiting(&mut self, outcome: &Outcome) {
        self.waiting -= 1;
        self.record(outcome);
    }
}
