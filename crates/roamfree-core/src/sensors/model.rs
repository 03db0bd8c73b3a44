//! The sensor-model plug-in interface: what a logical sensor is, written once, in one file.
//!
//! A logical sensor (the paper's section 3.2) is a measurement domain with an error function
//!
//! ```text
//!   e = ẑ(x_S, b) − z          x_S: the kinematic state of the sensor frame (see [`frame`](super::frame)),
//!                              b: the sensor's calibration parameters, z: the reading
//! ```
//!
//! A model is one type implementing [`SensorModel`]: a [`SensorSpec`] (its name, what a reading
//! holds, its order, whether it is the forward-kinematic master kind, its calibration
//! parameters with their domains and nominal values) and [`SensorModel::error`], generic over
//! the scalar so that the solver differentiates it automatically. Kinematic models also give the
//! sensor-frame twist their reading implies ([`SensorModel::sensor_twist`]), from which the
//! graph predicts the next pose. A model reads its parameters **by name**
//! ([`ParameterValues::scalar`], [`ParameterValues::vector3`], …), never by position; an unknown
//! name is a bug that the generic test suite (`tests/sensor_registry.rs`) finds for every
//! registered model.
//!
//! The error of a reading with `n` covariance dimensions (its length, less one for a quaternion,
//! whose uncertainty lives in its 3-D tangent space) is `n` long, followed by one component per
//! kinematic constraint the model adds (e.g. a wheeled robot's no-slip, planar-motion
//! constraints: [`SensorSpec::constraint_std`]); its covariance is the reading's, followed by
//! `diag(σ²)` of the constraints'.

use std::borrow::Cow;

use nalgebra::{DMatrix, DVector, Quaternion, Vector3};

use super::frame::SensorState;
use super::jacobian::ErrorJacobian;
use crate::manifold::{so3, Domain, Scalar};

/// Whose parameter it is: the sensor's own (`<sensor>_<suffix>`) or the world's (`<suffix>`,
/// shared by every sensor that reads it, e.g. gravity).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParameterScope {
    Sensor,
    World,
}

/// A calibration parameter a logical sensor reads.
#[derive(Clone, Debug, PartialEq)]
pub struct ParameterSpec {
    pub suffix: Cow<'static, str>,
    pub domain: Domain,
    /// The value it takes when the user does not add it (held fixed there); `None`: the user
    /// must add it before the sensor's readings.
    pub nominal: Option<Cow<'static, [f64]>>,
    /// A typical value (documentation, and the point around which the generic tests evaluate).
    pub typical: Cow<'static, [f64]>,
    /// Whether the model can set its initial value from the sensor's first reading and the
    /// pose estimate there ([`SensorModel::initial_value`]): a feature's position, seen once.
    /// Then the user need not add it.
    pub from_first_reading: bool,
    pub scope: ParameterScope,
    /// What it is, with its unit.
    pub doc: Cow<'static, str>,
}

impl ParameterSpec {
    /// A sensor's own parameter with a nominal value (a gain, a bias).
    pub const fn with_nominal(
        suffix: &'static str,
        domain: Domain,
        nominal: &'static [f64],
        doc: &'static str,
    ) -> Self {
        Self {
            suffix: Cow::Borrowed(suffix),
            domain,
            nominal: Some(Cow::Borrowed(nominal)),
            typical: Cow::Borrowed(nominal),
            from_first_reading: false,
            scope: ParameterScope::Sensor,
            doc: Cow::Borrowed(doc),
        }
    }

    /// A sensor's own parameter the user must add (a wheel radius, a feature position).
    pub const fn required(suffix: &'static str, domain: Domain, typical: &'static [f64], doc: &'static str) -> Self {
        Self {
            suffix: Cow::Borrowed(suffix),
            domain,
            nominal: None,
            typical: Cow::Borrowed(typical),
            from_first_reading: false,
            scope: ParameterScope::Sensor,
            doc: Cow::Borrowed(doc),
        }
    }

    /// The same, initialized from the sensor's first reading when the user has not added it.
    pub const fn initialized_from_first_reading(self) -> Self {
        let mut spec = self;
        spec.from_first_reading = true;
        spec
    }

    /// The same, shared by every sensor that reads it under its bare suffix (e.g. `gravity`).
    pub const fn world(self) -> Self {
        let mut spec = self;
        spec.scope = ParameterScope::World;
        spec
    }

    /// The parameter's name for the sensor `sensor`.
    pub fn name_for(&self, sensor: &str) -> String {
        match self.scope {
            ParameterScope::Sensor => format!("{sensor}_{}", self.suffix),
            ParameterScope::World => self.suffix.to_string(),
        }
    }
}

/// Which robot poses one reading's error is a function of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Order {
    /// Order 0: the pose nearest to the reading (position, orientation).
    Pose,
    /// Order 1: the two poses around the reading (adds velocities).
    Velocity,
    /// Order 2: the pose nearest to the reading and its neighbours (adds accelerations).
    Acceleration,
    /// Two order-0 ends: the poses nearest to the sensor's previous reading and to this one
    /// (relative measurements: visual or LiDAR odometry increments).
    Relative,
}

