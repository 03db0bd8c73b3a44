"""The live node's estimator, without ROS: messages in, readings added, estimates out.

:class:`LiveTracker` owns the :class:`roamfree.FusionProblem` of a :class:`NodeSpec` and one
:class:`roamfree.io.MessageConverter` per configured topic (the conversions of bags, applied to
live messages by attribute name). Its two entry points run on different threads:

* :meth:`LiveTracker.on_message` (subscription callbacks, any thread): converts a message and
  adds its reading — a short critical section, never a solve. Every message is accounted for in
  :class:`TopicTally`: ``messages = readings + skipped + errors`` (a skipped message carries no
  reading, e.g. a NavSatFix without a fix; an error is a message the conversion or the problem
  refused, with its one-line reason kept), and ``readings = attached + waiting + rejected`` as
  the problem answered (out-of-order readings are the smoother's business: inside the window they
  attach, older than the window they are rejected with that reason, counted by reason).
* :meth:`LiveTracker.step` (the estimation thread): ``estimate(iterations)`` (the core releases
  the GIL, so callbacks go on adding readings meanwhile), then the pose to publish — the newest
  pose node, or :meth:`FusionProblem.predict` at the time given (latency compensation) — with
  the newest pose's 6×6 covariance on ``[δp (W, m), δθ (O, rad)]`` and the body twist of the two
  newest poses.

The problem is made when the first reading arrives (its stamp is ``t0``) unless the spec gives
``t0``. Runtime switches (:meth:`set_sensor_enabled`, :meth:`set_parameter_fixed`) made before
that are applied when it is made.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..api import FusionProblem, MeasurementStatus, SolverError
from ..io import LocalEnu, MessageConverter, ReadError
from ..quaternions import quat_conj, quat_mul, quat_to_rot
from .spec import NodeSpec


@dataclass
class TopicTally:
    """What became of one topic's messages for one sensor (module comment)."""

    topic: str
    sensor: str
    messages: int = 0
    readings: int = 0
    skipped: dict = field(default_factory=dict)
    errors: int = 0
    last_error: str = ""
    attached: int = 0
    waiting: int = 0
    rejected: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Estimate:
    """One cycle's output: the pose ``[x y z qw qx qy qz]`` of O in W at time ``t`` (s)."""

    t: float
    pose: np.ndarray
    #: newest pose node's time and whether ``pose`` was predicted beyond (or before) it
    newest_t: float
    predicted: bool
    #: 6×6 on [δp (W), δθ (O)] of the newest pose, or None (not asked, or not determined)
    covariance: np.ndarray | None
    #: body twist [vx vy vz ωx ωy ωz] (O frame) between the two newest poses, or None
    twist: np.ndarray | None


def body_twist(t0: float, x0: np.ndarray, t1: float, x1: np.ndarray) -> np.ndarray:
    """Constant body twist taking pose ``x0`` at ``t0`` to ``x1`` at ``t1``: v = R0ᵀ (p1 − p0)/dt,
    ω = log(q0⁻¹ q1)/dt (first order in dt; what Odometry's twist in ``child_frame_id`` means)."""
    dt = t1 - t0
    R0 = quat_to_rot(x0[3:])
    v = R0.T @ (x1[:3] - x0[:3]) / dt
    dq = quat_mul(quat_conj(x0[3:]), x1[3:])
    if dq[0] < 0:
        dq = -dq
    s = float(np.linalg.norm(dq[1:]))
    angle = 2.0 * math.atan2(s, float(dq[0]))
    w = np.zeros(3) if s < 1e-15 else dq[1:] * (angle / s) / dt
    return np.concatenate([v, w])


