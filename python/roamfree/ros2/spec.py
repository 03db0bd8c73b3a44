"""What the live node needs from a configuration: :class:`NodeSpec`.

The node is built around this small interface so that the configuration format stays in one
place (``roamfree.config``): a factory that makes the configured :class:`roamfree.FusionProblem`
for a start time ``t0``, the topics to read with their conversions
(:class:`roamfree.io.TopicSpec`, the same as for bags) and message types, and the node's own
options (rate, frames, topics it publishes, what it writes at shutdown). :func:`load_node_spec`
makes one from a YAML configuration (:func:`roamfree.config.node_spec_from_config`), or
from a Python factory ``module:function`` returning a :class:`NodeSpec`.

Conventions are roamfree's (SI, quaternions (w, x, y, z), world frame W, robot frame O =
``base_link``); message types are ``pkg/msg/Name``.
"""

from __future__ import annotations

import importlib
import importlib.util
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..api import FusionProblem
from ..io import TopicSpec
from ..io.ros_messages import normalize_msgtype

#: where the published pose is taken: the newest pose node, or predicted to the node's clock
PUBLISH_AT = ("now", "newest")


@dataclass
class NodeSpec:
    """The configuration of one live node (module comment).

    ``make_problem(t0)``: a configured problem whose first pose is at ``t0`` (s). ``topics``:
    what to read. ``message_types``: topic → ``pkg/msg/Name``; a topic not listed is subscribed
    when it appears in the ROS graph, with the type it has there. ``t0``: the first pose's time,
    or ``None`` for the stamp of the first reading received. ``enu_origin``: the local ENU origin
    (latitude, longitude in degrees, altitude in m) of ``NavSatFix`` topics, ``None`` for the
    first fix.

    ``rate`` (Hz) and ``iterations``: one ``estimate(iterations)`` per period, on its own thread.
    ``publish_at``: ``'now'`` predicts the pose to the node's clock at publication (latency
    compensation, :meth:`FusionProblem.predict`), ``'newest'`` publishes the newest pose node at
    its own time stamp. ``world_frame`` / ``base_frame``: the frames of the transform and of the
    odometry (``header.frame_id`` / ``child_frame_id``). ``tf_topic``, ``odometry_topic``,
    ``parameters_topic``, ``counts_topic``: where they go (``~`` is the node's name).

    ``reliable`` and ``qos_depth``: the subscriptions' QoS (reliable, keep last ``qos_depth``:
    a reading is only lost if the node falls that many messages behind; best effort matches
    publishers that use the sensor-data profile). ``calibrated_path``: where
    ``write_calibrated(problem, path)`` writes the calibrated configuration at shutdown (the
    configuration's writer; :func:`write_parameters_yaml` when none is given).
    """

    make_problem: Callable[[float], FusionProblem]
    topics: Sequence[TopicSpec]
    message_types: dict[str, str] = field(default_factory=dict)
    t0: float | None = None
    enu_origin: tuple[float, float, float] | None = None
    rate: float = 10.0
    iterations: int = 5
    publish_at: str = "now"
    world_frame: str = "world"
    base_frame: str = "base_link"
    tf_topic: str = "/tf"
    odometry_topic: str = "~/odometry"
    parameters_topic: str = "~/parameters"
    counts_topic: str = "~/counts"
    publish_covariance: bool = True
    reliable: bool = True
    qos_depth: int = 1000
    calibrated_path: str | Path | None = None
    write_calibrated: Callable[[FusionProblem, Path], None] | None = None

    def __post_init__(self):
        if not self.topics:
            raise ValueError("node: no topics to read")
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"node: rate must be a positive number of Hz, got {self.rate!r}")
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or self.iterations < 1:
            raise ValueError(f"node: iterations must be a whole number of at least 1, got {self.iterations!r}")
        if self.publish_at not in PUBLISH_AT:
            raise ValueError(f"node: publish_at must be one of {PUBLISH_AT}, got {self.publish_at!r}")
        if isinstance(self.qos_depth, bool) or not isinstance(self.qos_depth, int) or self.qos_depth < 1:
            raise ValueError(f"node: qos_depth must be a whole number of at least 1, got {self.qos_depth!r}")
        self.message_types = {t: normalize_msgtype(m) for t, m in self.message_types.items()}


def write_parameters_yaml(problem: FusionProblem, path: Path) -> None:
    """The calibrated parameters as YAML: ``parameters: {name: {value: [...], fixed: bool}}``,
    values in Python's shortest round-trip form (used when the configuration has no writer)."""
    import yaml

    params = {
        name: {"value": [float(v) for v in value], "fixed": bool(problem.is_parameter_fixed(name))}
        for name, value in problem.parameters.items()
    }
    Path(path).write_text(
        "# calibrated by roamfree-ros2 at shutdown\n" + yaml.safe_dump({"parameters": params}, sort_keys=True)
    )


def load_node_spec(config: str | None = None, factory: str | None = None) -> NodeSpec:
    """A :class:`NodeSpec` from a YAML configuration (through ``roamfree.load_config``) or from
    a Python ``module:function`` (or ``path/to/file.py:function``) that returns one."""
    if (config is None) == (factory is None):
        raise ValueError("give either a configuration file (--config) or a Python factory (--spec)")
    if factory is not None:
        return _from_factory(factory)
    try:
        from ..config import node_spec_from_config  # pydantic, imported only for --config
    except ImportError:
        raise ValueError(
            f"{config}: reading a YAML configuration needs roamfree.config (not in this installation); "
            "use --spec module:function to give a Python NodeSpec factory"
        ) from None
    return node_spec_from_config(config)


def _from_factory(factory: str) -> NodeSpec:
    where, sep, name = factory.rpartition(":")
    if not sep or not where or not name:
        raise ValueError(f"--spec {factory!r}: expected module:function or path/to/file.py:function")
    if where.endswith(".py"):
        spec = importlib.util.spec_from_file_location(Path(where).stem, where)
        if spec is None or not Path(where).exists():
            raise ValueError(f"--spec {factory!r}: no such file {where}")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    else:
        module = importlib.import_module(where)
    fn = getattr(module, name, None)
    if fn is None:
        raise ValueError(f"--spec {factory!r}: {where} has no {name}")
    out = fn()
    if not isinstance(out, NodeSpec):
        raise ValueError(f"--spec {factory!r}: returned {type(out).__name__}, not a NodeSpec")
    return out
