"""A :class:`roamfree.FusionProblem` from a configuration: sensors, placements, parameters,
priors, outlier handling, shared parameters — everything but the initial pose's time and value
(from the log, :mod:`roamfree.config.session`) and the features initialized at first sight.

Parameter names follow the core: ``<sensor>_<suffix>`` (``Odo_r``, ``Gyro_bias``,
``GPS_displacement``), a world parameter by its suffix alone (``gravity``). The domain of a
sensor's parameter is the one its type's registry entry says. A ``one_per`` family adds the
configured sensor itself (no readings: it holds the placement, ``Tree_displacement``) and one
member per key placed by it (``share_geometric_parameters``); the members' own parameters
(``Tree_3_Fposition``) take the family's configuration, per key where it is given per key.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..api import SENSOR_SPECS, FusionProblem, ParameterType
from .errors import ConfigError
from .parameters import FIRST_SIGHT, Parameter, as_array
from .schema import RoamfreeConfig, Solver
from .sensors import DELAY
from .sources import LogicalSensor


def parameter_type(domain: str, dim: int) -> ParameterType:
    if domain == "QUATERNION":
        return ParameterType.QUATERNION
    if domain == "SE3":
        return ParameterType.SE3
    return ParameterType.EUCLIDEAN_ND if dim != 1 else ParameterType.EUCLIDEAN_1D


def sensor_parameter(sensor: str, sensor_type: str, suffix: str) -> tuple[str, ParameterType]:
    """(full name, type) of a sensor's parameter ``suffix``."""
    if suffix == DELAY:
        return f"{sensor}_{DELAY}", ParameterType.EUCLIDEAN_1D
    spec = next(p for p in SENSOR_SPECS[sensor_type].parameters if p.suffix == suffix)
    return (suffix if spec.world else f"{sensor}_{suffix}"), parameter_type(spec.domain, spec.dim)


def add_parameter(problem: FusionProblem, name: str, ptype: ParameterType, p: Parameter, value) -> None:
    """Add parameter ``name`` with initial ``value`` and ``p``'s fixed flag, time dependency and prior."""
    kw = {}
    if p.time is not None:
        t = p.time
        kw = dict(
            time=t.dependency, bandwidth=t.bandwidth, a=t.a, spacing=t.spacing, process=t.process,
            process_cov=t.process_cov, tau=t.tau,
        )  # fmt: skip
    problem.add_parameter(ptype, name, np.asarray(value, dtype=float), fixed=p.fixed, **kw)
    if p.prior is not None:
        prior_value = value if p.prior.value is None else as_array(p.prior.value)
        dim = 3 if ptype == ParameterType.QUATERNION else 6 if ptype == ParameterType.SE3 else len(as_array(value))
        problem.add_prior(name, prior_value, p.prior.covariance(dim))


def _place(problem: FusionProblem, name: str, logical: LogicalSensor) -> None:
    s = logical.config
    if s.displacement is not None:
        d = s.displacement
        problem.set_sensor_displacement(name, as_array(d.value), fixed=d.fixed)
        if d.prior is not None:
            value = as_array(d.value if d.prior.value is None else d.prior.value)
            problem.add_prior(f"{name}_displacement", value, d.prior.covariance(3))
    if s.misalignment is not None:
        m = s.misalignment
        q = m.quaternion_wxyz()
        problem.set_sensor_misalignment(name, q, fixed=m.fixed)
        if m.prior is not None:
            value = q if m.prior.value is None else as_array(m.prior.value)
            if value.shape[0] == 3:  # [roll, pitch, yaw] in degrees, as everywhere for misalignments
                from ..api import rpy_degrees_to_quaternion

                value = rpy_degrees_to_quaternion(*value)
            problem.add_prior(f"{name}_misalignment", value, m.prior.covariance(3))


