//! `roamfree._core.PoseGraph`: a pose-graph problem read from a g2o file (see
//! `roamfree_core::posegraph`). Parsing, solving and the diagnostics run with the GIL released.
//! Poses come out as `[x y θ]` (2-D) or `[x y z qw qx qy qz]` (3-D, quaternion w first; the
//! file stores x y z w).

use std::sync::Mutex;

use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use roamfree_core::posegraph::diagnostics::{self, IterationTimes, TraceRow};
use roamfree_core::posegraph::{
    G2oError, IndefiniteInformation, PoseGraph, PoseGraphError, PoseGraphOptions, PoseKind,
};
use roamfree_core::solve::{SolveStats, SolverOptions};

use super::{method_name, parse_method, termination_name, SolverError};

fn file_error(path: &str, err: PoseGraphError) -> PyErr {
    match err {
        PoseGraphError::File(G2oError::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(format!("{path}: no such file"))
        }
        PoseGraphError::File(G2oError::Io { source, .. }) => PyOSError::new_err(format!("{path}: {source}")),
        other => PyValueError::new_err(format!("{path}: {other}")),
    }
}

fn parse_information_option(name: &str) -> PyResult<IndefiniteInformation> {
    match name {
        "REJECT" => Ok(IndefiniteInformation::Reject),
        "NEAREST_PSD" => Ok(IndefiniteInformation::NearestPsd),
        "BLOCK_DIAGONAL" => Ok(IndefiniteInformation::BlockDiagonal),
        other => Err(PyValueError::new_err(format!(
            "indefinite_information: unknown option '{other}' (REJECT, NEAREST_PSD or BLOCK_DIAGONAL)"
        ))),
    }
}

fn stats_dict<'py>(py: Python<'py>, s: &SolveStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("method", method_name(s.method))?;
    d.set_item("iterations", s.iterations)?;
    d.set_item("rejected_steps", s.rejected_steps)?;
    d.set_item("initial_cost", s.initial_cost)?;
    d.set_item("final_cost", s.final_cost)?;
    d.set_item("seconds", s.seconds)?;
    d.set_item("termination", termination_name(s.termination))?;
    d.set_item("edges", s.factors)?;
    d.set_item("free_variables", s.free_variables)?;
    d.set_item("tangent_dim", s.tangent_dim)?;
    d.set_item("symbolic_factorizations", s.symbolic_factorizations)?;
    d.set_item("cg_iterations", s.cg_iterations)?;
    Ok(d)
}

/// Vertex ids (N,) and poses (N, 3) or (N, 7).
type IdsAndPoses<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray2<f64>>);
/// `(iteration, cost, step_max, step_norm, rejected_steps, termination)`.
type TraceTuple = (usize, f64, f64, f64, usize, &'static str);

#[pyclass(module = "roamfree._core", name = "PoseGraph")]
pub struct PyPoseGraph {
    inner: Mutex<PoseGraph>,
}

impl PyPoseGraph {
    fn with<R>(&self, f: impl FnOnce(&mut PoseGraph) -> R) -> R {
        let mut guard = self.inner.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        f(&mut guard)
    }

    /// [`Self::with`] on the solver's thread pool, which survives a fork (see [`crate::thread_pool`]).
    fn solve_with<R: Send>(&self, f: impl FnOnce(&mut PoseGraph) -> R + Send) -> R {
        crate::thread_pool::install(|| self.with(f))
    }

    fn solver_options(
        method: &str,
        max_iterations: usize,
        function_tolerance: Option<f64>,
        step_tolerance: Option<f64>,
    ) -> PyResult<SolverOptions> {
        let mut options = SolverOptions { method: parse_method(method)?, max_iterations, ..SolverOptions::default() };
        for (name, value, slot) in [
            ("function_tolerance", function_tolerance, &mut options.function_tolerance),
            ("step_tolerance", step_tolerance, &mut options.step_tolerance),
        ] {
            if let Some(v) = value {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(PyValueError::new_err(format!("{name} must be finite and >= 0, got {v}")));
                }
                *slot = v;
            }
        }
        Ok(options)
    }
}

