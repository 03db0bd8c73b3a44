//! `roamfree._core`: the thin PyO3 binding of roamfree-core.
//!
//! It converts (numpy arrays in, numpy arrays out), maps core errors to Python exceptions and
//! releases the GIL while the solver runs. Argument checks live in the core, so that they hold
//! for every front end; the Python package on top adds the user-facing conveniences (enums,
//! degrees, variances instead of matrices) and the documentation.
//!
//! Every call that solves (estimate, covariances, pose-graph optimization) runs on the thread
//! pool of [`thread_pool`], which a forked child rebuilds: a problem used before `fork` keeps
//! working in the child.

mod posegraph;
mod thread_pool;

/// The core allocates many small buffers per reading and per update (a factor's Jacobian, a
/// reading's vectors, the window's bookkeeping); mimalloc serves them from per-thread free lists
/// where the system allocator spends a quarter of `add_measurement` in its bins. Python's own
/// objects are unaffected: only Rust's allocations go through it.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod custom_sensor;
mod measurement_result;

use std::sync::{Arc, Mutex};

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyKeyError, PyNotImplementedError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyFloat};

use roamfree_core::graph::RejectReason;
use roamfree_core::manifold::Domain;
use roamfree_core::nalgebra::DMatrix;
use roamfree_core::params::{ProcessModel, TimeDependency};
use roamfree_core::sensors::{registry, Order, ParameterScope};
use roamfree_core::solve::{KernelShape, RobustKernel, SolverMethod, SolverOptions, Termination};
use roamfree_core::{Error, FusionProblem, ProblemConfig};

/// Timestamps (N,) with one row of values per timestamp (N, k).
type TimedArrays<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>);

create_exception!(_core, SolverError, PyRuntimeError, "The solver could not solve the problem as posed.");

fn to_py(err: Error) -> PyErr {
    let msg = err.to_string();
    match err {
        Error::UnknownSensor { .. } | Error::UnknownParameter { .. } => PyKeyError::new_err(msg),
        Error::Solve(_) | Error::NotDetermined { .. } | Error::CovarianceUnavailable { .. } => {
            SolverError::new_err(msg)
        }
        Error::TimeVaryingCovariance { .. } => PyNotImplementedError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

fn parse_method(name: &str) -> PyResult<SolverMethod> {
    match name {
        "GAUSS_NEWTON" => Ok(SolverMethod::GaussNewton),
        "LEVENBERG_MARQUARDT" => Ok(SolverMethod::LevenbergMarquardt),
        "DOGLEG" => Ok(SolverMethod::Dogleg),
        "PCG" => Ok(SolverMethod::Pcg),
        "INCREMENTAL" => Ok(SolverMethod::Incremental),
        other => Err(PyValueError::new_err(format!(
            "solver: unknown method '{other}' (GAUSS_NEWTON, LEVENBERG_MARQUARDT, DOGLEG, PCG or INCREMENTAL)"
        ))),
    }
}

fn method_name(method: SolverMethod) -> &'static str {
    match method {
        SolverMethod::GaussNewton => "GAUSS_NEWTON",
        SolverMethod::LevenbergMarquardt => "LEVENBERG_MARQUARDT",
        SolverMethod::Dogleg => "DOGLEG",
        SolverMethod::Pcg => "PCG",
        SolverMethod::Incremental => "INCREMENTAL",
    }
}

/// A kernel from its name and scale; errors name the sensor it was meant for.
fn parse_kernel(sensor: &str, name: Option<&str>, k: f64) -> PyResult<Option<RobustKernel>> {
    let shape = match name {
        None => return Ok(None),
        Some("HUBER") => KernelShape::Huber,
        Some("CAUCHY") => KernelShape::Cauchy,
        Some(other) => {
            return Err(PyValueError::new_err(format!(
                "sensor '{sensor}': unknown robust kernel '{other}' (HUBER, CAUCHY or None)"
            )))
        }
    };
    RobustKernel::new(shape, k).map(Some).map_err(|e| PyValueError::new_err(format!("sensor '{sensor}': {e}")))
}

fn to_numpy<'py>(py: Python<'py>, m: &DMatrix<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows: Vec<Vec<f64>> = (0..m.nrows()).map(|r| m.row(r).iter().copied().collect()).collect();
    PyArray2::from_vec2(py, &rows).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

fn parse_domain(name: &str, dim: Option<usize>) -> PyResult<Domain> {
    Ok(match (name, dim) {
        ("EUCLIDEAN", Some(n)) if n > 0 => Domain::Euclidean(n),
        ("QUATERNION", _) => Domain::SO3,
        ("SE3", _) => Domain::SE3,
        _ => return Err(PyValueError::new_err(format!("unknown parameter domain '{name}'"))),
    })
}

fn termination_name(t: Termination) -> &'static str {
    match t {
        Termination::MaxIterations => "max_iterations",
        Termination::CostConverged => "cost_converged",
        Termination::AbsoluteCostConverged => "absolute_cost_converged",
        Termination::GradientConverged => "gradient_converged",
        Termination::StepConverged => "step_converged",
        Termination::NothingToSolve => "nothing_to_solve",
        Termination::NoDescent => "no_descent",
        Termination::LinearizationConverged => "linearization_converged",
    }
}