impl Order {
    /// How many pose nodes one reading's factor touches.
    pub fn pose_count(self) -> usize {
        match self {
            Order::Pose => 1,
            Order::Velocity | Order::Relative => 2,
            Order::Acceleration => 3,
        }
    }

    /// The order of the time derivatives predicted at each end (0, 1 or 2).
    pub fn derivatives(self) -> usize {
        match self {
            Order::Pose | Order::Relative => 0,
            Order::Velocity => 1,
            Order::Acceleration => 2,
        }
    }
}

/// Everything about a logical sensor but its error function.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorSpec {
    /// Its name in the Python API and configuration files, e.g. `DIFF_DRIVE_KINEMATIC`.
    pub name: Cow<'static, str>,
    /// One line: what it measures.
    pub summary: Cow<'static, str>,
    /// What a reading `z` holds, with units and frame.
    pub reading: Cow<'static, str>,
    /// The error function in one line (the documentation's sensor table shows it).
    pub equation: Cow<'static, str>,
    /// The lengths a reading may have (the first is the usual one).
    pub reading_dims: Cow<'static, [usize]>,
    pub order: Order,
    /// Whether its readings predict the next pose (so it can be the master).
    pub kinematic: bool,
    /// Where a unit quaternion (w x y z) starts in `z`, for the readings that hold one.
    pub quaternion_at: Option<usize>,
    /// Its calibration parameters, besides the displacement and misalignment every sensor has.
    pub parameters: Cow<'static, [ParameterSpec]>,
    /// Default standard deviations of the kinematic constraints its error appends (empty if none).
    pub constraint_std: Cow<'static, [f64]>,
}

impl SensorSpec {
    /// A sensor with no parameters, quaternion or constraints, over the given order.
    pub const fn new(
        name: &'static str,
        summary: &'static str,
        reading: &'static str,
        reading_dims: &'static [usize],
        order: Order,
    ) -> Self {
        Self {
            name: Cow::Borrowed(name),
            summary: Cow::Borrowed(summary),
            reading: Cow::Borrowed(reading),
            equation: Cow::Borrowed(""),
            reading_dims: Cow::Borrowed(reading_dims),
            order,
            kinematic: false,
            quaternion_at: None,
            parameters: Cow::Borrowed(&[]),
            constraint_std: Cow::Borrowed(&[]),
        }
    }

    pub const fn kinematic(self) -> Self {
        let mut spec = self;
        spec.kinematic = true;
        spec
    }

    pub const fn with_parameters(self, parameters: &'static [ParameterSpec]) -> Self {
        let mut spec = self;
        // the replaced value is a borrowed empty list: nothing to drop (and a const fn cannot)
        std::mem::forget(std::mem::replace(&mut spec.parameters, Cow::Borrowed(parameters)));
        spec
    }

    pub const fn with_equation(self, equation: &'static str) -> Self {
        let mut spec = self;
        std::mem::forget(std::mem::replace(&mut spec.equation, Cow::Borrowed(equation)));
        spec
    }

    pub const fn with_quaternion_at(self, at: usize) -> Self {
        let mut spec = self;
        spec.quaternion_at = Some(at);
        spec
    }

    pub const fn with_constraints(self, std: &'static [f64]) -> Self {
        let mut spec = self;
        std::mem::forget(std::mem::replace(&mut spec.constraint_std, Cow::Borrowed(std)));
        spec
    }

    /// Size of a reading's covariance: its length, less one for a quaternion in it.
    pub fn covariance_dim(&self, z_len: usize) -> usize {
        z_len.saturating_sub(usize::from(self.quaternion_at.is_some()))
    }

    /// Length of the error of a reading of length `z_len`.
    pub fn error_dim(&self, z_len: usize) -> usize {
        self.covariance_dim(z_len) + self.constraint_std.len()
    }

    /// Covariance of the error given that of the reading: `diag(Σ_z, σ₁², …)` over the
    /// kinematic constraints' standard deviations `constraint_std`.
    pub fn error_covariance(&self, reading_cov: &DMatrix<f64>, constraint_std: &[f64]) -> DMatrix<f64> {
        let n = reading_cov.nrows();
        let mut cov = DMatrix::zeros(n + constraint_std.len(), n + constraint_std.len());
        cov.view_mut((0, 0), (n, n)).copy_from(reading_cov);
        for (i, s) in constraint_std.iter().enumerate() {
            cov[(n + i, n + i)] = s * s;
        }
        cov
    }

    /// The spec of the parameter with this suffix.
    pub fn parameter(&self, suffix: &str) -> Option<&ParameterSpec> {
        self.parameters.iter().find(|p| p.suffix == suffix)
    }
}

/// A sensor's calibration parameters as its error function sees them: values looked up by
/// suffix in the spec's list.
pub struct ParameterValues<'a, T> {
    specs: &'a [ParameterSpec],
    values: &'a [&'a [T]],
}