#[pymethods]
impl PyPoseGraph {
    /// Read a g2o file; `indefinite_information` is REJECT, NEAREST_PSD or BLOCK_DIAGONAL.
    #[staticmethod]
    #[pyo3(signature = (path, indefinite_information = "REJECT"))]
    fn load(py: Python<'_>, path: &str, indefinite_information: &str) -> PyResult<Self> {
        let options = PoseGraphOptions { indefinite_information: parse_information_option(indefinite_information)? };
        let problem = py.detach(|| PoseGraph::load(path, &options)).map_err(|e| file_error(path, e))?;
        Ok(Self { inner: Mutex::new(problem) })
    }

    /// Solve from the current poses with the GIL released; returns the solver's statistics.
    #[pyo3(signature = (method, max_iterations, function_tolerance = None, step_tolerance = None))]
    fn optimize<'py>(
        &self,
        py: Python<'py>,
        method: &str,
        max_iterations: usize,
        function_tolerance: Option<f64>,
        step_tolerance: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let options = Self::solver_options(method, max_iterations, function_tolerance, step_tolerance)?;
        let stats = py
            .detach(|| {
                std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.solve_with(|p| p.optimize(&options))))
                    .map_err(|_| PyRuntimeError::new_err("internal error in roamfree-core's solver (please report)"))
            })?
            .map_err(|e| SolverError::new_err(e.to_string()))?;
        stats_dict(py, &stats)
    }

    fn cost(&self) -> f64 {
        self.solve_with(|p| p.cost())
    }

    /// `(ids (N,), poses (N, 3) or (N, 7))` in file order.
    fn poses<'py>(&self, py: Python<'py>) -> PyResult<IdsAndPoses<'py>> {
        let (ids, rows): (Vec<i64>, Vec<Vec<f64>>) =
            self.with(|p| p.poses().into_iter().map(|(id, x)| (id as i64, x.to_vec())).unzip());
        let poses = PyArray2::from_vec2(py, &rows).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok((PyArray1::from_vec(py, ids), poses))
    }

    /// Write the current poses and the edges (as read) to a g2o file.
    fn save(&self, py: Python<'_>, path: &str) -> PyResult<()> {
        py.detach(|| self.with(|p| p.save(path))).map_err(|e| file_error(path, PoseGraphError::File(e)))
    }

    /// Back to the file's initial poses.
    fn reset(&self) {
        self.with(|p| p.reset())
    }

    /// dimension, vertex and edge counts, fixed ids, repaired edges, skipped tags.
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        self.with(|p| -> PyResult<()> {
            d.set_item("dimension", if p.kind() == PoseKind::Planar { 2 } else { 3 })?;
            d.set_item("vertices", p.vertex_count())?;
            d.set_item("edges", p.edge_count())?;
            d.set_item("fixed_ids", p.fixed_ids())?;
            d.set_item("repaired_edges", p.repaired_edges())?;
            d.set_item("skipped", p.source().skipped.clone())?;
            Ok(())
        })?;
        Ok(d)
    }

    /// Per-iteration `(iteration, cost, step_max, step_norm, rejected_steps, termination)`,
    /// replayed from the current poses (see `roamfree_core::posegraph::diagnostics::trace`).
    #[pyo3(signature = (method, max_iterations, function_tolerance = None, step_tolerance = None))]
    fn trace(
        &self,
        py: Python<'_>,
        method: &str,
        max_iterations: usize,
        function_tolerance: Option<f64>,
        step_tolerance: Option<f64>,
    ) -> PyResult<Vec<TraceTuple>> {
        let options = Self::solver_options(method, max_iterations, function_tolerance, step_tolerance)?;
        let rows: Vec<TraceRow> = py
            .detach(|| self.solve_with(|p| diagnostics::trace(p, &options)))
            .map_err(|e| SolverError::new_err(e.to_string()))?;
        Ok(rows
            .into_iter()
            .map(|r| (r.iteration, r.cost, r.step_max, r.step_norm, r.rejected_steps, termination_name(r.termination)))
            .collect())
    }

    /// Median seconds of one linearization, one cost evaluation and one warm Gauss-Newton
    /// iteration at the current poses.
    fn time_parts<'py>(&self, py: Python<'py>, repeats: usize) -> PyResult<Bound<'py, PyDict>> {
        let t: IterationTimes = py
            .detach(|| self.solve_with(|p| diagnostics::time_parts(p, repeats)))
            .map_err(|e| SolverError::new_err(e.to_string()))?;
        let d = PyDict::new(py);
        d.set_item("linearize", t.linearize)?;
        d.set_item("cost", t.cost)?;
        d.set_item("iteration", t.iteration)?;
        Ok(d)
    }
}