fn matrix(a: &PyReadonlyArray2<'_, f64>) -> DMatrix<f64> {
    let a = a.as_array();
    DMatrix::from_fn(a.nrows(), a.ncols(), |r, c| a[(r, c)])
}

/// The core problem behind a lock: readings may be added from any Python thread.
#[pyclass(module = "roamfree._core")]
struct Problem {
    inner: Mutex<FusionProblem>,
    /// Held for a whole estimate: one solve at a time (the solver and its caches move into the
    /// job), while readings keep coming in under `inner`.
    estimating: Mutex<()>,
}

impl Problem {
    /// Run `f` on the locked problem. A panic in the core is a bug; it is reported as a
    /// `RuntimeError` instead of unwinding into Python, and the lock is recovered so that the
    /// problem stays usable (the core validates before it mutates, so a panic leaves it whole).
    fn with<R>(&self, f: impl FnOnce(&mut FusionProblem) -> Result<R, Error>) -> PyResult<R> {
        let mut guard = self.inner.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f(&mut guard))) {
            Ok(result) => result.map_err(to_py),
            Err(panic) => {
                let what = panic
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                Err(PyRuntimeError::new_err(format!("internal error in roamfree-core (please report): {what}")))
            }
        }
    }
}

#[pymethods]
impl Problem {
    #[new]
    #[pyo3(signature = (t0, x0, solver, x0_fixed=true, fixed_lag_length=None, keep_history=true, max_time_gap=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        t0: f64,
        x0: Vec<f64>,
        solver: &str,
        x0_fixed: bool,
        fixed_lag_length: Option<f64>,
        keep_history: bool,
        max_time_gap: Option<f64>,
    ) -> PyResult<Self> {
        let config = ProblemConfig {
            t0,
            x0,
            x0_fixed,
            fixed_lag_length,
            keep_history,
            max_time_gap,
            solver: SolverOptions { method: parse_method(solver)?, ..SolverOptions::default() },
        };
        Ok(Self { inner: Mutex::new(FusionProblem::new(config).map_err(to_py)?), estimating: Mutex::new(()) })
    }

    fn set_solver(&self, solver: &str) -> PyResult<()> {
        let method = parse_method(solver)?;
        self.with(|p| {
            p.set_solver_method(method);
            Ok(())
        })
    }

    /// The stop rules (see roamfree_core::solve::stopping); 0 disables a rule.
    fn set_tolerances(
        &self,
        function_tolerance: f64,
        step_tolerance: f64,
        absolute_function_tolerance: f64,
        gradient_tolerance: f64,
    ) -> PyResult<()> {
        for (name, v) in [
            ("function_tolerance", function_tolerance),
            ("step_tolerance", step_tolerance),
            ("absolute_function_tolerance", absolute_function_tolerance),
            ("gradient_tolerance", gradient_tolerance),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(PyValueError::new_err(format!("{name} must be a finite number >= 0, got {v}")));
            }
        }
        self.with(|p| {
            let o = p.solver_options_mut();
            o.function_tolerance = function_tolerance;
            o.step_tolerance = step_tolerance;
            o.absolute_function_tolerance = absolute_function_tolerance;
            o.gradient_tolerance = gradient_tolerance;
            Ok(())
        })
    }

    /// INCREMENTAL's relinearization threshold on ‖x ⊟ θ̄‖∞ (see roamfree_core::solve::relinearization).
    fn set_relinearization_threshold(&self, threshold: f64) -> PyResult<()> {
        if !(threshold.is_finite() && threshold >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "relinearization threshold must be a finite number >= 0, got {threshold}"
            )));
        }
        self.with(|p| {
            p.solver_options_mut().relinearization_threshold = threshold;
            Ok(())
        })
    }

    /// PCG's stop rule: relative residual and iteration cap per linear solve (None: 10·n).
    #[pyo3(signature = (relative_tolerance, max_iterations=None))]
    fn set_pcg_options(&self, relative_tolerance: f64, max_iterations: Option<usize>) -> PyResult<()> {
        if !(relative_tolerance.is_finite() && relative_tolerance > 0.0 && relative_tolerance < 1.0) {
            return Err(PyValueError::new_err(format!(
                "PCG relative_tolerance must be in (0, 1), got {relative_tolerance}"
            )));
        }
        if max_iterations == Some(0) {
            return Err(PyValueError::new_err("PCG max_iterations must be at least 1 (or None for 10·n)"));
        }
        self.with(|p| {
            let o = &mut p.solver_options_mut().pcg;
            o.relative_tolerance = relative_tolerance;
            o.max_iterations = max_iterations;
            Ok(())
        })
    }

    /// kernel: "HUBER", "CAUCHY" or None; k in standard deviations of the whitened residual.
    #[pyo3(signature = (sensor, kernel, k))]
    fn set_robust_kernel(&self, sensor: &str, kernel: Option<&str>, k: f64) -> PyResult<()> {
        let kernel = parse_kernel(sensor, kernel, k)?;
        self.with(|p| p.set_robust_kernel(sensor, kernel))
    }

    /// (kernel name or None, k or None) of a sensor.
    fn robust_kernel(&self, sensor: &str) -> PyResult<(Option<&'static str>, Option<f64>)> {
        let kernel = self.with(|p| p.robust_kernel(sensor))?;
        Ok(kernel.map_or((None, None), |k| (Some(k.shape().name()), Some(k.scale()))))
    }

    fn parameter_covariance<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let cov = py.detach(|| thread_pool::install(|| self.with(|p| p.parameter_covariance(name))))?;
        to_numpy(py, &cov)
    }

    /// (time of the nearest pose node, 6×6 covariance on [δp world, δθ body]).
    fn pose_covariance<'py>(&self, py: Python<'py>, t: f64) -> PyResult<(f64, Bound<'py, PyArray2<f64>>)> {
        let (node, cov) = py.detach(|| thread_pool::install(|| self.with(|p| p.pose_covariance(t))))?;
        Ok((node, to_numpy(py, &cov)?))
    }

    /// A sensor type whose error function is Python (see `custom_sensor`), for this problem.
    #[pyo3(signature = (name, summary, reading_dims, order, parameters, error))]
    fn register_sensor_type(
        &self,
        name: String,
        summary: String,
        reading_dims: Vec<usize>,
        order: &str,
        parameters: Vec<custom_sensor::ParameterTuple>,
        error: Py<PyAny>,
    ) -> PyResult<()> {
        let kind = custom_sensor::python_sensor(name, summary, reading_dims, order, parameters, error)?;
        self.with(|p| p.register_sensor_kind(Arc::new(kind)))
    }

    fn add_sensor(&self, name: &str, sensor_type: &str, master: bool) -> PyResult<()> {
        self.with(|p| p.add_sensor(name, sensor_type, master))
    }

    fn sensor_names(&self) -> PyResult<Vec<String>> {
        self.with(|p| Ok(p.sensor_names()))
    }

    fn set_sensor_displacement(&self, sensor: &str, value: Vec<f64>, fixed: bool) -> PyResult<()> {
        self.with(|p| p.set_sensor_displacement(sensor, &value, fixed))
    }

    fn set_sensor_misalignment(&self, sensor: &str, q: Vec<f64>, fixed: bool) -> PyResult<()> {
        self.with(|p| p.set_sensor_misalignment(sensor, &q, fixed))
    }

    fn share_geometric_parameters(&self, sensor: &str, from: &str) -> PyResult<()> {
        self.with(|p| p.share_geometric_parameters(sensor, from))
    }

    fn set_constraint_std(&self, sensor: &str, std: Vec<f64>) -> PyResult<()> {
        self.with(|p| p.set_constraint_std(sensor, &std))
    }

    #[pyo3(signature = (name, domain, dim, value, fixed))]
    fn add_parameter(
        &self,
        name: &str,
        domain: &str,
        dim: Option<usize>,
        value: Vec<f64>,
        fixed: bool,
    ) -> PyResult<()> {
        let d = parse_domain(domain, dim)?;
        self.with(|p| p.add_parameter(name, d, &value, fixed))
    }

    #[pyo3(signature = (name, t=None))]
    fn get_parameter<'py>(&self, py: Python<'py>, name: &str, t: Option<f64>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let v = self.with(|p| match t {
            Some(t) => p.get_parameter_at(name, t),
            None => p.get_parameter(name),
        })?;
        Ok(PyArray1::from_vec(py, v))
    }

    /// time: "LIMITED_BANDWIDTH" (rate = bandwidth Hz, a) or "LINEAR_INTERPOLATION" (rate =
    /// spacing s); process: "NONE", "RANDOM_WALK" (cov per second), "GAUSS_MARKOV" (tau, cov).
    #[pyo3(signature = (name, domain, dim, value, fixed, time, rate, a, process, process_cov, tau))]
    #[allow(clippy::too_many_arguments)]
    fn add_time_varying_parameter(
        &self,
        name: &str,
        domain: &str,
        dim: Option<usize>,
        value: Vec<f64>,
        fixed: bool,
        time: &str,
        rate: f64,
        a: usize,
        process: &str,
        process_cov: Option<PyReadonlyArray2<'_, f64>>,
        tau: Option<f64>,
    ) -> PyResult<()> {
        let d = parse_domain(domain, dim)?;
        let time = match time {
            "LIMITED_BANDWIDTH" => TimeDependency::LimitedBandwidth { bandwidth: rate, a },
            "LINEAR_INTERPOLATION" => TimeDependency::LinearInterpolation { spacing: rate },
            other => {
                return Err(PyValueError::new_err(format!("parameter '{name}': unknown time dependency '{other}'")))
            }
        };
        let cov = process_cov.map(|c| matrix(&c));
        let need_cov = || {
            cov.clone().ok_or_else(|| PyValueError::new_err(format!("parameter '{name}': {process} needs process_cov")))
        };
        let process = match process {
            "NONE" => ProcessModel::None,
            "RANDOM_WALK" => ProcessModel::RandomWalk { q: need_cov()? },
            "GAUSS_MARKOV" => ProcessModel::GaussMarkov {
                tau: tau.ok_or_else(|| PyValueError::new_err(format!("parameter '{name}': GAUSS_MARKOV needs tau")))?,
                sigma: need_cov()?,
            },
            other => return Err(PyValueError::new_err(format!("parameter '{name}': unknown process model '{other}'"))),
        };
        self.with(|p| p.add_time_varying_parameter(name, d, &value, fixed, time, process))
    }

    /// Degrees of freedom of a parameter (the size of its covariance).
    fn parameter_tangent_dim(&self, name: &str) -> PyResult<usize> {
        self.with(|p| Ok(p.parameter_domain(name)?.tangent_dim()))
    }

    fn is_time_varying(&self, name: &str) -> PyResult<bool> {
        self.with(|p| p.is_time_varying(name))
    }

    fn parameter_samples<'py>(&self, py: Python<'py>, name: &str) -> PyResult<TimedArrays<'py>> {
        let (t, x) = self.with(|p| p.parameter_samples(name))?;
        let values = PyArray2::from_vec2(py, &x).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok((PyArray1::from_vec(py, t), values))
    }

    #[pyo3(signature = (name, value, cov, t=None))]
    fn add_parameter_prior(
        &self,
        name: &str,
        value: Vec<f64>,
        cov: PyReadonlyArray2<'_, f64>,
        t: Option<f64>,
    ) -> PyResult<()> {
        let cov = matrix(&cov);
        self.with(|p| p.add_parameter_prior(name, &value, &cov, t))
    }

    fn add_pose_prior(&self, t: f64, pose: Vec<f64>, cov: PyReadonlyArray2<'_, f64>) -> PyResult<f64> {
        let cov = matrix(&cov);
        self.with(|p| p.add_pose_prior(t, &pose, &cov))
    }

    fn share_parameter(&self, from: &str, to: &str) -> PyResult<()> {
        self.with(|p| p.share_parameter(from, to))
    }

    fn set_parameter(&self, name: &str, value: Vec<f64>) -> PyResult<()> {
        self.with(|p| p.set_parameter(name, &value))
    }

    fn set_parameter_fixed(&self, name: &str, fixed: bool) -> PyResult<()> {
        self.with(|p| p.set_parameter_fixed(name, fixed))
    }

    fn is_parameter_fixed(&self, name: &str) -> PyResult<bool> {
        self.with(|p| p.is_parameter_fixed(name))
    }

    fn parameter_names(&self) -> PyResult<Vec<String>> {
        self.with(|p| Ok(p.parameter_names()))
    }

    /// Add a reading: `t` a float, `z` a contiguous float64 vector, `cov` a contiguous float64
    /// matrix (what the Python layer converts every accepted form to). Returns
    /// a `roamfree.MeasurementResult`.
    fn add_measurement<'py>(
        &self,
        py: Python<'py>,
        sensor: &str,
        t: f64,
        z: PyReadonlyArray1<'py, f64>,
        cov: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (z, cov) = (z.as_slice()?, matrix(&cov));
        let outcome = self.with(|p| p.add_measurement(sensor, t, z, &cov))?;
        measurement_result::result_object(py, outcome)
    }

    /// [`Self::add_measurement`] for arguments already in its form (a Python float `t`, or a
    /// subclass of it such as `numpy.float64`, read as the float it is,
    /// contiguous float64 arrays `z` of one dimension and `cov` of two), without converting
    /// anything: `None` if any is not, before anything is added (the caller converts them and
    /// calls `add_measurement`).
    fn add_measurement_as_is<'py>(
        &self,
        py: Python<'py>,
        sensor: &str,
        t: &Bound<'py, PyAny>,
        z: &Bound<'py, PyAny>,
        cov: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let (Ok(t), Ok(z), Ok(cov)) = (t.cast::<PyFloat>(), z.cast::<PyArray1<f64>>(), cov.cast::<PyArray2<f64>>())
        else {
            return Ok(None);
        };
        let (rows, cols) = (cov.shape()[0], cov.shape()[1]);
        // SAFETY: the arrays are read, not kept, while this thread holds the GIL and runs no
        // Python code (the core calls none), so nothing writes to them meanwhile: numpy's
        // borrow bookkeeping (a global table, looked up twice per array) is not needed for
        // that. `as_slice` refuses arrays that are not contiguous.
        let (Ok(z), Ok(c)) = (unsafe { z.as_slice() }, unsafe { cov.as_slice() }) else {
            return Ok(None);
        };
        let cov = DMatrix::from_row_slice(rows, cols, c);
        let t = t.value();
        let outcome = self.with(|p| p.add_measurement(sensor, t, z, &cov))?;
        measurement_result::result_object(py, outcome).map(Some)
    }

    /// Returns whether the set-point is kept (false: superseded before it could apply).
    fn add_control(&self, sensor: &str, t: f64, u: Vec<f64>) -> PyResult<bool> {
        self.with(|p| p.add_control(sensor, t, &u))
    }

    fn control_count(&self, sensor: &str) -> PyResult<usize> {
        self.with(|p| p.control_count(sensor))
    }

    #[pyo3(signature = (sensor, threshold=None))]
    fn set_consensus(&self, sensor: &str, threshold: Option<f64>) -> PyResult<()> {
        self.with(|p| p.set_consensus(sensor, threshold))
    }

    #[pyo3(signature = (sensor, chi2=None))]
    fn set_gate(&self, sensor: &str, chi2: Option<f64>) -> PyResult<()> {
        self.with(|p| p.set_gate(sensor, chi2))
    }

    /// [(sensor, t, disabled, estimate_time)]
    fn consensus_events(&self) -> PyResult<Vec<(String, f64, bool, f64)>> {
        self.with(|p| {
            Ok(p.consensus_events().iter().map(|e| (e.sensor.clone(), e.t, e.disabled, e.estimate_time)).collect())
        })
    }

    fn predict_constant_acceleration<'py>(&self, py: Python<'py>, t: f64) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = self.with(|p| p.predict_constant_acceleration(t))?;
        Ok(PyArray1::from_vec(py, x))
    }

    fn set_sensor_interpolation(&self, sensor: &str, interpolate: bool) -> PyResult<()> {
        self.with(|p| p.set_sensor_interpolation(sensor, interpolate))
    }

    fn set_sensor_enabled(&self, sensor: &str, enabled: bool) -> PyResult<()> {
        self.with(|p| p.set_sensor_enabled(sensor, enabled))
    }

    fn predict_pose<'py>(&self, py: Python<'py>, t: f64) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = self.with(|p| p.predict_pose(t))?;
        Ok(PyArray1::from_vec(py, x))
    }

    fn counts<'py>(&self, py: Python<'py>, sensor: &str) -> PyResult<Bound<'py, PyDict>> {
        let c = self.with(|p| p.counts(sensor).cloned())?;
        let d = PyDict::new(py);
        d.set_item("attached", c.attached)?;
        d.set_item("waiting", c.waiting)?;
        d.set_item("rejected", c.rejected_total())?;
        d.set_item("rejected_reasons", c.rejected.into_iter().map(|(r, n)| (r.name(), n)).collect::<Vec<_>>())?;
        Ok(d)
    }

    /// Solve on a snapshot of the graph with the GIL and the problem's lock released, so that
    /// other threads keep adding readings meanwhile; returns the newest pose.
    fn estimate<'py>(&self, py: Python<'py>, iterations: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let pose = py.detach(|| {
            thread_pool::install(|| {
                // one estimate at a time; readings keep coming in meanwhile under `inner`
                let _turn = self.estimating.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
                let mut job = self.with(|p| p.begin_estimate(iterations))?;
                let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| job.run()))
                    .map_err(|_| PyRuntimeError::new_err("internal error in roamfree-core's solver (please report)"))?;
                self.with(|p| p.finish_estimate(job, result))
            })
        })?;
        Ok(PyArray1::from_vec(py, pose))
    }

    /// Poses that read an undetermined parameter wait outside the window (None: never).
    #[pyo3(signature = (std_threshold, max_poses))]
    fn set_deferred_marginalization(&self, std_threshold: Option<f64>, max_poses: usize) -> PyResult<()> {
        self.with(|p| p.set_deferred_marginalization(std_threshold, max_poses))
    }

    /// Factors touching a marginal prior's variables take their Jacobians at its linearization point.
    fn set_first_estimate_jacobians(&self, on: bool) -> PyResult<()> {
        self.with(|p| {
            p.set_first_estimate_jacobians(on);
            Ok(())
        })
    }

    fn first_estimate_jacobians(&self) -> PyResult<bool> {
        self.with(|p| Ok(p.graph().first_estimate_jacobians()))
    }

    fn deferred_poses(&self) -> PyResult<usize> {
        self.with(|p| Ok(p.graph().deferred_poses()))
    }

    fn window_info(&self) -> PyResult<(f64, usize, usize)> {
        self.with(|p| Ok((p.graph().window_start(), p.graph().marginalizations(), p.graph().pose_count())))
    }

    fn full_trajectory<'py>(&self, py: Python<'py>) -> PyResult<TimedArrays<'py>> {
        let (t, x) = self.with(|p| Ok(p.graph().full_trajectory()))?;
        let poses = PyArray2::from_vec2(py, &x).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok((PyArray1::from_vec(py, t), poses))
    }

    fn newest_pose<'py>(&self, py: Python<'py>) -> PyResult<(f64, Bound<'py, PyArray1<f64>>)> {
        let (t, x) = self.with(|p| Ok(p.newest_pose()))?;
        Ok((t, PyArray1::from_vec(py, x)))
    }

    fn trajectory<'py>(&self, py: Python<'py>) -> PyResult<TimedArrays<'py>> {
        let (t, x) = self.with(|p| Ok(p.trajectory()))?;
        let poses = PyArray2::from_vec2(py, &x).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok((PyArray1::from_vec(py, t), poses))
    }

    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let (s, slide, deferred) =
            self.with(|p| Ok((p.last_stats().cloned(), p.graph().last_slide(), p.graph().deferred_poses())))?;
        let Some(s) = s else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("marginalized_poses", slide.marginalized_poses)?;
        d.set_item("slide_postponed", slide.postponed)?;
        d.set_item("marginalized_unconverged", slide.unconverged)?;
        d.set_item("deferred_poses", deferred)?;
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
        d.set_item("damped_steps", s.damped_steps)?;
        d.set_item("relinearized_edges", s.relinearized_factors)?;
        let timings = PyDict::new(py);
        timings.set_item("setup", s.timings.setup)?;
        timings.set_item("linearize", s.timings.linearize)?;
        timings.set_item("assembly", s.timings.assembly)?;
        timings.set_item("factorize", s.timings.factorize)?;
        timings.set_item("cost", s.timings.cost)?;
        d.set_item("timings", timings)?;
        Ok(Some(d))
    }

    // --- diagnostics (roamfree-core problem/diagnostics.rs): read-only queries for reports
    // and observability checks ------------------------------------------------------------

    /// The edges of a sensor at the current estimate, in reading time order: (t (M,), whitened
    /// residuals [M lists], active [M], outlier [M], robust weight ρ'(‖r‖²) (M,)).
    #[allow(clippy::type_complexity)]
    fn sensor_residuals<'py>(
        &self,
        py: Python<'py>,
        sensor: &str,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Vec<Vec<f64>>, Vec<bool>, Vec<bool>, Bound<'py, PyArray1<f64>>)> {
        let edges = py.detach(|| self.with(|p| p.sensor_residuals(sensor)))?;
        let t = edges.iter().map(|e| e.t).collect();
        let weight = edges.iter().map(|e| e.weight).collect();
        let active = edges.iter().map(|e| e.active).collect();
        let outlier = edges.iter().map(|e| e.outlier).collect();
        let residuals = edges.into_iter().map(|e| e.residual).collect();
        Ok((PyArray1::from_vec(py, t), residuals, active, outlier, PyArray1::from_vec(py, weight)))
    }

    /// Joint marginal covariance of constant parameters: (blocks [(offset, dim)], covariance,
    /// regularized, unconstrained names).
    #[allow(clippy::type_complexity)]
    fn joint_parameter_covariance<'py>(
        &self,
        py: Python<'py>,
        names: Vec<String>,
    ) -> PyResult<(Vec<(usize, usize)>, Bound<'py, PyArray2<f64>>, bool, Vec<String>)> {
        let joint = py.detach(|| self.with(|p| p.joint_parameter_covariance(&names)))?;
        let cov = if joint.covariance.nrows() == 0 {
            PyArray2::zeros(py, [0, 0], false)
        } else {
            to_numpy(py, &joint.covariance)?
        };
        Ok((joint.blocks, cov, joint.regularized, joint.unconstrained))
    }
}

