"""One topic of a bag (or of a live node) → readings of one sensor: the topic's
configuration (:class:`TopicSpec`), and :class:`MessageConverter`, which applies the message
conversions of :mod:`roamfree.io.ros_messages` with the time-stamp and covariance policy:

* the time stamp is the message's header stamp (``stamp='header'``) or the bag's receive time
  (``'receive'``); a zero header stamp (never set by its publisher) is an error;
* the covariance is the message's when it has one and ``prefer_message_covariance`` (it must
  then be symmetric positive definite), else the configured one, else an error naming the field
  and the sensor;
* a message that carries no reading (no GNSS fix, other joints) is counted by reason in
  :class:`TopicCounts`, never dropped silently.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..api import SensorType
from .errors import ReadError
from .geodesy import LocalEnu
from .readings import Reading
from .ros_messages import CONVERSIONS, COV_DIM, JOINT_STATE, Unavailable, normalize_msgtype, stamp_seconds


@dataclass
class TopicSpec:
    """What one topic gives: readings of ``sensor`` (its name in the problem) of ``sensor_type``.

    ``covariance``: the configured covariance in roamfree's convention (m×m or m variances),
    used when the message has none, or always with ``prefer_message_covariance=False``.
    ``stamp``: ``'header'`` (the message's header stamp) or ``'receive'`` (the bag's record time).
    ``joints``: for ``sensor_msgs/JointState``, the joint names whose velocities form z, in
    order; ``joint_signs``: ±1 per joint (a wheel whose joint axis points the other way).
    """

    topic: str
    sensor: str
    sensor_type: SensorType | str
    covariance: Sequence | np.ndarray | None = None
    prefer_message_covariance: bool = True
    stamp: str = "header"
    joints: Sequence[str] = ()
    joint_signs: Sequence[float] | None = None


@dataclass
class TopicCounts:
    """What became of one topic's messages: every message is a reading or a counted skip."""

    messages: int = 0
    readings: int = 0
    skipped: dict = field(default_factory=dict)
    #: ``header.frame_id`` (and ``child_frame_id`` for Odometry) of the first message
    frames: dict = field(default_factory=dict)


class MessageConverter:
    """Turns the messages of one topic into readings, as its :class:`TopicSpec` says.

    ``msgtype``: the topic's message type; ``enu``: the local frame for ``NavSatFix``. Raises
    :class:`ReadError` at construction for a conversion that does not exist or a configured
    covariance of the wrong shape, and while converting for a message it cannot use.
    """

    def __init__(self, spec: TopicSpec, msgtype: str, enu: LocalEnu, where: str = ""):
        self.spec = spec
        self.msgtype = normalize_msgtype(msgtype)
        self.enu = enu
        self.what = f"{where}{spec.topic} (sensor '{spec.sensor}')"
        try:
            self.sensor_type = SensorType(spec.sensor_type)
        except ValueError:
            raise ReadError(f"{self.what}: unknown sensor type {spec.sensor_type!r}") from None
        by_type = CONVERSIONS.get(self.msgtype)
        if by_type is None:
            raise ReadError(
                f"{self.what}: message type {self.msgtype} has no conversion (supported: {', '.join(sorted(CONVERSIONS))})"
            )
        self._convert = by_type.get(self.sensor_type)
        if self._convert is None:
            raise ReadError(
                f"{self.what}: a {self.msgtype} cannot give a {self.sensor_type.value} reading "
                f"(it gives: {', '.join(t.value for t in by_type)})"
            )
        if spec.stamp not in ("header", "receive"):
            raise ReadError(f"{self.what}: stamp must be 'header' or 'receive', got {spec.stamp!r}")
        if self.msgtype == JOINT_STATE:
            if not spec.joints:
                raise ReadError(f"{self.what}: a JointState topic needs the joint names (joints)")
            if spec.joint_signs is not None and len(spec.joint_signs) != len(spec.joints):
                raise ReadError(f"{self.what}: joint_signs needs one sign per joint ({len(spec.joints)})")
        dim = COV_DIM[self.sensor_type] or len(spec.joints)
        self.dim = dim
        self.configured = None if spec.covariance is None else _configured_covariance(spec.covariance, dim, self.what)
        if not spec.prefer_message_covariance and self.configured is None:
            raise ReadError(f"{self.what}: prefer_message_covariance is off but no covariance is configured")
        self.counts = TopicCounts()

    def convert(self, msg, receive_ns: int | None = None) -> Reading | None:
        """The reading of ``msg``, or ``None`` for a message that carries none (counted)."""
        c = self.counts
        c.messages += 1
        header = getattr(msg, "header", None)
        if not c.frames and header is not None:
            c.frames["frame_id"] = header.frame_id
            if hasattr(msg, "child_frame_id"):
                c.frames["child_frame_id"] = msg.child_frame_id
        if self.spec.stamp == "receive":
            if receive_ns is None:
                raise ReadError(f"{self.what}: stamp 'receive' needs the receive time")
            t = 1e-9 * receive_ns
        else:
            t = stamp_seconds(header.stamp)
            if t == 0.0:
                raise ReadError(f"{self.what}: header stamp is zero (not set by the publisher); use stamp 'receive'")
        what = f"{self.what} at t={t!r}"
        try:
            z, cov, why = self._convert(msg, self.msgtype, self.spec, self.enu, what)
        except Unavailable as skip:
            c.skipped[str(skip)] = c.skipped.get(str(skip), 0) + 1
            return None
        cov = self._covariance(cov, why, what)
        c.readings += 1
        return Reading(self.spec.sensor, t, z, cov, self.spec.topic)

    def _covariance(self, cov: np.ndarray | None, why: str, what: str) -> np.ndarray:
        if cov is not None and self.spec.prefer_message_covariance:
            sym = 0.5 * (cov + cov.T)
            if not np.allclose(cov, sym, rtol=1e-6, atol=1e-12) or not _positive_definite(sym):
                raise ReadError(
                    f"{what}: the message's covariance is not symmetric positive definite (diagonal "
                    f"{np.diag(cov).tolist()}); configure the sensor's covariance and prefer_message_covariance: false"
                )
            return sym
        if self.configured is not None:
            return self.configured
        raise ReadError(f"{what}: the {why}, and no covariance is configured for sensor '{self.spec.sensor}'")


def _positive_definite(c: np.ndarray) -> bool:
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        return False
    return bool(np.all(np.isfinite(c)))


def _configured_covariance(cov, dim: int, what: str) -> np.ndarray:
    c = np.asarray(cov, dtype=float)
    if c.ndim == 1 and c.shape == (dim,):
        c = np.diag(c)
    if c.shape != (dim, dim) or not _positive_definite(c):
        raise ReadError(
            f"{what}: configured covariance must be {dim} positive variances or a {dim}×{dim} positive definite "
            f"matrix, got {np.asarray(cov).tolist()}"
        )
    return c
