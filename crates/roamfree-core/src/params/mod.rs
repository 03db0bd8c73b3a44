//! Parameters in time (the paper's section 4.2): constant, limited-bandwidth (Lanczos) and
//! linearly interpolated, with optional process models between consecutive samples.
//!
//! A time-varying parameter is a set of samples `b_k` at times `t_k = t_ref + k Δ`, each an
//! ordinary variable of the graph, created when a reading first needs it. Its value at time t is
//! a weighted combination of the samples around t:
//!
//! * **limited bandwidth** f (Hz), kernel size a: Δ = 1/(2f), `x = (t − t_ref)/Δ`,
//!   `w_k = L(x − k)` for `k = ⌊x⌋ − a + 1 … ⌊x⌋ + a`, with the Lanczos kernel
//!   `L(u) = sinc(u) sinc(u/a)`, `sinc(u) = sin(πu)/(πu)` (the paper's equations 8-9, which as
//!   printed mix 2πft and 2ft in the argument; this is the standard form they stand for);
//! * **linear interpolation** with spacing Δ: `w = (1 − u, u)` on `⌊x⌋, ⌊x⌋ + 1`, `u = x − ⌊x⌋`.
//!
//! The weights are normalized to sum to one, so a constant signal is reproduced exactly (raw
//! Lanczos weights sum to 1 only approximately between samples). On a manifold the combination
//! is taken in the tangent space of the sample with the largest weight, using only ⊞ and ⊟:
//!
//! ```text
//!   b(t) = b_m ⊞ Σ_k w_k (b_k ⊟ b_m),     m = argmax_k w_k
//! ```
//!
//! which for R^n is exactly `Σ w_k b_k`, and for unit quaternions interpolates a slowly turning
//! rotation (the paper never implemented a manifold version).
//!
//! Process models add a factor between consecutive samples k, k+1:
//! * random walk: `e = b_{k+1} ⊟ b_k`, covariance `Q Δ` (Q: full covariance per second);
//! * first-order Gauss-Markov with time constant τ around the initial value μ:
//!   `e = (b_{k+1} ⊟ μ) − φ (b_k ⊟ μ)`, `φ = exp(−Δ/τ)`, covariance `Σ (1 − φ²)` (Σ: the
//!   stationary covariance); the first sample gets the stationary prior `N(μ, Σ)`.

pub mod kernel;
pub mod residuals;

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::DMatrix;

use crate::manifold::{Domain, Scalar};
use crate::solve::VarId;

pub use kernel::{lanczos, TimeDependency};
pub use residuals::{PriorResidual, ProcessResidual};

/// How consecutive samples are tied together.
#[derive(Clone, Debug, PartialEq)]
pub enum ProcessModel {
    None,
    /// `Q`: covariance of the increment per second (tangent dimension square).
    RandomWalk {
        q: DMatrix<f64>,
    },
    /// `tau` (s) and the stationary covariance `sigma`.
    GaussMarkov {
        tau: f64,
        sigma: DMatrix<f64>,
    },
}

/// A parameter whose value changes with time, represented by samples.
#[derive(Clone, Debug)]
pub struct TimeVaryingParameter {
    pub domain: Domain,
    pub time: TimeDependency,
    pub process: ProcessModel,
    pub fixed: bool,
    /// Value of samples created with no neighbour to copy; the Gauss-Markov mean.
    pub initial: Vec<f64>,
    /// Time of sample 0.
    pub t_ref: f64,
    pub samples: BTreeMap<i64, VarId>,
    /// Pairs (k, k+1) already tied by a process factor.
    pub linked: BTreeSet<i64>,
}

impl TimeVaryingParameter {
    pub fn new(
        domain: Domain,
        initial: Vec<f64>,
        fixed: bool,
        time: TimeDependency,
        process: ProcessModel,
        t_ref: f64,
    ) -> Self {
        Self { domain, time, process, fixed, initial, t_ref, samples: BTreeMap::new(), linked: BTreeSet::new() }
    }

    /// Sample spacing Δ (s).
    pub fn spacing(&self) -> f64 {
        self.time.spacing().expect("a time-varying parameter has a spacing")
    }

    pub fn sample_time(&self, k: i64) -> f64 {
        self.t_ref + k as f64 * self.spacing()
    }

    /// How far from a sample's time a reading can still give it weight (s).
    pub fn support(&self) -> f64 {
        match self.time {
            TimeDependency::LimitedBandwidth { a, .. } => a as f64 * self.spacing(),
            _ => self.spacing(),
        }
    }

    /// The samples (index, weight) that make up the value at time t.
    pub fn weights(&self, t: f64) -> Vec<(i64, f64)> {
        self.time.weights((t - self.t_ref) / self.spacing())
    }
}

/// `b = b_m ⊞ Σ w_k (b_k ⊟ b_m)` over the given sample values, m the largest weight.
pub fn combine<T: Scalar>(domain: Domain, samples: &[&[T]], weights: &[f64]) -> Vec<T> {
    if samples.len() == 1 {
        return samples[0].to_vec();
    }
    let m = weights.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i).expect("at least one sample");
    let mut delta = vec![T::zero(); domain.tangent_dim()];
    for (k, (x, w)) in samples.iter().zip(weights).enumerate() {
        if k == m || *w == 0.0 {
            continue;
        }
        for (d, v) in delta.iter_mut().zip(domain.minus(x, samples[m])) {
            *d += v * T::cst(*w);
        }
    }
    domain.plus(samples[m], &delta)
}