/// The sensor models: for each, a dict with its name, summary, reading, reading sizes, order,
/// whether it is kinematic, where a quaternion sits in the reading, its constraints' default
/// standard deviations and its parameters (suffix, domain, dimension, nominal, scope, doc).
#[pyfunction]
fn sensor_types(py: Python<'_>) -> PyResult<Vec<Bound<'_, PyDict>>> {
    registry::builtin()
        .iter()
        .map(|kind| {
            let spec = kind.spec();
            let d = PyDict::new(py);
            d.set_item("name", spec.name.as_ref())?;
            d.set_item("summary", spec.summary.as_ref())?;
            d.set_item("reading", spec.reading.as_ref())?;
            d.set_item("equation", spec.equation.as_ref())?;
            d.set_item("reading_dims", spec.reading_dims.to_vec())?;
            d.set_item(
                "order",
                match spec.order {
                    Order::Pose => "POSE",
                    Order::Velocity => "VELOCITY",
                    Order::Acceleration => "ACCELERATION",
                    Order::Relative => "RELATIVE",
                },
            )?;
            d.set_item("kinematic", spec.kinematic)?;
            d.set_item("quaternion_at", spec.quaternion_at)?;
            d.set_item("constraint_std", spec.constraint_std.to_vec())?;
            let parameters = spec
                .parameters
                .iter()
                .map(|p| {
                    let pd = PyDict::new(py);
                    pd.set_item("suffix", p.suffix.as_ref())?;
                    pd.set_item("domain", domain_name(p.domain))?;
                    pd.set_item("dim", p.domain.ambient_dim())?;
                    pd.set_item("nominal", p.nominal.as_ref().map(|v| v.to_vec()))?;
                    pd.set_item("typical", p.typical.to_vec())?;
                    pd.set_item("world", p.scope == ParameterScope::World)?;
                    pd.set_item("from_first_reading", p.from_first_reading)?;
                    pd.set_item("doc", p.doc.as_ref())?;
                    Ok(pd)
                })
                .collect::<PyResult<Vec<_>>>()?;
            d.set_item("parameters", parameters)?;
            Ok(d)
        })
        .collect()
}

fn domain_name(domain: Domain) -> &'static str {
    match domain {
        Domain::Euclidean(_) => "EUCLIDEAN",
        Domain::SO3 => "QUATERNION",
        Domain::SE3 => "SE3",
        Domain::SE2 => "SE2",
    }
}

