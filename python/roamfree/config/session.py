"""A configured run on a log: the problem, the readings, and the rules that make a recorded log
acceptable to the core.

:func:`load_config` reads a configuration, opens the log's sources and builds the
:class:`roamfree.FusionProblem` (:class:`Session`). Building needs two things only the log
knows, found by reading ahead (the readings read are kept and delivered):

* **t0**: the first pose is put 1 µs before the first master reading (the core refuses a master
  reading exactly at t0, and readings before the first master reading have no pose: they are
  not fed, and counted in :attr:`Session.before_first_master`);
* **x0**: the configured pose, or the first reading of an absolute sensor (position, and the
  heading given or taken from the course over ground once the robot has moved
  ``course_distance``; the lever arm is taken out), then free with a prior.

:meth:`Session.feed` adds a reading. A feature parameter configured ``first_sight`` is added
at its sensor's first reading, from the pose predicted at that time and the reading (the
inverse of the measurement model, for the ``FIXED_FEATURE_*`` types); a reading the core
refuses as bad input is counted per sensor in :attr:`Session.invalid` with its message, so
that one corrupt message does not end a replay.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..api import FusionProblem, MeasurementResult, ParameterType
from ..io import Reading
from ..quaternions import quat_mul, quat_to_rot
from .build import add_parameter, build_problem
from .errors import ConfigError
from .schema import RoamfreeConfig, read_config
from .sources import LogSources, open_sources

#: the first pose precedes the first master reading by this (s)
T0_LEAD = 1e-6
#: how far (s of log) to read ahead for the initial pose
LOOKAHEAD = 120.0


class Session:
    """A configuration built on a log (module comment). ``mode``: ``'calibrate'`` or ``'track'``;
    ``duration`` / ``start`` override the configuration's ``time`` window (s)."""

    def __init__(
        self,
        config: RoamfreeConfig,
        log: str | Path,
        mode: str = "calibrate",
        config_path: str | Path | None = None,
        duration: float | None = None,
        start: float | None = None,
    ):
        self.config = config
        self.mode = mode
        self.solver = config.solver(mode)
        self.config_path = None if config_path is None else Path(config_path)
        self.log = Path(log)
        self.sources: LogSources = open_sources(config, self.log)
        self.names = {s.name: s for s in self.sources.sensors}
        self.start = config.time.start if start is None else float(start)
        self.duration = config.time.duration if duration is None else duration
        #: readings not fed, per sensor: before the first master reading / outside the time window
        self.before_first_master: collections.Counter = collections.Counter()
        self.outside_window: collections.Counter = collections.Counter()
        #: sensor → [count, first error message] of readings the core refused as bad input
        self.invalid: dict[str, list] = {}
        self._buffer: collections.deque = collections.deque()
        #: the time of the log's first reading (``start`` counts from it), once read
        self.log_first_time: float | None = None
        self._stream = self._windowed(self.sources.readings())
        self.t_first_master = self._peek_first_master()
        t0 = config.initial_pose.t0 if config.initial_pose.t0 is not None else self.t_first_master - T0_LEAD
        self.t0 = float(t0)
        x0, fixed, prior = self._initial_pose()
        self.x0 = x0
        try:
            self.problem, self._first_sight = build_problem(
                config, self.sources.sensors, self.solver, self.t0, x0, fixed, str(self.config_path or "configuration")
            )
            if prior is not None:
                self.problem.add_pose_prior(self.t0, x0, prior)
        except ValueError as e:
            raise ConfigError(str(e)) from None
        #: parameters initialized at first sight: name → time of the sighting
        self.first_sighted: dict[str, float] = {}
        #: the master's readings alone, integrated from the same x0 with the initial parameters
        #: (never estimated): the dead-reckoning baseline
        self.dead_reckoning = self._dead_reckoning_problem()

    @property
    def feature_parameters(self) -> set[str]:
        """The names of the features' parameters (the positions and orientations of a
        ``one_per`` sensor's features), as distinct from calibration parameters."""
        return {
            f"{s.name}_{suffix}" for s in self.sources.sensors if s.family for suffix in ("Fposition", "Forientation")
        }

    def _dead_reckoning_problem(self) -> FusionProblem:
        master = self.config.master
        own = {n: p for n, p in self.config.parameters.items() if n.startswith(f"{master}_")}
        config = self.config.model_copy(update={"parameters": own, "shared_parameters": []})
        batch = self.solver.model_copy(update={"window": None, "keep_history": True})
        logical = [s for s in self.sources.sensors if s.name == master]
        problem, _ = build_problem(config, logical, batch, self.t0, self.x0, True, "dead reckoning")
        return problem

    # --- the stream -------------------------------------------------------------------------

    def _windowed(self, stream: Iterator[Reading]) -> Iterator[Reading]:
        first = None
        for r in stream:
            if first is None:
                first = self.log_first_time = r.t
            if r.t < first + self.start or (self.duration is not None and r.t > first + self.start + self.duration):
                self.outside_window[r.sensor] += 1
                continue
            yield r

    def _next(self) -> Reading | None:
        return next(self._stream, None)

    def _peek_first_master(self) -> float:
        master = self.config.master
        while True:
            r = self._next()
            if r is None:
                raise ConfigError(f"{self.log}: no reading of the master sensor '{master}' in the part of the log used")
            if r.sensor == master:
                self._buffer.append(r)
                return r.t
            self.before_first_master[r.sensor] += 1

    def readings(self) -> Iterator[Reading]:
        """The readings to feed, in time order (the ones read ahead first)."""
        while self._buffer:
            yield self._buffer.popleft()
        for r in self._stream:
            if r.t < self.t_first_master:
                self.before_first_master[r.sensor] += 1
                continue
            yield r

    def _lookahead(self, until) -> Reading | None:
        """Read ahead (keeping what is read) until ``until(reading)``; the first such reading."""
        for r in self._buffer:
            if until(r):
                return r
        horizon = self.t_first_master + LOOKAHEAD
        while True:
            r = self._next()
            if r is None:
                return None
            self._buffer.append(r)
            if until(r):
                return r
            if r.t > horizon:
                return None

    # --- the initial pose ---------------------------------------------------------------

    def _initial_pose(self) -> tuple[list[float], bool, np.ndarray | None]:
        ip = self.config.initial_pose
        std = None if ip.std is None else np.square(ip.std)
        if ip.pose is not None:
            return list(ip.pose), ip.is_fixed, None if ip.is_fixed else std
        if ip.planar is not None:
            x, y, h = ip.planar
            pose = [x, y, 0.0, math.cos(math.radians(h) / 2), 0.0, 0.0, math.sin(math.radians(h) / 2)]
            return pose, ip.is_fixed, None if ip.is_fixed else std
        if ip.from_sensor is None:
            return [0, 0, 0, 1, 0, 0, 0], ip.is_fixed, None if ip.is_fixed else std
        return self._pose_from_absolute(ip, std)

    def _pose_from_absolute(self, ip, std):
        name = ip.from_sensor
        s = self.config.sensors[name]
        first = self._lookahead(lambda r: r.sensor == name)
        if first is None:
            raise ConfigError(
                f"initial_pose.from_sensor: sensor '{name}' has no reading within {LOOKAHEAD:g} s of the start"
            )
        lever = np.zeros(3) if s.displacement is None else np.asarray(s.displacement.value, dtype=float)
        if s.type == "ABSOLUTE_POSE":
            q = np.asarray(first.z[3:7])
            q_os = np.array([1.0, 0, 0, 0]) if s.misalignment is None else s.misalignment.quaternion_wxyz()
            q_wo = quat_mul(q, np.array([q_os[0], -q_os[1], -q_os[2], -q_os[3]]))
            p = np.asarray(first.z[:3]) - quat_to_rot(q_wo) @ lever
            spread = np.sqrt(np.diag(first.cov))
            pose = [*p, *q_wo]
        else:
            if ip.heading_deg is not None:
                heading = math.radians(ip.heading_deg)
            else:
                p0 = np.asarray(first.z[:2])
                far = self._lookahead(
                    lambda r: r.sensor == name and np.linalg.norm(np.asarray(r.z[:2]) - p0) >= ip.course_distance
                )
                if far is None:
                    raise ConfigError(
                        f"initial_pose: sensor '{name}' does not move {ip.course_distance:g} m within {LOOKAHEAD:g} s, "
                        "so the heading cannot be taken from the course; give initial_pose.heading_deg"
                    )
                heading = math.atan2(far.z[1] - first.z[1], far.z[0] - first.z[0])
            q_wo = np.array([math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)])
            p = np.asarray(first.z[:3]) - quat_to_rot(q_wo) @ lever
            sigma = np.sqrt(np.diag(first.cov))
            spread = np.concatenate([sigma, [0.05, 0.05, 0.1 if ip.heading_deg is not None else 0.5]])
            pose = [*p, *q_wo]
        fixed = ip.is_fixed
        prior = np.square(spread) if std is None else std
        return [float(v) for v in pose], fixed, None if fixed else prior

    # --- feeding --------------------------------------------------------------------------

    def feed(self, reading: Reading) -> MeasurementResult | None:
        """Add one reading (module comment); ``None`` if it was refused as bad input (counted)."""
        name = reading.sensor
        if name in self._first_sight and not self._initialize_features(reading):
            return None
        if name == self.config.master:
            try:
                self.dead_reckoning.add_measurement(name, reading.t, reading.z, reading.cov)
            except (ValueError, KeyError):
                pass  # counted below, by the problem itself
        try:
            return self.problem.add_measurement(name, reading.t, reading.z, reading.cov)
        except (ValueError, KeyError) as e:
            entry = self.invalid.setdefault(name, [0, str(e)])
            entry[0] += 1
            return None

    def _initialize_features(self, reading: Reading) -> bool:
        name = reading.sensor
        try:
            pose = self.problem.predict(reading.t)
        except ValueError as e:
            entry = self.invalid.setdefault(name, [0, f"no pose to initialize its feature from ({e})"])
            entry[0] += 1
            return False
        p_s, q_ws = sensor_pose(self.problem, name, pose)
        values = feature_from_reading(self.names[name].config.type, p_s, q_ws, np.asarray(reading.z, dtype=float))
        logical = self.names[name]
        for full, suffix in self._first_sight.pop(name):
            p = logical.config.parameters[suffix]
            ptype = ParameterType.QUATERNION if suffix == "Forientation" else ParameterType.EUCLIDEAN_3D
            add_parameter(self.problem, full, ptype, p, values[suffix])
            self.first_sighted[full] = reading.t
        return True


