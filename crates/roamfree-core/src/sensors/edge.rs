//! One reading as a factor: the abstract sensor ([`frame`](super::frame)) predicts the sensor
//! frame's state from the poses and the placement, and the logical sensor's model compares it
//! with the reading.
//!
//! A factor's variables are laid out as
//!
//! ```text
//!   [poses…] ++ [samples of the displacement S] ++ [samples of the misalignment q_OS]
//!            ++ [samples of each calibration parameter, in the spec's order] (++ [samples of the latency d])
//! ```
//!
//! where a constant parameter has one sample (weight 1) and a time-varying one the samples
//! around the reading's time, combined by `b(t) = b_m ⊞ Σ w_k (b_k ⊟ b_m)` (see
//! [`params::combine`](crate::params::combine)) before the model sees it.
//!
//! The poses are either the nodes the sensor's [`Order`] needs (1, 2 or 3 consecutive ones, or
//! the two ends of a relative reading), or, for an order-0 reading evaluated at its own
//! timestamp (exact timing), the two nodes that bracket it, interpolated at
//!
//! ```text
//!   t* = t − d,   u = (t* − t_a)/(t_b − t_a),   x(t*) = x_a ⊞ u (x_b ⊟ x_a)
//! ```
//!
//! (linear in position, constant rate in rotation; `d` the sensor's estimated latency, 0 if it
//! has none). The bracket is chosen when the reading is attached; if `d` moves `t*` out of it,
//! the formula extrapolates along the same pair, which is fine for latencies of a few pose
//! spacings.

use nalgebra::DVector;

use super::frame::{predict_sensor_state, SensorState};
use super::jacobian::linearize_reading;
use super::model::{Evaluation, Order, ParameterValues, SensorModel, SensorSpec, Twist};
use crate::manifold::{Domain, Scalar};
use crate::params::combine;
use crate::solve::{AutoDiffFactor, Factor, Residual, VarId, Whitener};

/// Where a factor's poses come from.
#[derive(Clone, Debug, PartialEq)]
pub enum PoseInputs {
    /// The nodes at these times (oldest first), as many as the sensor's order needs.
    Nodes(Vec<f64>),
    /// An order-0 reading at its own time `t`, interpolated between the nodes at `t_a < t_b`;
    /// `with_delay`: the last input is the sensor's latency `d` (s).
    Interpolated { t: f64, t_a: f64, t_b: f64, with_delay: bool },
}

impl PoseInputs {
    pub fn count(&self) -> usize {
        match self {
            PoseInputs::Nodes(times) => times.len(),
            PoseInputs::Interpolated { .. } => 2,
        }
    }
}

/// A parameter input: its domain and the weights of its samples (one sample of weight 1 for a
/// constant parameter).
#[derive(Clone, Debug, PartialEq)]
pub struct Slot {
    pub domain: Domain,
    pub weights: Vec<f64>,
}

/// How a factor's variables are laid out (see the module documentation).
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeLayout {
    pub poses: PoseInputs,
    /// Displacement, misalignment, the calibration parameters (spec order), then the latency if
    /// `poses` is `Interpolated { with_delay: true, .. }`.
    pub slots: Vec<Slot>,
}

impl EdgeLayout {
    /// Number of variables the factor takes.
    pub fn variable_count(&self) -> usize {
        self.poses.count() + self.slots.iter().map(|s| s.weights.len()).sum::<usize>()
    }
}

/// The object-safe face of a logical sensor that the graph works with: built-in models (every
/// [`SensorModel`]) and sensors defined at run time (e.g. from Python) alike.
pub trait SensorKind: Send + Sync {
    fn spec(&self) -> &SensorSpec;

    /// The sensor-frame twist a kinematic reading implies; `parameters[i]` is the value of the
    /// spec's i-th parameter.
    fn sensor_twist(&self, parameters: &[&[f64]], z: &[f64]) -> Option<Twist>;

    /// The factor of one reading, over `variables` laid out as `layout` says, whitened by the
    /// error covariance's `whitener`.
    fn factor(&self, z: Vec<f64>, layout: EdgeLayout, variables: Vec<VarId>, whitener: Whitener) -> Box<dyn Factor>;

    /// The initial value of a `from_first_reading` parameter from a reading at `state`.
    fn initial_value(&self, suffix: &str, state: &SensorState<f64>, z: &[f64]) -> Option<Vec<f64>>;

    /// The prior's standard deviations that hold what the model cannot see of a placed parameter.
    /// (A sensor defined outside the model trait, such as a Python one, has none.)
    fn unseen_prior_std(&self, _suffix: &str, _z: &[f64]) -> Option<Vec<f64>> {
        None
    }
}

impl<M: SensorModel + Clone> SensorKind for M {
    fn spec(&self) -> &SensorSpec {
        SensorModel::spec(self)
    }

    fn sensor_twist(&self, parameters: &[&[f64]], z: &[f64]) -> Option<Twist> {
        SensorModel::sensor_twist(self, &ParameterValues::new(&SensorModel::spec(self).parameters, parameters), z)
    }

