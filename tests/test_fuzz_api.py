"""Stateful fuzzing of the Python API: random sequences of every public call of
:class:`roamfree.FusionProblem`, good and bad arguments mixed, with invariants checked after
each step (hypothesis ``RuleBasedStateMachine``).

What must hold, whatever the sequence:

* a call either returns or raises a documented error: ``ValueError`` (bad input), ``KeyError``
  (unknown name), :class:`roamfree.SolverError` (the problem is not determined), or
  ``NotImplementedError`` (the covariance of a time-varying parameter); never a crash, a hang,
  an "internal error" or any other exception;
* a call that raises ``ValueError`` or ``KeyError`` changes nothing the caller can observe;
* an ``estimate`` that raises ``SolverError`` leaves the parameter values as they were, and the
  problem usable (the next readings go in, the next estimates run);
* every sensor's ``attached + waiting + rejected`` is the number of its readings that were
  accepted (returned a status);
* no array the API returns holds a NaN or an infinity.

One of the sensors is a :class:`roamfree.CustomSensorType` whose Python error function raises,
returns NaN or returns the wrong number of values on chosen readings, as user code may.

The budget is ``ROAMFREE_FUZZ_EXAMPLES`` sequences (default 40, CI's) of at most
``ROAMFREE_FUZZ_STEPS`` steps (default 40); ``make fuzz`` raises both. With
``ROAMFREE_FUZZ_LOG`` set, the number of sequences and steps run is appended to that file.
"""

from __future__ import annotations

import math
import os

import numpy as np
import roamfree as rf
from conftest import assert_same_state, snapshot
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

EXAMPLES = int(os.environ.get("ROAMFREE_FUZZ_EXAMPLES", "40"))
STEPS = int(os.environ.get("ROAMFREE_FUZZ_STEPS", "40"))
LOG = os.environ.get("ROAMFREE_FUZZ_LOG")

#: the documented errors (see the module docstring)
INPUT_ERRORS = (ValueError, KeyError)
DOCUMENTED = (ValueError, KeyError, rf.SolverError, NotImplementedError)

#: z[0] values on which the custom sensor below misbehaves, as user code may
FAULTS = {100.0: "raises", 200.0: "returns NaN", 300.0: "returns the wrong number of values"}


def _beacon_error(state, parameters, z):
    """A position fix defined in Python that misbehaves on purpose on the readings of FAULTS."""
    if z[0] == 100.0:
        raise RuntimeError("a custom sensor's deliberate failure")
    if z[0] == 200.0:
        return [math.nan] * 3
    if z[0] == 300.0:
        return [0.0]
    return state.position - z


BEACON = rf.CustomSensorType("FUZZ_BEACON", _beacon_error, reading_dims=[3], order="POSE")

SENSORS = {
    "Odo": rf.SensorType.DIFF_DRIVE_KINEMATIC,
    "GPS": rf.SensorType.ABSOLUTE_POSITION,
    "Gyro": rf.SensorType.ANGULAR_VELOCITY,
    "Mocap": rf.SensorType.ABSOLUTE_POSE,
    "VO": rf.SensorType.DISPLACEMENT,
    "Beacon": BEACON,
}
READING_SIZE = {"Odo": 2, "GPS": 3, "Gyro": 3, "Mocap": 7, "VO": 7, "Beacon": 3}
COVARIANCE_SIZE = {"Odo": 2, "GPS": 3, "Gyro": 3, "Mocap": 6, "VO": 6, "Beacon": 3}

#: parameter names a sequence may touch: the sensors' own and two free ones
PARAMETER_NAMES = [
    "Odo_r",
    "Odo_L",
    "GPS_displacement",
    "GPS_misalignment",
    "Gyro_bias",
    "Gyro_gain",
    "Mocap_displacement",
    "VO_misalignment",
    "extra_1d",
    "extra_3d",
]

# numbers: ordinary ones most of the time, and the edges of the float line
ORDINARY = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False)
EDGES = st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, math.nan, math.inf, -math.inf, 5e-324])
NUMBER = st.one_of(ORDINARY, ORDINARY, ORDINARY, EDGES)
NOT_A_NUMBER = st.sampled_from(["1.0", "x", b"1", True, False, None, [1.0], {"a": 1}, 1 + 2j, 2**70, -(2**70)])
ANY_VALUE = st.one_of(NUMBER, NOT_A_NUMBER)


