"""The Python API of roamfree: the paper's listings 1-6, in snake_case.

Frames and units (REP 103 / REP 105):

* world frame ``W``: fixed, z up (e.g. ENU, or ``map``/``odom``);
* robot frame ``O`` (``base_link``): the odometric centre, x forward, y left, z up;
* a sensor frame ``S`` sits at *displacement* ``S`` (its origin in ``O``, metres) with
  *misalignment* ``q_OS`` (its orientation in ``O``: ``v_O = R_OS v_S``).

Poses are ``[x, y, z, qw, qx, qy, qz]``: position in metres and a unit quaternion in
**(w, x, y, z)** order rotating ``O`` into ``W``. Times are seconds, angles radians (except the
roll/pitch/yaw form of :meth:`FusionProblem.set_sensor_misalignment`, which takes degrees as
the paper's listing 3 does). Covariances are of the reading ``z``, in its units squared; a
quaternion in ``z`` contributes the 3 axes of the rotation vector ``log(z_q^-1 q)`` (rad^2).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from . import _core
from ._validate import covariance as _covariance
from ._validate import flag as _flag
from ._validate import integer as _integer
from ._validate import name as _name
from ._validate import optional_real as _optional_real
from ._validate import real as _real
from ._validate import vector as _vector
from .api_types import (
    _DOMAINS,
    _solver_method,
)
from .api_types import LIMITS as LIMITS
from .api_types import MAX_PCG_ITERATIONS as MAX_PCG_ITERATIONS
from .api_types import SENSOR_SPECS as SENSOR_SPECS
from .api_types import JointParameterCovariance as JointParameterCovariance
from .api_types import MeasurementResult as MeasurementResult
from .api_types import MeasurementStatus as MeasurementStatus
from .api_types import ParameterSpec as ParameterSpec
from .api_types import ParameterType as ParameterType
from .api_types import ProcessModel as ProcessModel
from .api_types import RejectReason as RejectReason
from .api_types import RobustKernel as RobustKernel
from .api_types import SensorEdgeResiduals as SensorEdgeResiduals
from .api_types import SensorSpec as SensorSpec
from .api_types import SensorType as SensorType
from .api_types import SolverMethod as SolverMethod
from .api_types import SolveStats as SolveStats
from .api_types import TimeDependency as TimeDependency
from .api_types import rpy_degrees_to_quaternion as rpy_degrees_to_quaternion
from .custom_sensor import CustomSensorType

SolverError = _core.SolverError


class FusionProblem:
    """A multi-sensor fusion problem: pose nodes, sensors, calibration parameters, readings.

    ``fixed_lag_length``: window length in seconds; ``None`` keeps every pose (batch
    estimation, e.g. offline calibration). ``t0``: timestamp of the first pose (s). ``x0``:
    the first pose ``[x y z qw qx qy qz]`` in the world frame, held fixed unless
    ``x0_fixed=False`` (it anchors position and heading, which odometry alone leaves free).
    ``solver``: :class:`SolverMethod`.

    With a ``fixed_lag_length``, poses older than newest − lag are marginalized into a linear
    prior on what they were connected to (no information is dropped), readings older than the
    window are rejected with that reason, and ``keep_history`` says whether the last estimate
    of the poses that left the window is kept (:meth:`get_trajectory` then returns them too)
    or dropped, so that memory does not grow with the length of the log.

    ``max_time_gap`` (s): a reading further than this ahead of the newest pose is rejected
    (:attr:`RejectReason.TOO_FAR_AHEAD`) — a clock jump must not move the window or make readings
    wait forever. Default: a minute in batch, three window lengths (at least a minute) with a
    window; ``math.inf``: no limit.
    """

    def __init__(
        self,
        fixed_lag_length: float | None = None,
        t0: float = 0.0,
        x0: Sequence[float] = (0, 0, 0, 1, 0, 0, 0),
        solver: SolverMethod = SolverMethod.GAUSS_NEWTON,
        x0_fixed: bool = True,
        keep_history: bool = True,
        max_time_gap: float | None = None,
    ):
        self._solver = _solver_method(solver)
        self._core = _core.Problem(
            _real(t0, "t0 (the time of the first pose, s)"),
            _vector(x0, "x0").tolist(),
            self._solver.value,
            x0_fixed=_flag(x0_fixed, "x0_fixed"),
            fixed_lag_length=_optional_real(fixed_lag_length, "fixed_lag_length (s, or None for batch)"),
            keep_history=_flag(keep_history, "keep_history"),
            max_time_gap=_optional_real(max_time_gap, "max_time_gap (s, or None for the default)"),
        )
        self._sensor_types: dict[str, SensorType | CustomSensorType] = {}
        self._custom_types: dict[str, CustomSensorType] = {}
        #: per sensor: 1 if its readings hold a quaternion (its covariance has one axis fewer)
        self._quaternion_readings: dict[str, int] = {}

    # --- sensors ---------------------------------------------------------------------------

    def add_sensor(self, name: str, type: SensorType | CustomSensorType, master: bool = False) -> None:
        """Add a logical sensor. The ``master`` (one, kinematic) creates pose nodes.

        ``type`` is a :class:`SensorType` (or its name) or a :class:`CustomSensorType` defined in
        Python. It starts with zero displacement and identity misalignment, both fixed; its own
        parameters (e.g. ``<name>_r``) are added with :meth:`add_parameter`.
        """
        name = _name(name, "sensor name")
        if isinstance(type, CustomSensorType):
            known = self._custom_types.get(type.name)
            if known is None:
                type._register(self._core)
                self._custom_types[type.name] = type
            elif known is not type:
                raise ValueError(f"sensor '{name}': another custom sensor type is already named '{type.name}'")
            stype = type
            quaternion = 0  # a custom reading holds no quaternion
        else:
            try:
                stype = SensorType(type)
            except ValueError:
                raise ValueError(
                    f"sensor '{name}': unknown type {type!r}; one of {[t.value for t in SensorType]}"
                ) from None
            quaternion = int(stype.spec.quaternion_at is not None)
        self._core.add_sensor(name, stype.value, _flag(master, f"sensor '{name}': master"))
        self._sensor_types[name] = stype
        self._quaternion_readings[name] = quaternion

    def set_sensor_displacement(self, sensor: str, displacement: Sequence[float], fixed: bool = True) -> None:
        """Origin of the sensor frame in the robot frame, ``[x y z]`` in metres."""
        sensor = _name(sensor, "sensor name")
        self._core.set_sensor_displacement(
            sensor,
            _vector(displacement, f"{sensor} displacement").tolist(),
            _flag(fixed, f"{sensor} displacement: fixed"),
        )

    def set_sensor_misalignment(self, sensor: str, misalignment: Sequence[float], fixed: bool = True) -> None:
        """Orientation of the sensor frame in the robot frame (q_OS).

        Either ``[roll, pitch, yaw]`` in **degrees** (R = Rz(yaw) Ry(pitch) Rx(roll)) or a unit
        quaternion ``[w, x, y, z]``.
        """
        sensor = _name(sensor, "sensor name")
        v = _vector(misalignment, f"{sensor} misalignment")
        if v.shape[0] == 3:
            if not np.all(np.isfinite(v)):
                raise ValueError(
                    f"{sensor} misalignment: roll, pitch and yaw (degrees) must be finite, got {v.tolist()}"
                )
            v = rpy_degrees_to_quaternion(*v)
        elif v.shape[0] != 4:
            raise ValueError(
                f"{sensor} misalignment: expected [roll, pitch, yaw] in degrees or a quaternion [w, x, y, z], "
                f"got {v.shape[0]} values"
            )
        self._core.set_sensor_misalignment(sensor, v.tolist(), _flag(fixed, f"{sensor} misalignment: fixed"))

    def share_geometric_parameters(self, sensor: str, from_sensor: str) -> None:
        """Make ``sensor`` use the displacement and misalignment of ``from_sensor``."""
        self._core.share_geometric_parameters(_name(sensor, "sensor name"), _name(from_sensor, "from_sensor"))

    def set_constraint_std(self, sensor: str, std: Sequence[float]) -> None:
        """Standard deviations of the kinematic constraints a sensor adds.

        ``DIFF_DRIVE_KINEMATIC``, ``ACKERMANN_KINEMATIC``: [v_y, v_z (m/s), omega_x, omega_y (rad/s)],
        default 0.01 each; ``SKID_STEER_KINEMATIC``: the same, default [0.02, 0.01, 0.01, 0.01];
        ``OMNIDIRECTIONAL_KINEMATIC``: [v_z (m/s), omega_x, omega_y (rad/s)], default 0.01 each.
        """
        sensor = _name(sensor, "sensor name")
        self._core.set_constraint_std(sensor, _vector(std, f"{sensor} constraint std").tolist())

    @property
    def sensors(self) -> dict[str, SensorType]:
        return dict(self._sensor_types)

    # --- parameters ------------------------------------------------------------------------

    def add_parameter(
        self,
        ptype: ParameterType,
        name: str,
        value: Sequence[float],
        fixed: bool = False,
        time: TimeDependency = TimeDependency.CONSTANT,
        bandwidth: float | None = None,
        a: int = 3,
        spacing: float | None = None,
        process: ProcessModel = ProcessModel.NONE,
        process_cov=None,
        tau: float | None = None,
    ) -> None:
        """Add a calibration parameter ``name`` (e.g. ``'Odo_r'``) with initial value ``value``.

        Adding a parameter a sensor gives a nominal value (a gain, a bias, gravity) enables it
        for estimation. ``time``: :class:`TimeDependency`; ``LIMITED_BANDWIDTH`` needs
        ``bandwidth`` (Hz) and takes the Lanczos kernel size ``a``; ``LINEAR_INTERPOLATION``
        needs ``spacing`` (s). ``process``: :class:`ProcessModel` between samples, with
        ``process_cov`` (tangent-space covariance, matrix or variances; per second for a random
        walk, stationary for Gauss-Markov) and ``tau`` (s) for Gauss-Markov.
        """
        name = _name(name, "parameter name")
        try:
            ptype = ParameterType(ptype)
        except ValueError:
            raise ValueError(
                f"parameter '{name}': unknown type {ptype!r}; one of {[p.value for p in ParameterType]}"
            ) from None
        try:
            time = TimeDependency(time)
            process = ProcessModel(process)
        except ValueError as e:
            raise ValueError(f"parameter '{name}': {e}") from None
        v = _vector(value, f"parameter '{name}'")
        domain, dim = _DOMAINS[ptype]
        if domain == "EUCLIDEAN" and dim is None:
            dim = v.shape[0]
        if dim is not None and v.shape[0] != dim:
            raise ValueError(f"parameter '{name}': {ptype.value} needs {dim} values, got {v.shape[0]}")
        fixed = _flag(fixed, f"parameter '{name}': fixed")
        if time == TimeDependency.CONSTANT:
            if process != ProcessModel.NONE:
                raise ValueError(f"parameter '{name}': a process model needs a time-varying parameter")
            self._core.add_parameter(name, domain, dim, v.tolist(), fixed)
            return
        # checked whatever the interpolation, since the core takes it either way (unused by
        # LINEAR_INTERPOLATION): a bad one is refused, not passed on to overflow the conversion
        lo, hi = LIMITS["lanczos_size"]
        a = _integer(a, f"parameter '{name}': the Lanczos kernel size a", lo, hi)
        if time == TimeDependency.LIMITED_BANDWIDTH:
            if bandwidth is None:
                raise ValueError(f"parameter '{name}': LIMITED_BANDWIDTH needs bandwidth (Hz)")
            rate = _real(bandwidth, f"parameter '{name}': the bandwidth (Hz)")
        else:
            if spacing is None:
                raise ValueError(f"parameter '{name}': LINEAR_INTERPOLATION needs spacing (s)")
            rate = _real(spacing, f"parameter '{name}': the spacing (s)")
        tangent = {"EUCLIDEAN": dim, "QUATERNION": 3, "SE3": 6}[domain]
        cov = None if process_cov is None else _covariance(process_cov, tangent, f"parameter '{name}': process_cov")
        self._core.add_time_varying_parameter(
            name,
            domain,
            dim,
            v.tolist(),
            fixed,
            time.value,
            rate,
            a,
            process.value,
            cov,
            _optional_real(tau, f"parameter '{name}': the Gauss-Markov time constant tau (s)"),
        )

    def get_parameter(self, name: str, t: float | None = None) -> np.ndarray:
        """Current value of a parameter (after :meth:`estimate`, the estimate); at time ``t``
        (s) for a time-varying one."""
        name = _name(name, "parameter name")
        return self._core.get_parameter(name, _optional_real(t, f"parameter '{name}': the time t (s)"))

    def get_parameter_samples(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Sample times (N,) and values (N, n) of a time-varying parameter."""
        return self._core.parameter_samples(_name(name, "parameter name"))

    def is_time_varying(self, name: str) -> bool:
        return self._core.is_time_varying(_name(name, "parameter name"))

    def add_prior(self, name: str, value: Sequence[float], cov, t: float | None = None) -> None:
        """A prior on parameter ``name``: ``value`` with covariance ``cov`` in its tangent space
        (matrix or variances), at time ``t`` for a time-varying parameter."""
        name = _name(name, "parameter name")
        v = _vector(value, f"prior on '{name}'")
        cov = _covariance(cov, self._core.parameter_tangent_dim(name), f"prior on '{name}': cov")
        self._core.add_parameter_prior(name, v.tolist(), cov, _optional_real(t, f"prior on '{name}': the time t (s)"))

    def add_pose_prior(self, t: float, pose: Sequence[float], cov) -> float:
        """A prior on the pose node nearest to ``t``: ``pose`` [x y z qw qx qy qz] with a 6×6
        covariance (or 6 variances) on [δp (world, m), δθ (body, rad)]. Returns the node's time."""
        return self._core.add_pose_prior(
            _real(t, "pose prior: the time t (s)"),
            _vector(pose, "pose prior").tolist(),
            _covariance(cov, 6, "pose prior: cov"),
        )

    def share_parameter(self, from_name: str, to_name: str) -> None:
        """Make parameter name ``to_name`` denote the parameter ``from_name``."""
        self._core.share_parameter(_name(from_name, "from_name"), _name(to_name, "to_name"))

    def set_parameter(self, name: str, value: Sequence[float]) -> None:
        name = _name(name, "parameter name")
        self._core.set_parameter(name, _vector(value, f"parameter '{name}'").tolist())

    def set_parameter_fixed(self, name: str, fixed: bool) -> None:
        """Hold a parameter (``True``) or estimate it (``False``) from the next estimate on."""
        name = _name(name, "parameter name")
        self._core.set_parameter_fixed(name, _flag(fixed, f"parameter '{name}': fixed"))

    def is_parameter_fixed(self, name: str) -> bool:
        return self._core.is_parameter_fixed(_name(name, "parameter name"))

    @property
    def parameters(self) -> dict[str, np.ndarray]:
        """Every parameter's current value; a time-varying one's at the newest pose's time
        (:meth:`get_parameter` with ``t`` for another time, :meth:`get_parameter_samples` for its
        samples)."""
        newest = self._core.newest_pose()[0]
        return {
            n: self._core.get_parameter(n, newest if self._core.is_time_varying(n) else None)
            for n in self._core.parameter_names()
        }

    # --- readings --------------------------------------------------------------------------

    def add_measurement(self, sensor: str, t: float, z: Sequence[float], cov) -> MeasurementResult:
        """Add reading ``z`` of ``sensor`` at time ``t`` (s).

        ``cov`` is the covariance of ``z``: an n×n matrix or n variances, where a quaternion in
        ``z`` (ABSOLUTE_POSE, ABSOLUTE_ORIENTATION, FIXED_FEATURE_POSE) counts for its 3 rotation
        axes (so n = 6 for a pose, 3 for an orientation). Returns a
        :class:`MeasurementResult`; bad input raises (``ValueError``, or ``KeyError`` for an
        unknown sensor) and leaves the problem unchanged.
        """
        quaternion = self._quaternion_readings.get(sensor) if type(sensor) is str else None
        if quaternion is None:
            if not isinstance(sensor, str):
                raise ValueError(f"sensor name must be a string, got {sensor!r}")
            raise KeyError(f"unknown sensor '{sensor}'")
        # the hot path: a float t and float64 arrays go to the core as they are; anything else
        # (None back, nothing added) is converted and checked here first
        result = self._core.add_measurement_as_is(sensor, t, z, cov)
        if result is None:
            result = self._core.add_measurement(sensor, *self._reading(sensor, t, z, cov, quaternion))
        return result

    def _reading(self, sensor: str, t, z, cov, quaternion: int) -> tuple:
        """``t``, ``z`` and ``cov`` of a reading as the core takes them: a float, a float64
        vector, an n×n float64 matrix (n variances become its diagonal)."""
        if type(t) is not float:
            t = self._timestamp(sensor, t)
        z = _vector(z, lambda: f"sensor '{sensor}' at t={t}: z")
        n = len(z) - quaternion
        cov = _covariance(cov, max(n, 0), lambda: f"sensor '{sensor}' at t={t}: cov")
        return t, z, cov

    # --- actuator set-points and prediction ---------------------------------------------

    def add_control(self, sensor: str, t: float, u: Sequence[float]) -> bool:
        """Add an actuator set-point ``u`` of the kinematic ``sensor`` at time ``t`` (s).

        A set-point is what the controller commands the quantity the sensor reads to be (the
        paper's section 3.3): it has the shape and units of the sensor's reading (e.g. wheel
        speeds in rad/s for ``DIFF_DRIVE_KINEMATIC``, [speed, steering angle] for
        ``ACKERMANN_KINEMATIC``) and holds from ``t`` until the next set-point. :meth:`predict`
        uses the master's set-points to run ahead of the readings.

        Only set-points that can still apply are kept: those after the newest pose and the one
        in force at it. Returns ``False`` if this one was superseded already (a later set-point
        was in force at the newest pose), ``True`` otherwise. Bad input (unknown or
        non-kinematic sensor, wrong length, NaN/inf, ``t`` before ``t0``) raises and changes nothing.
        """
        if _name(sensor, "sensor name") not in self._sensor_types:
            raise KeyError(f"unknown sensor '{sensor}'")
        t = self._timestamp(sensor, t)
        u = _vector(u, f"sensor '{sensor}' at t={t}: set-point u")
        return self._core.add_control(sensor, t, u.tolist())

    def predict(self, t: float, method: str = "KINEMATIC") -> np.ndarray:
        """The robot pose [x y z qw qx qy qz] at time ``t`` (latency compensation).

        Inside the window, the pose interpolated between the bracketing pose estimates (linear
        in position, constant rate in rotation). Beyond the newest pose, it integrates the master's kinematics from the newest pose estimate, piecewise: over each
        stretch between set-points with the set-point in force (:meth:`add_control`) or, before
        the first one, with the master's last reading (constant twist), at the current parameter
        values. Nothing is added to the problem. Raises ``ValueError`` for ``t`` before the oldest
        pose in the window, without a master, or with neither a set-point nor a reading to move with
        (and fewer than two poses to extrapolate). ``method='CONSTANT_ACCELERATION'``
        extrapolates the last three pose estimates instead (their body twists extended
        linearly in time), whatever the set-points.
        """
        t = _real(t, "predict: the timestamp t (s)")
        if method == "CONSTANT_ACCELERATION":
            return self._core.predict_constant_acceleration(t)
        if method != "KINEMATIC":
            raise ValueError(f"predict: method must be 'KINEMATIC' or 'CONSTANT_ACCELERATION', got {method!r}")
        return self._core.predict_pose(t)

    def set_sensor_enabled(self, sensor: str, enabled: bool) -> None:
        """Disable (or re-enable) a sensor at run time: its edges, existing and new, leave (or
        re-enter) the cost; its readings are still attached and counted."""
        sensor = _name(sensor, "sensor name")
        self._core.set_sensor_enabled(sensor, _flag(enabled, f"sensor '{sensor}': enabled"))

    def set_sensor_timing(self, sensor: str, timing: str) -> None:
        """``'NEAREST'`` (default, the paper's): an order-0 reading is attached to the pose node
        nearest its timestamp. ``'INTERPOLATE'``: it is evaluated at its own timestamp by
        interpolating between the bracketing pose nodes. Adding a parameter ``<sensor>_delay``
        (EUCLIDEAN_1D, seconds; the reading's timestamp is late by it) turns interpolation on and
        estimates the latency like any calibration parameter (fixed or not)."""
        sensor = _name(sensor, "sensor name")
        if not isinstance(timing, str) or timing not in ("NEAREST", "INTERPOLATE"):
            raise ValueError(f"sensor '{sensor}': timing must be 'NEAREST' or 'INTERPOLATE', got {timing!r}")
        self._core.set_sensor_interpolation(sensor, timing == "INTERPOLATE")

    def set_gate(self, sensor: str, chi2: float | None) -> None:
        """Mahalanobis gating of ``sensor``'s new readings: one whose squared whitened residual
        at the current estimate exceeds ``chi2`` is REJECTED (reason says so). Take ``chi2``
        from the chi-square distribution of the reading's dimension (3-D, 99 %: 11.34).
        ``None`` turns gating off."""
        sensor = _name(sensor, "sensor name")
        self._core.set_gate(sensor, _optional_real(chi2, f"sensor '{sensor}': the gate chi2"))

    def set_consensus(self, sensor: str, threshold: float | None = 25.0) -> None:
        """Check ``sensor`` against the other sensors after every estimate (wheel slip: the
        encoders report motion that laser odometry and the IMU do not see): its recent edges
        (last second) are compared with the solution without them, and those whose squared
        whitened residual per dimension exceeds ``threshold`` are disabled, until they agree
        again. :meth:`get_consensus_report` says what was disabled and when. ``None`` stops it.
        The default, 25 (5 σ per dimension), leaves room for the noise of the other sensors'
        estimate the edges are compared with; estimate after all sensors' readings up to a time
        are in, since an edge newer than the others' readings cannot be checked."""
        sensor = _name(sensor, "sensor name")
        self._core.set_consensus(sensor, _optional_real(threshold, f"sensor '{sensor}': the consensus threshold"))

    def get_consensus_report(self) -> list:
        """Consensus decisions, oldest first: dicts with ``sensor``, ``t`` (the reading's time),
        ``disabled`` (True: taken out, False: back in) and ``estimate_time`` (newest pose then)."""
        return [dict(sensor=s, t=t, disabled=d, estimate_time=e) for s, t, d, e in self._core.consensus_events()]

    def get_control_count(self, sensor: str) -> int:
        """Number of set-points of ``sensor`` kept (bounded, see :meth:`add_control`)."""
        return self._core.control_count(_name(sensor, "sensor name"))

    @staticmethod
    def _timestamp(sensor: str, t) -> float:
        return _real(t, lambda: f"sensor '{sensor}': the timestamp t (s)")

    def set_robust_kernel(self, sensor: str, kernel: RobustKernel | None, k: float = 1.345) -> None:
        """Give every edge of ``sensor`` (attached and future) a robust kernel, or ``None`` for
        least squares. Takes effect at the next :meth:`estimate`.

        ``kernel``: :class:`RobustKernel` (or its name ``'HUBER'``, ``'CAUCHY'``). ``k`` is in
        standard deviations of the reading's whitened residual (its Mahalanobis distance), the
        same for every sensor whatever its units: 1.345 (Huber) and 2.385 (Cauchy) give 95 %
        efficiency on a 1-D Gaussian; an m-dimensional reading's inliers have distances around
        √m, so e.g. k ≈ 2.8 leaves 95 % of 3-D inliers unweighted.
        """
        sensor = _name(sensor, "sensor name")
        if kernel is not None:
            try:
                kernel = RobustKernel(kernel)
            except ValueError:
                raise ValueError(
                    f"sensor '{sensor}': unknown robust kernel {kernel!r}; one of "
                    f"{[k.value for k in RobustKernel]} or None"
                ) from None
        k = _real(k, f"sensor '{sensor}': the robust kernel scale k")
        self._core.set_robust_kernel(sensor, None if kernel is None else kernel.value, k)

    def get_robust_kernel(self, sensor: str) -> tuple[RobustKernel | None, float | None]:
        """(kernel, k) of ``sensor``'s edges, ``(None, None)`` for least squares."""
        name, k = self._core.robust_kernel(_name(sensor, "sensor name"))
        return (None if name is None else RobustKernel(name)), k

    def get_counts(self, sensor: str) -> dict[str, object]:
        """Per-sensor totals: ``attached``, ``waiting``, ``rejected`` and ``rejected_reasons``
        (a dict from reason to count)."""
        counts = self._core.counts(_name(sensor, "sensor name"))
        counts["rejected_reasons"] = {RejectReason(name): n for name, n in counts["rejected_reasons"]}
        return counts

    @property
    def counts(self) -> dict[str, dict[str, object]]:
        return {name: self.get_counts(name) for name in self._core.sensor_names()}

    # --- estimation ------------------------------------------------------------------------

    def estimate(self, iterations: int = 20) -> np.ndarray:
        """Run at most ``iterations`` solver iterations; returns the newest pose [x y z qw qx qy qz].

        The GIL is released while solving. Raises :class:`SolverError` if the problem is not
        determined (e.g. a free parameter no reading constrains, with Gauss-Newton).
        """
        lo, hi = LIMITS["iterations"]
        iterations = _integer(iterations, "estimate: iterations", lo, hi)
        for custom in self._custom_types.values():
            custom.last_error = None
        try:
            return self._core.estimate(iterations)
        except SolverError as e:
            # a custom sensor's function that raised shows as a non-finite cost: say which one
            failed = [c for c in self._custom_types.values() if c.last_error is not None]
            if failed:
                raise SolverError(
                    f"{e} (custom sensor type '{failed[0].name}' raised: {failed[0].last_error!r})"
                ) from (failed[0].last_error)
            raise

    def set_solver(self, solver: SolverMethod) -> None:
        self._solver = _solver_method(solver)
        self._core.set_solver(self._solver.value)

    def set_tolerances(
        self,
        function_tolerance: float = 1e-5,
        step_tolerance: float = 1e-8,
        absolute_function_tolerance: float = 1e-6,
        gradient_tolerance: float = 1e-10,
    ) -> None:
        """Stop rules (``stats.termination`` names the one that stopped a solve; 0 disables one):

        * ``function_tolerance``: relative cost decrease ``(F_prev - F) / F_prev`` of a step
          (``"cost_converged"``; GTSAM's relative error tolerance, 1e-5; Ceres' is 1e-6);
        * ``absolute_function_tolerance``: absolute decrease ``F_prev - F``
          (``"absolute_cost_converged"``; GTSAM 1e-5);
        * ``step_tolerance``: ``|delta| <= tol (|x| + tol)`` (``"step_converged"``; Ceres 1e-8);
        * ``gradient_tolerance``: ``max |J^T r|`` (``"gradient_converged"``; Ceres 1e-10).

        ``estimate(iterations=k)`` stays a cap (``"max_iterations"``); with every tolerance at 0
        the solver runs all k iterations. Each must be a finite number >= 0 (the core says which
        one is not).
        """
        self._core.set_tolerances(
            _real(function_tolerance, "function_tolerance"),
            _real(step_tolerance, "step_tolerance"),
            _real(absolute_function_tolerance, "absolute_function_tolerance"),
            _real(gradient_tolerance, "gradient_tolerance"),
        )

    def set_relinearization_threshold(self, threshold: float = 0.01) -> None:
        """:attr:`SolverMethod.INCREMENTAL`'s rule: a variable's edges are linearized again when
        its estimate has moved more than ``threshold`` from where they were linearized, in any
        coordinate of its tangent space (metres, radians, or the parameter's units). 0
        relinearizes every edge at every iteration; iSAM2's default is 0.1."""
        self._core.set_relinearization_threshold(_real(threshold, "relinearization threshold"))

    def set_pcg_options(self, relative_tolerance: float = 1e-8, max_iterations: int | None = None) -> None:
        """:attr:`SolverMethod.PCG`'s stop rule per linear solve: relative residual
        ``|b - H d| / |b|`` and an iteration cap (``None``: 10 times the number of unknowns)."""
        if max_iterations is not None:
            max_iterations = _integer(max_iterations, "PCG max_iterations (or None)", 1, MAX_PCG_ITERATIONS)
        self._core.set_pcg_options(_real(relative_tolerance, "PCG relative_tolerance"), max_iterations)

    # --- uncertainty -----------------------------------------------------------------------

    def get_parameter_covariance(self, name: str) -> np.ndarray:
        """Marginal covariance of a constant parameter at the current estimate (n×n, n its
        degrees of freedom), computed on request from the sparse Cholesky factor of J^T J.

        Tangent convention: for Euclidean parameters the value itself (units squared); for a
        quaternion ``q`` the rotation vector ``dθ`` (rad², body frame) of ``q ⊗ exp(dθ)``. A fixed
        parameter has zero covariance. Raises ``KeyError`` for an unknown name,
        ``NotImplementedError`` for a time-varying parameter, :class:`SolverError` if the
        readings do not determine the problem (unbounded covariance).
        """
        return self._core.parameter_covariance(_name(name, "parameter name"))

    def get_pose_covariance(self, t: float) -> np.ndarray:
        """Marginal 6×6 covariance of the pose node nearest to time ``t`` (s) at the current
        estimate, on the tangent ``[dp (world frame, m), dθ (body frame, rad)]``, i.e. the pose
        ``[p + dp, q ⊗ exp(dθ)]``; zero for a fixed pose (the default x0). Raises ``ValueError``
        for a non-finite ``t``, :class:`SolverError` if the readings do not determine it."""
        t = _real(t, "pose covariance: the time t (s)")
        if not math.isfinite(t):
            raise ValueError(f"pose covariance: time {t} is not finite")
        return self._core.pose_covariance(t)[1]

    @property
    def stats(self) -> SolveStats | None:
        """Statistics of the last solve (``None`` before the first)."""
        s = self._core.stats()
        return None if s is None else SolveStats(**s)

    def get_newest_pose(self) -> tuple[float, np.ndarray]:
        """(t, [x y z qw qx qy qz]) of the newest pose node."""
        return self._core.newest_pose()

    def get_trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """All poses, oldest first: times (N,) and poses (N, 7) [x y z qw qx qy qz] — with a
        fixed lag, the kept history of marginalized poses followed by the window."""
        return self._core.full_trajectory()

    def get_window(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose nodes currently in the window (all of them in batch mode)."""
        return self._core.trajectory()

    @property
    def window_start(self) -> float:
        """Start of the fixed-lag window (s); -inf in batch mode."""
        return self._core.window_info()[0]

    @property
    def marginalizations(self) -> int:
        """How many times old nodes were marginalized."""
        return self._core.window_info()[1]

    def set_deferred_marginalization(self, std_threshold: float | None = 0.01, max_poses: int = 1000) -> None:
        """Fixed lag: a pose leaving the window waits, unmarginalized, while it reads a feature
        (a free ``FIXED_FEATURE_*`` parameter, e.g. a landmark position) whose standard deviation
        given the other variables is above ``std_threshold`` along some direction (its tangent
        units: metres for a position). At most ``max_poses`` wait, the oldest marginalized first
        (``docs/online.md``). ``None``: every pose is marginalized as it leaves. On by default,
        at 0.01 and 1000."""
        if isinstance(max_poses, bool) or int(max_poses) != max_poses or max_poses < 0:
            raise ValueError(f"max_poses must be a whole number >= 0, got {max_poses!r}")
        std = None if std_threshold is None else float(std_threshold)
        self._core.set_deferred_marginalization(std, int(max_poses))

    @property
    def first_estimate_jacobians(self) -> bool:
        """Fixed lag: whether every factor touching a variable a marginal prior reaches takes its
        Jacobian at the estimate the prior was linearized at (first-estimate Jacobians; its
        residual is still evaluated at the current estimate), so that the prior and the factors
        that stay see the same linearization (``docs/online.md``). With
        :attr:`SolverMethod.INCREMENTAL` the first estimate is the variable's linearization point
        for every factor on it, residual included (the set-up recommended with that method). Set
        it before the first estimate; turned off later, the first estimates kept so far are
        dropped."""
        return self._core.first_estimate_jacobians()

    @first_estimate_jacobians.setter
    def first_estimate_jacobians(self, on: bool) -> None:
        if not isinstance(on, bool):
            raise TypeError(f"first_estimate_jacobians must be True or False, got {on!r}")
        self._core.set_first_estimate_jacobians(on)

    @property
    def deferred_poses(self) -> int:
        """Poses out of the window waiting for a parameter they read to be determined."""
        return self._core.deferred_poses()

    # --- diagnostics: read-only queries for reports and observability checks ----------------

    def get_sensor_residuals(self, sensor: str) -> SensorEdgeResiduals:
        """The edges of ``sensor`` at the current estimate, in reading time order: their reading
        times, whitened residuals ``r = L⁻¹ e`` (Σ = L Lᵀ; each component N(0, 1) when the
        sensor's covariance is right), whether each is in the cost, whether consensus took it
        out, and the robust kernel's weight ``ρ'(‖r‖²)`` (1 without a kernel). Raises
        ``KeyError`` for an unknown sensor."""
        t, residuals, active, outlier, weight = self._core.sensor_residuals(str(sensor))
        dims = {len(r) for r in residuals}
        r = np.array(residuals, dtype=float) if len(dims) <= 1 else [np.asarray(x, dtype=float) for x in residuals]
        if len(dims) == 0:
            r = np.zeros((0, 0))
        return SensorEdgeResiduals(
            str(sensor), t, r, np.array(active, dtype=bool), np.array(outlier, dtype=bool), weight
        )

    def get_joint_parameter_covariance(self, names: Sequence[str]) -> JointParameterCovariance:
        """Joint marginal covariance of the constant parameters ``names`` at the current
        estimate, in their tangent coordinates (as :meth:`get_parameter_covariance`, with the
        cross-covariances). If the information matrix is singular it is computed from a
        slightly damped one and ``regularized`` is set: a huge variance is then a direction the
        readings do not determine. Free parameters no edge reads are listed in
        ``unconstrained`` (zero rows). One factorization for all the names."""
        names = [str(n) for n in names]
        blocks, cov, regularized, unconstrained = self._core.joint_parameter_covariance(names)
        return JointParameterCovariance(
            names, {n: slice(o, o + k) for n, (o, k) in zip(names, blocks)}, cov, regularized, list(unconstrained)
        )


#: The paper's name for the same class.
ROAMFREE = FusionProblem