class LiveTracker:
    """The estimator of a live node (module comment). ``msgtypes``: topic → message type of
    every configured topic known now; :meth:`add_topic` adds one found later."""

    def __init__(self, spec: NodeSpec, msgtypes: dict[str, str]):
        self.spec = spec
        self.enu = LocalEnu(spec.enu_origin)
        self._lock = threading.Lock()
        self._converters: dict[str, list[tuple[MessageConverter, TopicTally]]] = {}
        self.tallies: list[TopicTally] = []
        for topic_spec in spec.topics:
            self.tallies.append(TopicTally(topic_spec.topic, topic_spec.sensor))
        for topic, msgtype in msgtypes.items():
            self.add_topic(topic, msgtype)
        self._pending_enabled: dict[str, bool] = {}
        self._pending_fixed: dict[str, bool] = {}
        self.solver_errors = 0
        self.last_solver_error = ""
        self.prediction_fallbacks = 0
        self.readings_added = 0
        self.problem: FusionProblem | None = None
        if spec.t0 is not None:
            self.problem = spec.make_problem(float(spec.t0))

    # --- topics and messages (callback threads) ---------------------------------------------

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Make the converters of ``topic``; raises :class:`ReadError` for a type that cannot give
        the configured sensor type."""
        convs = []
        for topic_spec, tally in zip(self.spec.topics, self.tallies):
            if topic_spec.topic == topic:
                convs.append((MessageConverter(topic_spec, msgtype, self.enu, where="node: "), tally))
        with self._lock:
            self._converters[topic] = convs

    @property
    def topics(self) -> list[str]:
        """The configured topics, in configuration order, each once."""
        return list(dict.fromkeys(s.topic for s in self.spec.topics))

    def on_message(self, topic: str, msg, receive_ns: int | None = None) -> None:
        """Convert ``msg`` of ``topic`` with each of its converters and add the readings."""
        with self._lock:
            for conv, tally in self._converters.get(topic, ()):
                tally.messages += 1
                try:
                    reading = conv.convert(msg, receive_ns)
                except ReadError as e:
                    self._error(tally, str(e))
                    continue
                if reading is None:  # counted by the converter, by reason
                    tally.skipped = dict(conv.counts.skipped)
                    continue
                if self.problem is None:
                    self._make_problem(reading.t)
                try:
                    result = self.problem.add_measurement(reading.sensor, reading.t, reading.z, reading.cov)
                except (ValueError, KeyError) as e:
                    self._error(tally, f"{topic} (sensor '{reading.sensor}') at t={reading.t!r}: {e}")
                    continue
                tally.readings += 1
                self.readings_added += 1
                if result.status == MeasurementStatus.ATTACHED:
                    tally.attached += 1
                elif result.status == MeasurementStatus.WAITING:
                    tally.waiting += 1
                else:
                    name = result.reason.name if result.reason is not None else "UNKNOWN"
                    tally.rejected[name] = tally.rejected.get(name, 0) + 1

    @staticmethod
    def _error(tally: TopicTally, message: str) -> None:
        tally.errors += 1
        tally.last_error = message

    def _make_problem(self, t0: float) -> None:
        problem = self.spec.make_problem(float(t0))
        for sensor, enabled in self._pending_enabled.items():
            problem.set_sensor_enabled(sensor, enabled)
        for name, fixed in self._pending_fixed.items():
            problem.set_parameter_fixed(name, fixed)
        self.problem = problem

    # --- runtime switches ---------------------------------------------------------------------

    def set_sensor_enabled(self, sensor: str, enabled: bool) -> None:
        with self._lock:
            self._pending_enabled[sensor] = bool(enabled)
            if self.problem is not None:
                self.problem.set_sensor_enabled(sensor, bool(enabled))

    def set_parameter_fixed(self, name: str, fixed: bool) -> None:
        with self._lock:
            self._pending_fixed[name] = bool(fixed)
            if self.problem is not None:
                self.problem.set_parameter_fixed(name, bool(fixed))

    def sensor_enabled(self, sensor: str) -> bool:
        return self._pending_enabled.get(sensor, True)

    # --- estimation (its own thread) ------------------------------------------------------------

    def step(self, clock: Callable[[], float] | None = None) -> Estimate | None:
        """One estimation cycle; ``clock()`` (s) is read after the solve, just before the
        prediction, as the time to predict to with ``publish_at='now'`` (so that the pose is for
        the moment it is published, the solve's own duration included).
        ``None`` before the first reading (nothing to estimate from), or when the solver refused
        (counted, reason kept)."""
        problem = self.problem
        if problem is None or self.readings_added == 0:
            return None
        try:
            problem.estimate(self.spec.iterations)
        except SolverError as e:
            self.solver_errors += 1
            self.last_solver_error = str(e)
            return None
        t_new, x_new = problem.get_newest_pose()
        t_new, x_new = float(t_new), np.asarray(x_new, dtype=float)
        t, pose, predicted = t_new, x_new, False
        now = clock() if clock is not None and self.spec.publish_at == "now" else None
        if now is not None and now != t_new:
            try:
                pose, t, predicted = np.asarray(problem.predict(now), dtype=float), float(now), True
            except ValueError:
                self.prediction_fallbacks += 1
        cov = None
        if self.spec.publish_covariance:
            try:
                cov = np.asarray(problem.get_pose_covariance(t_new), dtype=float)
            except SolverError:
                cov = None
        times, poses = problem.get_window()
        twist = None
        if len(times) >= 2 and times[-1] > times[-2]:
            twist = body_twist(float(times[-2]), np.asarray(poses[-2]), float(times[-1]), np.asarray(poses[-1]))
        return Estimate(t, pose, t_new, predicted, cov, twist)

    def parameter_report(self, sigmas: bool = True) -> list[tuple[str, np.ndarray, bool, np.ndarray | None]]:
        """(name, value, fixed, standard deviations or None) of every parameter."""
        problem = self.problem
        if problem is None:
            return []
        out = []
        for name, value in sorted(problem.parameters.items()):
            fixed = bool(problem.is_parameter_fixed(name))
            sigma = None
            if sigmas and not fixed and not problem.is_time_varying(name):
                try:
                    sigma = np.sqrt(np.clip(np.diag(problem.get_parameter_covariance(name)), 0.0, None))
                except (SolverError, NotImplementedError, ValueError):
                    sigma = None
            out.append((name, np.asarray(value, dtype=float), fixed, sigma))
        return out