/// The stable names of the reasons a reading can be rejected for, with what each means.
#[pyfunction]
fn reject_reasons() -> Vec<(&'static str, String)> {
    RejectReason::ALL.iter().map(|r| (r.name(), r.to_string())).collect()
}

/// Size of the covariance of a reading of `z_len` values of `sensor_type` (a quaternion in
/// the reading counts for its 3 rotation axes).
#[pyfunction]
fn covariance_dim(sensor_type: &str, z_len: usize) -> PyResult<usize> {
    let kind = registry::find(sensor_type)
        .ok_or_else(|| PyValueError::new_err(format!("unknown sensor type '{sensor_type}'")))?;
    // a reading too short to hold its quaternion is refused by the core with its size error
    Ok(kind.spec().covariance_dim(z_len))
}

/// The core's limits on the sizes a user sets, for the Python layer's checks and messages:
/// name -> (lowest, highest).
#[pyfunction]
fn limits(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    use roamfree_core::problem::{parameters, CONSTRAINT_STD_RANGE, MAX_ITERATIONS, MIN_TIME_GAP, WINDOW_RANGE};
    let d = PyDict::new(py);
    d.set_item("lanczos_size", (1usize, parameters::MAX_LANCZOS_SIZE))?;
    d.set_item("bandwidth", parameters::BANDWIDTH_RANGE)?;
    d.set_item("spacing", parameters::SPACING_RANGE)?;
    d.set_item("fixed_lag_length", WINDOW_RANGE)?;
    d.set_item("max_time_gap", (MIN_TIME_GAP, f64::INFINITY))?;
    d.set_item("iterations", (1usize, MAX_ITERATIONS))?;
    d.set_item("constraint_std", CONSTRAINT_STD_RANGE)?;
    Ok(d)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Problem>()?;
    m.add_class::<measurement_result::MeasurementResult>()?;
    m.add_function(wrap_pyfunction!(measurement_result::_register_measurement_results, m)?)?;
    m.add_class::<posegraph::PyPoseGraph>()?;
    m.add_function(wrap_pyfunction!(sensor_types, m)?)?;
    m.add_function(wrap_pyfunction!(covariance_dim, m)?)?;
    m.add_function(wrap_pyfunction!(reject_reasons, m)?)?;
    m.add_function(wrap_pyfunction!(limits, m)?)?;
    m.add("SolverError", m.py().get_type::<SolverError>())?;
    Ok(())
}
