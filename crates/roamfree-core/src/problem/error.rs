//! What can go wrong with a call of the façade: one variant per failure, each naming the
//! sensor, parameter, field or timestamp at fault. Every error leaves the problem as it was.

use thiserror::Error;

use crate::manifold::{Domain, DomainError};
use crate::solve::{CovarianceError, SolveError};

#[derive(Debug, Error, PartialEq)]
pub enum Error {
    #[error("unknown sensor '{sensor}'")]
    UnknownSensor { sensor: String },
    #[error("sensor '{sensor}': unknown sensor type '{type_name}' (one of {})", .known.join(", "))]
    UnknownSensorType { sensor: String, type_name: String, known: Vec<String> },
    #[error("a sensor type named '{type_name}' already exists")]
    DuplicateSensorType { type_name: String },
    #[error("a sensor named '{sensor}' already exists")]
    DuplicateSensor { sensor: String },
    #[error("unknown parameter '{parameter}'")]
    UnknownParameter { parameter: String },
    #[error("a parameter named '{parameter}' already exists")]
    DuplicateParameter { parameter: String },
    #[error("{what}: {source}")]
    InvalidValue { what: String, source: DomainError },
    #[error("sensor '{sensor}' cannot be the master: '{existing}' already is (one sensor creates the pose nodes)")]
    SecondMaster { sensor: String, existing: String },
    #[error("sensor '{sensor}' of type {sensor_type} cannot be the master: it does not predict motion")]
    NotKinematic { sensor: String, sensor_type: String },
    #[error("sensor '{sensor}' at t={}: z must have {} values ({sensor_type}), got {got}", short(*.t), one_of(.expected))]
    WrongReadingSize { sensor: String, sensor_type: String, t: f64, expected: Vec<usize>, got: usize },
    #[error("sensor '{sensor}' at t={}: z[{index}] is not finite ({value})", short(*.t))]
    NonFiniteReading { sensor: String, t: f64, index: usize, value: f64 },
    #[error("sensor '{sensor}' at t={}: the quaternion z[{at}..{}] (w, x, y, z): {source}", short(*.t), .at + 4)]
    InvalidQuaternionReading { sensor: String, t: f64, at: usize, source: DomainError },
    #[error("{what}: the timestamp t={} is not finite", short(*.t))]
    NonFiniteTime { what: String, t: f64 },
    #[error("t0 must be a finite time in seconds, got {t0}")]
    InvalidStartTime { t0: f64 },
    #[error("sensor '{sensor}': timestamp {} is before t0 = {t0}", short(*.t))]
    TimeBeforeStart { sensor: String, t: f64, t0: f64 },
    #[error("sensor '{sensor}' at t={}: covariance: {source}", short(*.t))]
    ReadingCovariance { sensor: String, t: f64, source: CovarianceError },
    #[error("sensor '{sensor}' needs parameter '{parameter}' (add it with add_parameter before its readings)")]
    MissingParameter { sensor: String, parameter: String },
    #[error("parameter '{parameter}' has domain {expected:?}, not {got:?}")]
    ParameterDomain { parameter: String, expected: Domain, got: Domain },
    #[error(
        "the normal equations are not positive definite: {what} is not determined by the readings (fix it, add \
         a prior, or use Levenberg-Marquardt)"
    )]
    NotDetermined { what: String },
    #[error("{0}")]
    Solve(#[from] SolveError),
    #[error("estimate: iterations must be from 1 to {}, got {iterations}", super::MAX_ITERATIONS)]
    InvalidIterations { iterations: usize },
    #[error(
        "fixed_lag_length must be a number of seconds between {:e} and {:e}, or None (batch), got {}",
        super::WINDOW_RANGE.0, super::WINDOW_RANGE.1, short(*.lag)
    )]
    InvalidWindow { lag: f64 },
    #[error("{what} must be {expected}, got {}", short(*.value))]
    OutOfRange { what: String, expected: String, value: f64 },
    #[error("sensor '{sensor}' already has readings: share geometric parameters before adding its readings")]
    ShareAfterReadings { sensor: String },
    #[error("parameter '{parameter}' is already read by edges: share it before adding those readings")]
    ShareInUse { parameter: String },
    #[error("parameter '{parameter}' varies with time: give the time t")]
    NeedsTime { parameter: String },
    #[error("parameter '{parameter}': {what}")]
    InvalidTimeDependency { parameter: String, what: String },
    #[error("prior on {what}: covariance: {source}")]
    PriorCovariance { what: String, source: CovarianceError },
    #[error("sensor '{sensor}' of type {sensor_type} takes no set-points: only kinematic sensors predict motion")]
    ControlNotKinematic { sensor: String, sensor_type: String },
    #[error("sensor '{sensor}' at t={}: set-point u must have {} values ({sensor_type}), got {got}", short(*.t), one_of(.expected))]
    WrongControlSize { sensor: String, sensor_type: String, t: f64, expected: Vec<usize>, got: usize },
    #[error("sensor '{sensor}' at t={}: set-point u[{index}] is not finite ({value})", short(*.t))]
    NonFiniteControl { sensor: String, t: f64, index: usize, value: f64 },
    #[error("predict: no master sensor (add a kinematic sensor with master=true)")]
    NoMaster,
    #[error("predict: t={} is before the oldest pose in the window, at {first} (use the trajectory for the past)", short(*.t))]
    PredictBeforeWindow { t: f64, first: f64 },
    #[error("predict: master '{sensor}' has neither a set-point in force at t={from} nor a reading to move with")]
    NothingToPredictWith { sensor: String, from: f64 },
    #[error("covariance of {what}: {reason}")]
    CovarianceUnavailable { what: String, reason: String },
    #[error("covariance of time-varying parameter '{parameter}': only constant parameters and poses have one")]
    TimeVaryingCovariance { parameter: String },
    #[error(
        "sensor '{sensor}': constraint standard deviations must be {expected} values between {:e} and {:e}, got {got:?}",
        CONSTRAINT_STD_RANGE.0, CONSTRAINT_STD_RANGE.1
    )]
    InvalidConstraintStd { sensor: String, expected: usize, got: Vec<f64> },
    #[error("predict: the pose predicted at t={} is not finite (a set-point or reading too large for that horizon)", short(*.t))]
    NonFinitePrediction { t: f64 },
    #[error(
        "predict: t={} is {} s ahead of the newest pose, further than the maximum time gap ({gap} s) beyond which readings are rejected too",
        short(*.t), short(.t - .newest)
    )]
    PredictTooFarAhead { t: f64, newest: f64, gap: f64 },
}