def _configure(problem: FusionProblem, name: str, logical: LogicalSensor) -> list[tuple[str, str]]:
    """Parameters and options of one logical sensor; returns the (parameter, suffix) pairs
    left for first sight."""
    s = logical.config
    later = []
    for suffix, p in s.parameters.items():
        full, ptype = sensor_parameter(name, s.type, suffix)
        if p.value == FIRST_SIGHT:
            later.append((full, suffix))
            continue
        add_parameter(problem, full, ptype, p, p.initial(logical.key))
    if s.robust_kernel is not None:
        problem.set_robust_kernel(name, s.robust_kernel.kernel, s.robust_kernel.scale)
    if s.gate is not None:
        problem.set_gate(name, s.gate)
    if s.consensus is not None:
        problem.set_consensus(name, s.consensus)
    if s.timing != "NEAREST":
        problem.set_sensor_timing(name, s.timing)
    if s.constraint_std is not None:
        problem.set_constraint_std(name, s.constraint_std)
    if not s.enabled:
        problem.set_sensor_enabled(name, False)
    return later


def _fail(where: str, e: Exception) -> ConfigError:
    msg = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
    return ConfigError(f"{where}: {msg}")


def build_problem(
    config: RoamfreeConfig,
    sensors: Sequence[LogicalSensor],
    solver: Solver,
    t0: float,
    x0: Sequence[float],
    x0_fixed: bool,
    source: str = "configuration",
    problem_class=FusionProblem,
) -> tuple[FusionProblem, dict[str, list[tuple[str, str]]]]:
    """The problem (module comment) and, per logical sensor, its parameters to add at first sight;
    ``problem_class``: what makes the problem (a :class:`FusionProblem` subclass for the live node)."""
    problem = problem_class(
        fixed_lag_length=solver.window,
        t0=t0,
        x0=x0,
        solver=solver.method,
        x0_fixed=x0_fixed,
        keep_history=solver.keep_history,
        max_time_gap=solver.max_time_gap,
    )
    problem.set_tolerances(solver.function_tolerance, solver.step_tolerance)
    if solver.pcg is not None:
        problem.set_pcg_options(solver.pcg.relative_tolerance, solver.pcg.max_iterations)
    if solver.relinearization_threshold is not None:
        problem.set_relinearization_threshold(solver.relinearization_threshold)
    first_sight: dict[str, list[tuple[str, str]]] = {}
    families_done: set[str] = set()
    for logical in sensors:
        s = logical.config
        where = f"{source}: sensors.{logical.family or logical.name}"
        try:
            if logical.family is not None and logical.family not in families_done:
                problem.add_sensor(logical.family, s.type)  # holds the family's placement
                _place(problem, logical.family, logical)
                families_done.add(logical.family)
            problem.add_sensor(logical.name, s.type, master=s.master)
            if logical.family is not None:
                problem.share_geometric_parameters(logical.name, logical.family)
            elif s.same_placement_as is None:
                _place(problem, logical.name, logical)
        except (ValueError, KeyError) as e:
            raise _fail(where, e) from None
    for logical in sensors:
        s = logical.config
        where = f"{source}: sensors.{logical.family or logical.name}"
        try:
            if s.same_placement_as is not None:
                problem.share_geometric_parameters(logical.name, s.same_placement_as)
            later = _configure(problem, logical.name, logical)
        except (ValueError, KeyError) as e:
            raise _fail(where, e) from None
        if later:
            first_sight[logical.name] = later
    for name, p in config.parameters.items():
        try:
            ptype = _top_level_type(config, name, p)
            add_parameter(problem, name, ptype, p, p.initial())
        except (ValueError, KeyError) as e:
            raise _fail(f"{source}: parameters.{name}", e) from None
    for k, share in enumerate(config.shared_parameters):
        try:
            problem.share_parameter(share.same_as, share.name)
        except (ValueError, KeyError) as e:
            raise _fail(f"{source}: shared_parameters[{k}]", e) from None
    return problem, first_sight


def _top_level_type(config: RoamfreeConfig, name: str, p: Parameter) -> ParameterType:
    """A top-level parameter's type: the registry's for a world parameter or a sensor's
    ``<sensor>_<suffix>``, else Euclidean of its value's length."""
    if p.value == FIRST_SIGHT or p.per_key:
        raise ValueError("first_sight and per-key values are for the parameters of a sensor")
    for spec in SENSOR_SPECS.values():
        for ps in spec.parameters:
            if ps.world and ps.suffix == name:
                return parameter_type(ps.domain, ps.dim)
    for sensor, s in config.sensors.items():
        for ps in s.spec.parameters:
            if name == f"{sensor}_{ps.suffix}":
                return parameter_type(ps.domain, ps.dim)
    return parameter_type("EUCLIDEAN", len(as_array(p.value)))