def _vectors(n):
    """Length-n vectors, mostly well formed; sometimes the wrong length, or holding garbage."""
    good = st.lists(NUMBER, min_size=n, max_size=n)
    return st.one_of(
        good,
        good,
        good.map(np.array),
        st.lists(NUMBER, min_size=0, max_size=n + 2),
        st.lists(ANY_VALUE, min_size=n, max_size=n),
        NOT_A_NUMBER,
    )


def _covariances(n):
    variances = st.lists(st.floats(min_value=1e-8, max_value=1.0), min_size=n, max_size=n)
    return st.one_of(
        variances,
        variances.map(np.diag),
        st.lists(NUMBER, min_size=n, max_size=n),
        st.lists(NUMBER, min_size=n * n, max_size=n * n).map(lambda v: np.reshape(np.array(v), (n, n))),
        st.integers(min_value=0, max_value=n + 1).map(lambda k: np.eye(k) * 1e-2),
        NOT_A_NUMBER,
    )


def _unit_quaternion(v):
    q = np.asarray(v, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        norm = np.linalg.norm(q)
    return q / norm if np.isfinite(norm) and norm > 1e-6 else np.array([1.0, 0.0, 0.0, 0.0])


class _Finite(AssertionError):
    pass


def _assert_finite(value, what):
    """No NaN or infinity in anything the API returned (recursing into tuples, lists, dicts)."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "fc" and not np.all(np.isfinite(value)):
            raise _Finite(f"{what} returned a non-finite array: {value}")
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise _Finite(f"{what} returned {value}")
    elif isinstance(value, (tuple, list)):
        for v in value:
            _assert_finite(v, what)
    elif isinstance(value, dict):
        for v in value.values():
            _assert_finite(v, what)


class FusionProblemMachine(RuleBasedStateMachine):
    """One problem per sequence, with the five sensors above; the model is the number of
    readings each sensor accepted."""

    sequences = 0
    steps = 0

    @initialize(
        lag=st.sampled_from([None, None, 0.5, 2.0]),
        keep_history=st.booleans(),
        solver=st.sampled_from(list(rf.SolverMethod)),
        free_rl=st.booleans(),
        max_time_gap=st.sampled_from([None, 5.0, math.inf]),
    )
    def start(self, lag, keep_history, solver, free_rl, max_time_gap):
        type(self).sequences += 1
        self.problem = rf.FusionProblem(
            fixed_lag_length=lag, keep_history=keep_history, solver=solver, max_time_gap=max_time_gap
        )
        self.problem.add_sensor("Odo", type=SENSORS["Odo"], master=True)
        self.problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.15], fixed=not free_rl)
        self.problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.5], fixed=not free_rl)
        for name, stype in SENSORS.items():
            if name != "Odo":
                self.problem.add_sensor(name, type=stype)
        self.accepted = dict.fromkeys(SENSORS, 0)
        self.t = 0.0

    # --- helpers -------------------------------------------------------------------------------

    def call(self, what, f, *args, mutates=True, finite=True, **kwargs):
        """Call ``f``: it returns (checked finite) or raises a documented error; an input error
        leaves the observable state as it was."""
        type(self).steps += 1
        before = snapshot(self.problem) if mutates else None
        try:
            result = f(*args, **kwargs)
        except INPUT_ERRORS as error:
            message = error.args[0] if isinstance(error, KeyError) else str(error)
            assert message, f"{what}: an error that says nothing"
            assert "internal error" not in message, f"{what}: {message}"
            if before is not None:
                assert_same_state(before, snapshot(self.problem))
            return None
        except DOCUMENTED as error:
            assert "internal error" not in str(error), f"{what}: {error}"
            return None
        if finite:
            _assert_finite(result, what)
        return result

    def _reading(self, sensor, t, z, cov):
        result = self.call(f"add_measurement({sensor})", self.problem.add_measurement, sensor, t, z, cov)
        if result is not None:
            assert isinstance(result, rf.MeasurementResult)
            assert (result.reason is None) == (result.status != rf.MeasurementStatus.REJECTED)
            self.accepted[sensor] += 1
        return result

    # --- readings ------------------------------------------------------------------------------

    @rule(
        dt=st.one_of(st.sampled_from([0.02, 0.02, 0.05, 0.1]), st.floats(-1.0, 2.0), EDGES),
        z=st.one_of(st.lists(st.floats(-20.0, 20.0), min_size=2, max_size=2), _vectors(2)),
        cov=_covariances(2),
        repeat=st.integers(1, 20),
    )
    def master_readings(self, dt, z, cov, repeat):
        for _ in range(repeat):
            t = self.t + dt if isinstance(dt, float) else dt
            result = self._reading("Odo", t, z, cov)
            if result == rf.MeasurementStatus.ATTACHED:
                self.t = t

    @rule(
        sensor=st.sampled_from(["GPS", "Gyro", "Mocap", "VO", "Beacon"]),
        offset=st.one_of(st.floats(-3.0, 1.0), EDGES, st.sampled_from([1e6, 1e12, -1e12])),
        data=st.data(),
    )
    def other_reading(self, sensor, offset, data):
        n = READING_SIZE[sensor]
        readings = [st.lists(st.floats(-5.0, 5.0), min_size=n, max_size=n), _vectors(n)]
        if sensor == "Beacon":
            readings.append(st.sampled_from(sorted(FAULTS)).map(lambda fault: [fault, 0.0, 0.0]))
        z = data.draw(st.one_of(*readings), label="z")
        if n == 7 and isinstance(z, list) and len(z) == 7 and all(isinstance(v, float) for v in z):
            z = list(z[:3]) + list(_unit_quaternion(z[3:]))
        cov = data.draw(_covariances(COVARIANCE_SIZE[sensor]), label="cov")
        t = data.draw(st.one_of(st.just(self.t + offset), NOT_A_NUMBER), label="t")
        self._reading(sensor, t, z, cov)

    @rule(t=st.one_of(st.floats(-1.0, 50.0), EDGES, NOT_A_NUMBER), u=_vectors(2))
    def control(self, t, u):
        self.call("add_control", self.problem.add_control, "Odo", t, u)

    @rule(sensor=st.one_of(st.sampled_from(list(SENSORS) + ["Sonar", "Extra"]), NOT_A_NUMBER), t=ANY_VALUE)
    def reading_of_unknown_or_garbage_sensor(self, sensor, t):
        if isinstance(sensor, str) and sensor in self.accepted:  # a good call, by chance
            self._reading(sensor, t, [0.0, 0.0, 0.0], [1.0] * 3)
        else:
            self.call("add_measurement", self.problem.add_measurement, sensor, t, [0.0, 0.0, 0.0], [1.0] * 3)

    @rule(
        name=st.one_of(st.sampled_from(["Extra", "GPS", "Odo"]), NOT_A_NUMBER),
        stype=st.sampled_from([*rf.SensorType, "LASER"]),
        master=st.one_of(st.booleans(), NOT_A_NUMBER),
    )
    def add_sensor(self, name, stype, master):
        known = set(self.problem.sensors)
        self.call("add_sensor", self.problem.add_sensor, name, stype, master)
        for added in set(self.problem.sensors) - known:
            self.accepted[added] = 0

    # --- configuration -------------------------------------------------------------------------

    @rule(
        ptype=st.sampled_from(list(rf.ParameterType)),
        name=st.sampled_from(PARAMETER_NAMES),
        value=_vectors(3) | _vectors(4) | _vectors(1),
        fixed=st.one_of(st.booleans(), NOT_A_NUMBER),
        time=st.sampled_from(list(rf.TimeDependency)),
        rate=st.one_of(st.sampled_from([0.1, 1.0, 2.0]), EDGES, NOT_A_NUMBER),
        a=st.one_of(st.integers(-2, 20), st.sampled_from([10**9, 2**62, 2**63, 2**64]), NOT_A_NUMBER),
        process=st.sampled_from(list(rf.ProcessModel)),
    )
    def add_parameter(self, ptype, name, value, fixed, time, rate, a, process):
        if isinstance(value, list) and len(value) == 4 and all(isinstance(v, float) for v in value):
            value = list(_unit_quaternion(value))
        kwargs = {"bandwidth": rate} if time == rf.TimeDependency.LIMITED_BANDWIDTH else {"spacing": rate}
        if process != rf.ProcessModel.NONE:
            size = len(value) if isinstance(value, (list, np.ndarray)) else 3
            kwargs.update(process_cov=[1e-4] * {1: 1, 3: 3, 4: 3}.get(size, 3), tau=5.0)
        self.call(
            "add_parameter", self.problem.add_parameter, ptype, name, value, fixed, time, a=a, process=process, **kwargs
        )

    @rule(source=st.sampled_from(PARAMETER_NAMES), to=st.sampled_from(PARAMETER_NAMES))
    def share_parameter(self, source, to):
        self.call("share_parameter", self.problem.share_parameter, source, to)

    @rule(name=st.sampled_from(PARAMETER_NAMES), value=_vectors(1) | _vectors(3) | _vectors(4))
    def set_parameter(self, name, value):
        self.call("set_parameter", self.problem.set_parameter, name, value)

    @rule(name=st.sampled_from(PARAMETER_NAMES), fixed=st.one_of(st.booleans(), NOT_A_NUMBER))
    def set_parameter_fixed(self, name, fixed):
        self.call("set_parameter_fixed", self.problem.set_parameter_fixed, name, fixed)

    @rule(sensor=st.sampled_from(list(SENSORS)), value=_vectors(3) | _vectors(4), fixed=st.booleans())
    def placement(self, sensor, value, fixed):
        self.call("set_sensor_displacement", self.problem.set_sensor_displacement, sensor, value, fixed)
        self.call("set_sensor_misalignment", self.problem.set_sensor_misalignment, sensor, value, fixed)

    @rule(sensor=st.sampled_from(list(SENSORS)), source=st.sampled_from(list(SENSORS)))
    def share_geometric_parameters(self, sensor, source):
        self.call("share_geometric_parameters", self.problem.share_geometric_parameters, sensor, source)

    @rule(std=_vectors(4))
    def constraint_std(self, std):
        self.call("set_constraint_std", self.problem.set_constraint_std, "Odo", std)

    @rule(
        sensor=st.sampled_from(list(SENSORS)),
        enabled=st.one_of(st.booleans(), NOT_A_NUMBER),
        chi2=st.one_of(st.none(), NUMBER, NOT_A_NUMBER),
        kernel=st.sampled_from([None, "HUBER", "CAUCHY", "TUKEY", 3]),
        k=st.one_of(NUMBER, NOT_A_NUMBER),
        threshold=st.one_of(st.none(), NUMBER),
        timing=st.sampled_from(["NEAREST", "INTERPOLATE", "LATEST", None]),
    )
    def sensor_switches(self, sensor, enabled, chi2, kernel, k, threshold, timing):
        self.call("set_sensor_enabled", self.problem.set_sensor_enabled, sensor, enabled)
        self.call("set_gate", self.problem.set_gate, sensor, chi2)
        self.call("set_robust_kernel", self.problem.set_robust_kernel, sensor, kernel, k)
        self.call("set_consensus", self.problem.set_consensus, sensor, threshold)
        self.call("set_sensor_timing", self.problem.set_sensor_timing, sensor, timing)

    @rule(
        name=st.sampled_from(PARAMETER_NAMES),
        value=_vectors(1) | _vectors(3),
        cov=_covariances(1) | _covariances(3),
        t=st.one_of(st.none(), NUMBER, NOT_A_NUMBER),
    )
    def parameter_prior(self, name, value, cov, t):
        self.call("add_prior", self.problem.add_prior, name, value, cov, t)

    @rule(t=st.one_of(NUMBER, NOT_A_NUMBER), cov=_covariances(6), data=st.data())
    def pose_prior(self, t, cov, data):
        pose = data.draw(st.one_of(st.just([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]), _vectors(7)), label="pose")
        self.call("add_pose_prior", self.problem.add_pose_prior, t, pose, cov)

    @rule(
        solver=st.sampled_from([*rf.SolverMethod, "NEWTON"]),
        tolerance=st.one_of(st.sampled_from([1e-12, 1e-6, 0.0]), NUMBER, NOT_A_NUMBER),
        pcg_iterations=st.one_of(st.none(), st.integers(-1, 500), st.just(2**70), NOT_A_NUMBER),
    )
    def solver_options(self, solver, tolerance, pcg_iterations):
        self.call("set_solver", self.problem.set_solver, solver)
        self.call("set_tolerances", self.problem.set_tolerances, tolerance, tolerance)
        self.call("set_pcg_options", self.problem.set_pcg_options, 1e-8, pcg_iterations)

    # --- estimation and queries ------------------------------------------------------------------

    @rule(iterations=st.one_of(st.integers(1, 8), st.integers(-3, 0), st.just(2**70), NOT_A_NUMBER))
    def estimate(self, iterations):
        # constant parameters: a time-varying one may gain samples from the readings attached
        # at the start of an estimate, which moves its value between samples
        values = {n: self.problem.get_parameter(n).copy() for n in self._constant_parameters()}
        type(self).steps += 1
        try:
            pose = self.problem.estimate(iterations=iterations)
        except INPUT_ERRORS:
            assert not (isinstance(iterations, int) and not isinstance(iterations, bool) and 1 <= iterations <= 8)
            return
        except rf.SolverError as error:
            assert "internal error" not in str(error)
            for name, value in values.items():
                after = self.problem.get_parameter(name)
                np.testing.assert_array_equal(after, value, err_msg=f"a failed estimate changed {name}")
            return
        _assert_finite(pose, "estimate")
        _assert_finite(self.problem.stats.final_cost, "stats.final_cost")

    @rule(
        t=st.one_of(st.floats(-1.0, 100.0), EDGES, NOT_A_NUMBER),
        method=st.sampled_from(["KINEMATIC", "CONSTANT_ACCELERATION", "MAGIC"]),
    )
    def predict(self, t, method):
        self.call("predict", self.problem.predict, t, method, mutates=False)

    @rule(name=st.sampled_from(PARAMETER_NAMES), t=st.one_of(NUMBER, NOT_A_NUMBER))
    def queries(self, name, t):
        self.call("get_parameter", self.problem.get_parameter, name, mutates=False)
        self.call("get_parameter(t)", self.problem.get_parameter, name, t, mutates=False)
        self.call("get_parameter_samples", self.problem.get_parameter_samples, name, mutates=False)
        self.call("get_parameter_covariance", self.problem.get_parameter_covariance, name)
        self.call("get_pose_covariance", self.problem.get_pose_covariance, t)

    @rule()
    def observers(self):
        for what, f in [
            ("get_trajectory", self.problem.get_trajectory),
            ("get_window", self.problem.get_window),
            ("get_newest_pose", self.problem.get_newest_pose),
            ("get_consensus_report", self.problem.get_consensus_report),
            ("parameters", lambda: self.problem.parameters),
            ("counts", lambda: self.problem.counts),
            ("window_start", lambda: self.problem.window_start),
        ]:
            # window_start is -inf in batch mode (documented)
            self.call(what, f, mutates=False, finite=what != "window_start")

    def _constant_parameters(self):
        return [n for n in self.problem.parameters if not self.problem.is_time_varying(n)]

    # --- invariants ------------------------------------------------------------------------------

    def _counted(self, sensor):
        c = self.problem.get_counts(sensor)
        assert sum(c["rejected_reasons"].values()) == c["rejected"]
        return c["attached"] + c["waiting"] + c["rejected"]

    @invariant()
    def counts_add_up(self):
        if not hasattr(self, "problem"):
            return
        for sensor, accepted in self.accepted.items():
            assert self._counted(sensor) == accepted, sensor

    @invariant()
    def poses_and_parameters_are_finite(self):
        if not hasattr(self, "problem"):
            return
        t, poses = self.problem.get_trajectory()
        _assert_finite(t, "get_trajectory times")
        _assert_finite(poses, "get_trajectory")
        np.testing.assert_allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-9)
        _assert_finite(self.problem.parameters, "parameters")

    @precondition(lambda self: hasattr(self, "problem"))
    @rule()
    def still_usable(self):
        """A master reading after the newest pose attaches (unless its sensor is off-window)."""
        t = self.problem.get_newest_pose()[0] + 0.02
        result = self._reading("Odo", t, [1.0, 1.0], [1e-4, 1e-4])
        assert result is not None, "a good master reading was refused"
        if result == rf.MeasurementStatus.ATTACHED:
            self.t = t


FusionProblemMachine.TestCase.settings = settings(
    max_examples=EXAMPLES,
    stateful_step_count=STEPS,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
)
TestFusionProblemFuzz = FusionProblemMachine.TestCase


def teardown_module(module):
    if LOG:
        with open(LOG, "a") as log:
            log.write(f"api sequences={FusionProblemMachine.sequences} steps={FusionProblemMachine.steps}\n")
