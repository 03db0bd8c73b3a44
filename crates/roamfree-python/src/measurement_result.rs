//! `roamfree.MeasurementResult`: what `add_measurement` did with a reading, built here so that
//! a reading costs the Python layer no object construction of its own.
//!
//! The status and reason are the Python enums of `roamfree.api_types` (`MeasurementStatus`,
//! `RejectReason`), which that module hands over at its import ([`_register_measurement_results`]).
//! The results that carry no pose times (waiting, each rejection) are one shared instance each,
//! `api_types._OUTCOMES`, keyed by the core's stable names; an attached reading gets a new
//! instance holding its pose times.

use pyo3::basic::CompareOp;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyDict, PyString, PyTuple};

use roamfree_core::graph::Outcome;

/// What :meth:`FusionProblem.add_measurement` did with a reading.
///
/// Compares equal to its :class:`MeasurementStatus`, so ``RF.add_measurement(...) ==
/// MeasurementStatus.ATTACHED`` reads naturally. Immutable; ``status``, ``reason`` (why it was
/// rejected, ``None`` unless REJECTED) and ``pose_times`` (timestamps of the pose nodes the edge
/// was attached to, empty unless ATTACHED).
#[pyclass(module = "roamfree", name = "MeasurementResult", frozen)]
pub struct MeasurementResult {
    status: Py<PyAny>,
    reason: Py<PyAny>,
    pose_times: Py<PyTuple>,
}

#[pymethods]
impl MeasurementResult {
    #[new]
    #[pyo3(signature = (status, reason=None, pose_times=None))]
    fn new(
        py: Python<'_>,
        status: Py<PyAny>,
        reason: Option<Py<PyAny>>,
        pose_times: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let pose_times = match pose_times {
            Some(times) => PyTuple::new(py, times.try_iter()?.collect::<PyResult<Vec<_>>>()?)?.unbind(),
            None => PyTuple::empty(py).unbind(),
        };
        Ok(Self { status, reason: reason.unwrap_or_else(|| py.None()), pose_times })
    }

    #[getter]
    fn status(&self, py: Python<'_>) -> Py<PyAny> {
        self.status.clone_ref(py)
    }

    #[getter]
    fn reason(&self, py: Python<'_>) -> Py<PyAny> {
        self.reason.clone_ref(py)
    }

    #[getter]
    fn pose_times(&self, py: Python<'_>) -> Py<PyTuple> {
        self.pose_times.clone_ref(py)
    }

    #[classattr]
    fn __match_args__() -> (&'static str, &'static str, &'static str) {
        ("status", "reason", "pose_times")
    }

    /// Equal to a status (a `MeasurementStatus` or its string) when the status is that one; to
    /// another result when all three fields are equal.
    fn __richcmp__(&self, other: &Bound<'_, PyAny>, op: CompareOp) -> PyResult<Py<PyAny>> {
        let py = other.py();
        let equal = match op {
            CompareOp::Eq | CompareOp::Ne => {
                if other.is_instance_of::<PyString>() {
                    self.status.bind(py).eq(other)?
                } else if let Ok(other) = other.cast::<MeasurementResult>() {
                    let other = other.get();
                    self.status.bind(py).eq(&other.status)?
                        && self.reason.bind(py).eq(&other.reason)?
                        && self.pose_times.bind(py).eq(&other.pose_times)?
                } else {
                    return Ok(py.NotImplemented());
                }
            }
            _ => return Ok(py.NotImplemented()),
        };
        Ok(PyBool::new(py, equal == matches!(op, CompareOp::Eq)).to_owned().into_any().unbind())
    }

    /// Equal objects hash equal, and a result equals its bare status.
    fn __hash__(&self, py: Python<'_>) -> PyResult<isize> {
        self.status.bind(py).hash()
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!(
            "MeasurementResult(status={}, reason={}, pose_times={})",
            self.status.bind(py).repr()?,
            self.reason.bind(py).repr()?,
            self.pose_times.bind(py).repr()?
        ))
    }

    /// Pickled as the constructor's call with the three fields.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let fields = (self.status.clone_ref(py), self.reason.clone_ref(py), self.pose_times.clone_ref(py));
        PyTuple::new(py, [py.get_type::<MeasurementResult>().into_any(), fields.into_pyobject(py)?.into_any()])
    }
}

/// What [`_register_measurement_results`] was given: the status of an attached reading, and the shared results by
/// the core's names. Set once, when `roamfree.api_types` is imported (before any reading can
/// come in), so that no first reading initializes them lazily (a lazy initialization that a
/// `fork` from another thread interrupted would leave the child's cell locked for good).
static ATTACHED: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
static SHARED: PyOnceLock<Py<PyDict>> = PyOnceLock::new();

/// `_core._register_measurement_results(attached, shared)`: called once by `roamfree.api_types`
/// with `MeasurementStatus.ATTACHED` and the results without pose times by name (`"WAITING"`,
/// each rejection's stable name). A second call keeps the first objects.
#[pyfunction]
pub fn _register_measurement_results(py: Python<'_>, attached: Py<PyAny>, shared: Py<PyDict>) {
    let _ = ATTACHED.set(py, attached);
    let _ = SHARED.set(py, shared);
}

fn registered<'a, T>(py: Python<'_>, cell: &'a PyOnceLock<T>) -> PyResult<&'a T> {
    cell.get(py).ok_or_else(|| {
        pyo3::exceptions::PyRuntimeError::new_err(
            "roamfree._core: the measurement results are registered by importing roamfree.api_types",
        )
    })
}

/// The result object of an outcome.
pub fn result_object(py: Python<'_>, outcome: Outcome) -> PyResult<Bound<'_, PyAny>> {
    match outcome {
        Outcome::Attached { pose_times, .. } => {
            let status = registered(py, &ATTACHED)?.clone_ref(py);
            let result =
                MeasurementResult { status, reason: py.None(), pose_times: PyTuple::new(py, pose_times)?.unbind() };
            Ok(Bound::new(py, result)?.into_any())
        }
        Outcome::Waiting => shared(py, "WAITING"),
        Outcome::Rejected(reason) => shared(py, reason.name()),
    }
}

fn shared<'py>(py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyAny>> {
    registered(py, &SHARED)?.bind(py).get_item(key)?.ok_or_else(|| {
        pyo3::exceptions::PyRuntimeError::new_err(format!("roamfree.api_types._OUTCOMES has no result '{key}'"))
    })
}
