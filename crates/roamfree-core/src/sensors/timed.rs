//! Exact timing of order-0 readings: evaluate the reading at its own timestamp, less an
//! optionally estimated latency, by interpolating between the bracketing pose nodes instead of
//! snapping it to the nearest one (issue "online", point 3).
//!
//! ```text
//!   t* = t − d          (d: the sensor's latency `<sensor>_delay`, s; 0 without one)
//!   u  = (t* − t_a) / (t_b − t_a)
//!   x(t*) = x_a ⊞ u (x_b ⊟ x_a)         (linear in position, constant rate in rotation)
//! ```
//!
//! and the logical sensor's error is evaluated on `x(t*)`. The bracket is chosen when the
//! reading is attached; if d changes so much that t* leaves it, the formula extrapolates along
//! the same pair (fine for latencies well below the pose spacing times a few).

use nalgebra::DVector;

use super::SensorEdge;
use crate::manifold::{Domain, Scalar};
use crate::solve::Residual;

/// Inputs: `[x_a, x_b, displacement, misalignment, params…, (delay)]`.
#[derive(Clone, Debug)]
pub struct TimedEdge {
    /// The order-0 edge evaluated at the interpolated pose.
    pub inner: SensorEdge,
    pub t: f64,
    pub t_a: f64,
    pub t_b: f64,
    /// Whether the last input is the latency parameter.
    pub with_delay: bool,
}

impl Residual for TimedEdge {
    fn dim(&self) -> usize {
        self.inner.dim()
    }

    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let delay = if self.with_delay { x[x.len() - 1][0] } else { T::zero() };
        let u = (T::cst(self.t) - delay - T::cst(self.t_a)) / T::cst(self.t_b - self.t_a);
        let step: Vec<T> = Domain::SE3.minus(&x[1], &x[0]).into_iter().map(|d| d * u).collect();
        let mut inputs = vec![Domain::SE3.plus(&x[0], &step)];
        let end = if self.with_delay { x.len() - 1 } else { x.len() };
        inputs.extend_from_slice(&x[2..end]);
        self.inner.evaluate(&inputs)
    }

    fn name(&self) -> &'static str {
        self.inner.name()
    }
}