    fn factor(&self, z: Vec<f64>, layout: EdgeLayout, variables: Vec<VarId>, whitener: Whitener) -> Box<dyn Factor> {
        Box::new(AutoDiffFactor::new(SensorEdge { model: self.clone(), z, layout }, variables, whitener))
    }

    fn initial_value(&self, suffix: &str, state: &SensorState<f64>, z: &[f64]) -> Option<Vec<f64>> {
        SensorModel::initial_value(self, suffix, state, z)
    }

    fn unseen_prior_std(&self, suffix: &str, z: &[f64]) -> Option<Vec<f64>> {
        SensorModel::unseen_prior_std(self, suffix, z)
    }
}

/// The residual of one reading of the sensor model `M`.
#[derive(Clone, Debug)]
pub struct SensorEdge<M> {
    pub model: M,
    pub z: Vec<f64>,
    pub layout: EdgeLayout,
}

/// The values of each slot: its one sample, or the combination of its samples.
fn slot_values<T: Scalar>(layout: &EdgeLayout, x: &[Vec<T>]) -> Vec<Vec<T>> {
    let mut next = layout.poses.count();
    let mut values = Vec::with_capacity(layout.slots.len());
    for slot in &layout.slots {
        let samples: Vec<&[T]> = x[next..next + slot.weights.len()].iter().map(|v| v.as_slice()).collect();
        values.push(combine(slot.domain, &samples, &slot.weights));
        next += slot.weights.len();
    }
    values
}

/// What a reading's error function is evaluated on, from the factor's variable values `x`
/// laid out as `layout` says: the sensor state(s) predicted from the poses and the placement,
/// and the calibration parameters. `f` sees it.
pub fn evaluate_reading<T: Scalar, R>(
    spec: &SensorSpec,
    layout: &EdgeLayout,
    z: &[f64],
    x: &[Vec<T>],
    f: impl FnOnce(&Evaluation<'_, T>) -> R,
) -> R {
    let slots = slot_values(layout, x);
    let (displacement, misalignment) = (&slots[0], &slots[1]);
    let n_parameters = spec.parameters.len();
    let parameters: Vec<&[T]> = slots[2..2 + n_parameters].iter().map(|v| v.as_slice()).collect();
    let at = |pose: &[T], t: f64| -> SensorState<T> { predict_sensor_state(&[pose], &[t], displacement, misalignment) };
    let (state, previous) = match &layout.poses {
        PoseInputs::Nodes(times) if spec.order == Order::Relative => (at(&x[1], times[1]), Some(at(&x[0], times[0]))),
        PoseInputs::Nodes(times) => {
            let poses: Vec<&[T]> = x[..times.len()].iter().map(|v| v.as_slice()).collect();
            (predict_sensor_state(&poses, times, displacement, misalignment), None)
        }
        &PoseInputs::Interpolated { t, t_a, t_b, with_delay } => {
            let delay = if with_delay { slots[2 + n_parameters][0] } else { T::zero() };
            let u = (T::cst(t) - delay - T::cst(t_a)) / T::cst(t_b - t_a);
            let step: Vec<T> = Domain::SE3.minus(&x[1], &x[0]).into_iter().map(|d| d * u).collect();
            (at(&Domain::SE3.plus(&x[0], &step), t), None)
        }
    };
    f(&Evaluation { state, previous, parameters: ParameterValues::new(&spec.parameters, &parameters), z })
}

impl<M: SensorModel> Residual for SensorEdge<M> {
    fn dim(&self) -> usize {
        self.model.spec().error_dim(self.z.len())
    }

    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        evaluate_reading(self.model.spec(), &self.layout, &self.z, x, |reading| self.model.error(reading))
    }

    fn jacobian_into(&self, x: &[&[f64]], columns: &[Option<usize>], error: &mut [f64], jacobian: &mut [f64]) -> bool {
        linearize_reading(&self.model, &self.layout, &self.z, x, columns, error, jacobian)
    }

    /// The model's unread parameter coordinates, for every sample of the parameter's slot: a
    /// Euclidean parameter's samples blend coordinate by coordinate, so a coordinate the blend
    /// does not reach is read from none of them (other domains blend jointly: one sample only).
    fn unread_coordinates(&self) -> Vec<(usize, usize)> {
        let unread = self.model.unread_parameter_coordinates(self.z.len());
        if unread.is_empty() {
            return Vec::new();
        }
        let mut first_variable = Vec::with_capacity(self.layout.slots.len());
        let mut next = self.layout.poses.count();
        for slot in &self.layout.slots {
            first_variable.push(next);
            next += slot.weights.len();
        }
        let mut coordinates = Vec::new();
        for &(parameter, coordinate) in unread {
            let Some(slot) = self.layout.slots.get(2 + parameter) else { continue };
            if slot.weights.len() == 1 || matches!(slot.domain, Domain::Euclidean(_)) {
                let first = first_variable[2 + parameter];
                coordinates.extend((first..first + slot.weights.len()).map(|v| (v, coordinate)));
            }
        }
        coordinates
    }

    fn name(&self) -> &'static str {
        // the factor's kind, for reports: the model's name (built-in names are 'static)
        match &self.model.spec().name {
            std::borrow::Cow::Borrowed(name) => name,
            std::borrow::Cow::Owned(_) => "SENSOR",
        }
    }
}