impl<'a, T: Scalar> ParameterValues<'a, T> {
    /// `values[i]` is the value of `specs[i]`.
    pub fn new(specs: &'a [ParameterSpec], values: &'a [&'a [T]]) -> Self {
        debug_assert_eq!(specs.len(), values.len());
        Self { specs, values }
    }

    /// The value of parameter `suffix`. Panics on a name the spec does not list: a bug in the
    /// model, which the generic registry tests catch.
    pub fn get(&self, suffix: &str) -> &'a [T] {
        match self.specs.iter().position(|p| p.suffix == suffix) {
            Some(i) => self.values[i],
            None => panic!("the sensor model reads a parameter '{suffix}' its spec does not list"),
        }
    }

    pub fn scalar(&self, suffix: &str) -> T {
        self.get(suffix)[0]
    }

    pub fn vector3(&self, suffix: &str) -> Vector3<T> {
        let v = self.get(suffix);
        Vector3::new(v[0], v[1], v[2])
    }

    /// A quaternion parameter (w, x, y, z).
    pub fn quaternion(&self, suffix: &str) -> Quaternion<T> {
        so3::from_slice(self.get(suffix))
    }
}

/// What one reading's error function is evaluated on.
pub struct Evaluation<'a, T: Scalar> {
    /// The sensor frame's kinematic state at the reading (derivatives up to the sensor's order).
    pub state: SensorState<T>,
    /// For a relative sensor: the sensor frame's state at its previous reading.
    pub previous: Option<SensorState<T>>,
    pub parameters: ParameterValues<'a, T>,
    /// The reading.
    pub z: &'a [f64],
}

impl<T: Scalar> Evaluation<'_, T> {
    /// `z[i]` as a constant.
    pub fn z(&self, i: usize) -> T {
        T::cst(self.z[i])
    }

    /// `z[from..from + 3]` as a constant vector.
    pub fn z3(&self, from: usize) -> Vector3<T> {
        Vector3::new(self.z(from), self.z(from + 1), self.z(from + 2))
    }

    /// The unit quaternion `z[from..from + 4]` (w, x, y, z) as a constant.
    pub fn z_quaternion(&self, from: usize) -> Quaternion<T> {
        Quaternion::new(self.z(from), self.z(from + 1), self.z(from + 2), self.z(from + 3))
    }
}

/// A body twist: linear velocity (m/s) and angular velocity (rad/s), in one frame.
pub type Twist = (Vector3<f64>, Vector3<f64>);

/// A logical sensor model. See the module documentation, and `docs/adding-a-sensor.md` for a
/// worked example.
pub trait SensorModel: Send + Sync + 'static {
    /// What the sensor is (name, reading, order, parameters, …).
    fn spec(&self) -> &SensorSpec;

    /// `e = ẑ(x_S, b) − z`, of length `spec().error_dim(z.len())`.
    fn error<T: Scalar>(&self, reading: &Evaluation<'_, T>) -> DVector<T>;

    /// For kinematic models: the sensor-frame twist `(v_S, ω_S)` the reading implies, at the
    /// given parameter values. The generic tests check that a model gives one exactly when its
    /// spec says it is kinematic.
    fn sensor_twist(&self, _parameters: &ParameterValues<'_, f64>, _z: &[f64]) -> Option<Twist> {
        None
    }

    /// Optionally, `e` with its derivatives with respect to the sensor state and the
    /// parameters, written by hand (see [`jacobian`](super::jacobian) for the frames): the
    /// edge chains them with the abstract sensor's derivatives instead of differentiating
    /// [`SensorModel::error`] automatically. It must equal the automatic derivative (the generic
    /// Jacobian suites and `tests/analytic_jacobians.rs` check every model that gives one);
    /// `None` (the default): automatic differentiation.
    fn error_jacobian(&self, _reading: &Evaluation<'_, f64>) -> Option<ErrorJacobian> {
        None
    }

    /// For a parameter its spec marks `from_first_reading`: the value that makes the reading `z`
    /// exact at the sensor state `state` (the reading inverted: a feature seen once is where the
    /// reading says it is). The generic tests check that the error vanishes there.
    fn initial_value(&self, _suffix: &str, _state: &SensorState<f64>, _z: &[f64]) -> Option<Vec<f64>> {
        None
    }

    /// For a parameter [`SensorModel::initial_value`] placed: the standard deviation per tangent
    /// axis of a prior at that value which holds the directions the model cannot see from any
    /// reading of this form (a planar scanner and a landmark's height), so that no solver meets
    /// an undetermined variable; `None` (the default): the readings see every direction.
    fn unseen_prior_std(&self, _suffix: &str, _z: &[f64]) -> Option<Vec<f64>> {
        None
    }

    /// The tangent coordinates of the parameters that the error of a reading of `reading_len`
    /// values never depends on, as `(parameter index in the spec, coordinate)` (a planar
    /// scanner and a landmark's height): the solver leaves them out of the pattern of the
    /// normal equations ([`crate::solve::Factor::unread_coordinates`]). The default: none.
    fn unread_parameter_coordinates(&self, _reading_len: usize) -> &'static [(usize, usize)] {
        &[]
    }
}
