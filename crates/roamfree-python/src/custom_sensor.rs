//! Logical sensors whose error function is Python: a [`NumericSensor`] whose function calls back
//! into Python (taking the GIL for the call; the solver releases it while it runs, so the
//! callback can be called from the solver's threads).
//!
//! The callback is `error(state, previous, parameters, z) -> sequence of floats`, with `state`
//! and `previous` (the state at a relative sensor's previous reading, else `None`) tuples of
//! numpy arrays `(position (3,), orientation (4,) w x y z, velocity, angular_velocity,
//! acceleration, angular_acceleration)`, `parameters` a list of arrays in the spec's order and `z`
//! the reading. `roamfree.api` wraps the user's function into it.

use std::borrow::Cow;
use std::sync::Arc;

use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use roamfree_core::manifold::Domain;
use roamfree_core::sensors::{
    Evaluation, NumericSensor, Order, ParameterScope, ParameterSpec, SensorSpec, SensorState,
};

/// One parameter of a custom sensor: (suffix, domain name, dimension, nominal, typical, doc).
pub type ParameterTuple = (String, String, usize, Option<Vec<f64>>, Vec<f64>, String);

fn parse_order(order: &str) -> PyResult<Order> {
    Ok(match order {
        "POSE" => Order::Pose,
        "VELOCITY" => Order::Velocity,
        "ACCELERATION" => Order::Acceleration,
        "RELATIVE" => Order::Relative,
        other => {
            return Err(PyValueError::new_err(format!(
                "order must be POSE, VELOCITY, ACCELERATION or RELATIVE, got '{other}'"
            )))
        }
    })
}

fn parameter_spec(
    sensor: &str,
    (suffix, domain, dim, nominal, typical, doc): ParameterTuple,
) -> PyResult<ParameterSpec> {
    let domain = match (domain.as_str(), dim) {
        ("EUCLIDEAN", n) if n > 0 => Domain::Euclidean(n),
        ("QUATERNION", 4) => Domain::SO3,
        (d, n) => {
            return Err(PyValueError::new_err(format!(
                "sensor type '{sensor}': parameter '{suffix}': domain {d} of dimension {n} is not one of \
                 EUCLIDEAN (n > 0) or QUATERNION (4)"
            )))
        }
    };
    for (what, value) in [("nominal", nominal.as_deref()), ("typical", Some(typical.as_slice()))] {
        if let Some(v) = value {
            domain.validate(v).map_err(|e| {
                PyValueError::new_err(format!("sensor type '{sensor}': parameter '{suffix}': {what} value: {e}"))
            })?;
        }
    }
    Ok(ParameterSpec {
        suffix: Cow::Owned(suffix),
        domain,
        nominal: nominal.map(Cow::Owned),
        typical: Cow::Owned(typical),
        from_first_reading: false,
        scope: ParameterScope::Sensor,
        doc: Cow::Owned(doc),
    })
}

fn state_tuple<'py>(py: Python<'py>, s: &SensorState<f64>) -> Bound<'py, pyo3::types::PyTuple> {
    let q = &s.orientation;
    let arrays = [
        PyArray1::from_slice(py, s.position.as_slice()),
        PyArray1::from_slice(py, &[q.w, q.i, q.j, q.k]),
        PyArray1::from_slice(py, s.velocity.as_slice()),
        PyArray1::from_slice(py, s.angular_velocity.as_slice()),
        PyArray1::from_slice(py, s.acceleration.as_slice()),
        PyArray1::from_slice(py, s.angular_acceleration.as_slice()),
    ];
    pyo3::types::PyTuple::new(py, arrays).expect("a tuple of arrays")
}

/// The sensor model behind a Python error function.
pub fn python_sensor(
    name: String,
    summary: String,
    reading_dims: Vec<usize>,
    order: &str,
    parameters: Vec<ParameterTuple>,
    error: Py<PyAny>,
) -> PyResult<NumericSensor> {
    if reading_dims.is_empty() || reading_dims.contains(&0) {
        return Err(PyValueError::new_err(format!(
            "sensor type '{name}': reading_dims must be a non-empty list of positive sizes, got {reading_dims:?}"
        )));
    }
    let parameters: Vec<ParameterSpec> =
        parameters.into_iter().map(|p| parameter_spec(&name, p)).collect::<PyResult<_>>()?;
    let suffixes: Vec<&str> = parameters.iter().map(|p| p.suffix.as_ref()).collect();
    if let Some(dup) = suffixes.iter().enumerate().find(|(i, s)| suffixes[..*i].contains(s)).map(|(_, s)| s) {
        return Err(PyValueError::new_err(format!("sensor type '{name}': parameter '{dup}' listed twice")));
    }
    let spec = SensorSpec {
        name: Cow::Owned(name),
        summary: Cow::Owned(summary),
        reading: Cow::Borrowed("defined in Python"),
        equation: Cow::Borrowed("defined in Python"),
        reading_dims: Cow::Owned(reading_dims),
        order: parse_order(order)?,
        kinematic: false,
        quaternion_at: None,
        parameters: Cow::Owned(parameters),
        constraint_std: Cow::Borrowed(&[]),
    };
    let suffixes: Vec<String> = spec.parameters.iter().map(|p| p.suffix.to_string()).collect();
    let function = move |reading: &Evaluation<'_, f64>| -> Option<Vec<f64>> {
        Python::attach(|py| {
            let state = state_tuple(py, &reading.state);
            let previous = reading.previous.as_ref().map(|s| state_tuple(py, s));
            let values: Vec<Bound<'_, PyArray1<f64>>> =
                suffixes.iter().map(|s| PyArray1::from_slice(py, reading.parameters.get(s))).collect();
            let z = PyArray1::from_slice(py, reading.z);
            // the Python side catches and keeps the exception; here a failure is just no value
            let out = error.call1(py, (state, previous, values, z)).ok()?;
            out.extract::<Vec<f64>>(py).ok()
        })
    };
    Ok(NumericSensor::new(spec, Arc::new(function)))
}