pub type Result<T> = std::result::Result<T, Error>;

/// Standard deviations of a sensor's kinematic constraints (m/s, rad/s; default 0.01): outside,
/// σ² or its inverse over a residual's square leave the normal range of a double and the
/// error covariance of every later reading would be refused.
pub const CONSTRAINT_STD_RANGE: (f64, f64) = (1e-12, 1e12);

/// A number as a message shows it: plain in the usual range, in exponent form far from 1 (a
/// plain 1e-300 is three hundred zeros).
pub(crate) fn short(value: f64) -> String {
    if value != 0.0 && value.is_finite() && !(1e-4..1e16).contains(&value.abs()) {
        format!("{value:e}")
    } else {
        format!("{value}")
    }
}

/// "3", "2 or 3".
fn one_of(sizes: &[usize]) -> String {
    sizes.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(" or ")
}

/// `value` must be finite and positive: `what` names it in the error.
pub(crate) fn positive(what: impl Into<String>, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::OutOfRange { what: what.into(), expected: "a finite positive number".into(), value })
    }
}

/// `value` must lie in `[lo, hi]`: `what` names it in the error, with the allowed range.
pub(crate) fn within(what: impl Into<String>, value: f64, (lo, hi): (f64, f64)) -> Result<f64> {
    if value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(Error::OutOfRange { what: what.into(), expected: format!("between {lo:e} and {hi:e}"), value })
    }
}