def sensor_pose(problem: FusionProblem, sensor: str, pose) -> tuple[np.ndarray, np.ndarray]:
    """(p_S, q_WS) of ``sensor`` for the robot pose ``pose``: ``p_S = p + R S``, ``q_WS = q ⊗ q_OS``."""
    pose = np.asarray(pose, dtype=float)
    d = problem.get_parameter(f"{sensor}_displacement")
    q_os = problem.get_parameter(f"{sensor}_misalignment")
    return pose[:3] + quat_to_rot(pose[3:7]) @ d, quat_mul(pose[3:7], q_os)


def feature_from_reading(sensor_type: str, p_s, q_ws, z) -> dict[str, np.ndarray]:
    """The feature parameters that explain reading ``z`` from the sensor pose (p_S, q_WS): the
    inverse of the ``FIXED_FEATURE_*`` models (docs/sensors.md)."""
    R = quat_to_rot(q_ws)
    if sensor_type == "FIXED_FEATURE_RANGE_BEARING":
        rho, beta = z[0], z[1]
        eps = z[2] if len(z) > 2 else 0.0
        local = rho * np.array([math.cos(eps) * math.cos(beta), math.cos(eps) * math.sin(beta), math.sin(eps)])
        return {"Fposition": p_s + R @ local}
    if sensor_type == "FIXED_FEATURE_POSITION":
        return {"Fposition": p_s + R @ z[:3]}
    if sensor_type == "FIXED_FEATURE_POSE":
        return {"Fposition": p_s + R @ z[:3], "Forientation": quat_mul(q_ws, z[3:7])}
    raise ValueError(f"first_sight is not defined for {sensor_type}")


def load_config(
    path: str | Path,
    log: str | Path | None = None,
    mode: str = "calibrate",
    duration: float | None = None,
    start: float | None = None,
) -> Session:
    """Read the configuration at ``path`` and build it on ``log`` (default: the configuration's
    ``log:``, relative to the file): a :class:`Session` with ``.problem`` (the
    :class:`roamfree.FusionProblem`), ``.readings()`` and ``.feed(reading)``."""
    config = read_config(path)
    if log is None:
        if config.log is None:
            raise ConfigError(f"{path}: no log given, and the configuration has no log: field")
        log = Path(path).parent / config.log
    return Session(config, log, mode, config_path=path, duration=duration, start=start)
