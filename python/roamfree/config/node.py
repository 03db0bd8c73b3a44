"""The live ROS 2 node's :class:`roamfree.ros2.NodeSpec` from a configuration file, the same file
``roamfree track`` replays a bag with.

:func:`node_spec_from_config` reads the file (:func:`~roamfree.config.schema.read_config`) and
takes from it:

* the **topics**: every enabled sensor with a bag source (``topic:``), converted as a bag's
  messages are (:class:`roamfree.io.TopicSpec`, docs/io.md), with the configured message type
  when one is given; a CSV source is refused (a live node reads topics);
* the **solver**: the ``track:`` section (window, method, iterations, and ``rate``, the node's
  estimates per second of wall time);
* the **problem** ``make_problem(t)``: the configured sensors, placements, parameters, priors,
  outlier handling and shared parameters (:func:`~roamfree.config.build.build_problem`), with
  the first pose :data:`~roamfree.config.session.T0_LEAD` before ``t`` — the node calls it with
  the first reading's stamp, and the core refuses a master reading exactly at the first pose;
* the node's own options from the ``node:`` section (:class:`~roamfree.config.schema.NodeOptions`).

What a replay reads ahead for cannot be had live, so it is done as follows:

* ``initial_pose.from_sensor``: the first pose is at the ENU origin (the first fix when
  ``enu_origin`` is not given, less the sensor's lever arm at heading ``heading_deg`` or 0),
  free, with a prior of the configured ``std`` or of 5 m in position and π rad in heading —
  the heading is left to the data, as the course over ground is not known yet;
* ``variance_scale`` and ``time_offset`` are applied to each reading as it is added (the same
  ``D Σ D`` and time shift as for a replay); ``average`` is not: live readings are added one by
  one at their own rate;
* a parameter configured ``first_sight`` is left to the core, which sets it from the first
  reading (free, without the configured prior).

At shutdown the node writes the calibrated configuration with
:func:`~roamfree.config.calibrated.write_calibrated`: the file with the estimates and their 1σ.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..api import FusionProblem, SolverError
from .build import build_problem
from .calibrated import write_calibrated
from .errors import ConfigError
from .observability import check, estimated_parameters
from .schema import RoamfreeConfig, read_config
from .sensors import BagSource, CsvSource
from .session import T0_LEAD
from .sources import LogicalSensor, _cov_dim, _topic_spec
from .yaml_io import read_yaml


class _LiveProblem(FusionProblem):
    """A :class:`FusionProblem` that applies the configuration's per-sensor ``variance_scale``
    (``Σ ← D Σ D``) and ``time_offset`` to each reading it is given (module comment)."""

    def __init__(self, *args, scales: dict, offsets: dict, **kw):
        super().__init__(*args, **kw)
        self._scales = scales
        self._offsets = offsets

    def add_measurement(self, sensor, t, z, cov):
        D = self._scales.get(sensor)
        if D is not None:
            c = np.asarray(cov, dtype=float)
            cov = D @ (np.diag(c) if c.ndim == 1 else c) @ D
        return super().add_measurement(sensor, t + self._offsets.get(sensor, 0.0), z, cov)


def _live_sensors(config: RoamfreeConfig, path: str) -> list[LogicalSensor]:
    sensors = []
    for name, s in config.sensors.items():
        if isinstance(s.source, CsvSource):
            raise ConfigError(
                f"{path}: sensors.{name}: reads the CSV file '{s.source.file}'; a live node reads topics (source: "
                "{topic: …})"
            )
        sensors.append(LogicalSensor(name, s))
    if not any(isinstance(s.source, BagSource) and s.enabled for s in config.sensors.values()):
        raise ConfigError(f"{path}: no enabled sensor reads a topic")
    return sensors


def _initial_pose(config: RoamfreeConfig) -> tuple[list[float], bool, np.ndarray | None]:
    """(x0, fixed, prior variances) of the first pose (module comment)."""
    ip = config.initial_pose
    std = None if ip.std is None else np.square(ip.std)
    if ip.pose is not None:
        return list(ip.pose), ip.is_fixed, None if ip.is_fixed else std
    if ip.planar is not None:
        x, y, h = ip.planar
        h = math.radians(h)
        return [x, y, 0.0, math.cos(h / 2), 0.0, 0.0, math.sin(h / 2)], ip.is_fixed, None if ip.is_fixed else std
    if ip.from_sensor is None:
        return [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], ip.is_fixed, None if ip.is_fixed else std
    s = config.sensors[ip.from_sensor]
    heading = 0.0 if ip.heading_deg is None else math.radians(ip.heading_deg)
    lever = np.zeros(3) if s.displacement is None else np.asarray(s.displacement.value, dtype=float)
    c, sn = math.cos(heading), math.sin(heading)
    p = -np.array([c * lever[0] - sn * lever[1], sn * lever[0] + c * lever[1], lever[2]])
    x0 = [*map(float, p), math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)]
    spread = np.square([5.0, 5.0, 5.0, 0.05, 0.05, 0.1 if ip.heading_deg is not None else math.pi])
    return x0, ip.is_fixed, None if ip.is_fixed else (spread if std is None else std)


def node_spec_from_config(path: str | Path):
    """The :class:`roamfree.ros2.NodeSpec` of the configuration at ``path`` (module comment);
    a configuration that cannot run live is a one-line :class:`ConfigError`."""
    from ..ros2.spec import NodeSpec  # the node's interface: imported here, so config needs no ros2

    path = str(path)
    config = read_config(path)
    raw, _ = read_yaml(path)
    sensors = _live_sensors(config, path)
    solver = config.solver("track")
    live = [ls for ls in sensors if isinstance(ls.config.source, BagSource) and ls.config.enabled]
    scales = {}
    for ls in live:
        if ls.config.covariance is not None:
            D = ls.config.covariance.scale_matrix(_cov_dim(ls.config))
            if D is not None:
                scales[ls.name] = D
    offsets = {ls.name: ls.config.time_offset for ls in live if ls.config.time_offset}
    x0, x0_fixed, prior = _initial_pose(config)

    def make_problem(t: float) -> FusionProblem:
        t0 = float(t) - T0_LEAD if config.initial_pose.t0 is None else float(config.initial_pose.t0)

        def factory(**kw):
            return _LiveProblem(scales=scales, offsets=offsets, **kw)

        problem, _ = build_problem(config, sensors, solver, t0, x0, x0_fixed, path, problem_class=factory)
        if prior is not None:
            problem.add_pose_prior(t0, x0, prior)
        return problem

    def write(problem: FusionProblem, out: Path) -> None:
        session = SimpleNamespace(problem=problem, config=config, sources=SimpleNamespace(sensors=sensors))
        estimated, _ = estimated_parameters(session)
        try:
            report = check(problem, estimated, config.observability)
            sigmas, findings = report.sigmas, report.findings
        except (SolverError, ValueError):  # no covariance at this estimate: the values without their 1σ
            sigmas, findings = {}, ()
        write_calibrated(out, session, raw, sigmas, findings, log="the live node's topics")

    options = config.node
    return NodeSpec(
        make_problem=make_problem,
        topics=[_topic_spec(ls.name, ls.config) for ls in live],
        message_types={
            ls.config.source.topic: ls.config.source.message for ls in live if ls.config.source.message is not None
        },
        t0=config.initial_pose.t0,
        enu_origin=None if config.enu_origin is None else tuple(config.enu_origin),
        rate=solver.rate if solver.rate is not None else 10.0,
        iterations=solver.iterations,
        write_calibrated=write,
        **options.model_dump(exclude_none=True),
    )
